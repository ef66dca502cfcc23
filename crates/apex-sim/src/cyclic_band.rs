//! The Cholesky factor of a symmetric positive-definite **cyclic band**
//! matrix of half-bandwidth 3 — the normal equations of a periodic cubic
//! smoothing spline ([`crate::spline::PeriodicFit`]) — and its solves.
//!
//! Entry (z, k) of the matrix is structurally non-zero when the cyclic
//! distance of z and k is at most 3. The factor L (A = L Lᵀ) then has a
//! pattern known in closed form: column k holds the rows z ≥ k with
//! `z − k ≤ 3` (the band) or `z ≥ m − 3` (the three closing rows, which fill
//! in across every column; nothing else fills). Proof by induction on k:
//! L[z,k] ≠ 0 iff A[z,k] ≠ 0 or some j < k has L[z,j] ≠ 0 and L[k,j] ≠ 0,
//! and both keep z inside that set.
//!
//! Until 2026-12-25 the factor came from nalgebra-sparse's `CscCholesky`,
//! whose symbolic analysis (elimination tree and reach of every column) took
//! about three quarters of a factorisation of the 3 884 knots of a refitted
//! racing line (`docs/lap.md`). The numbers here are computed by the same
//! method in the same order — left-looking, column by column, each update
//! `x[z] += L[z,j] · (−L[k,j])` over ascending j, the diagonal written as
//! `d / √d`; the solves column-oriented forward and row-oriented backward —
//! so they are the same bits; a unit test compares them with
//! nalgebra-sparse's for a range of sizes.

/// L in compressed columns, with the pattern above.
#[derive(Debug, Clone)]
pub(crate) struct CyclicBandCholesky {
    /// Column k of L is `rows[offsets[k]..offsets[k + 1]]` (ascending, the
    /// first is k itself) with `values` alongside.
    offsets: Vec<usize>,
    rows: Vec<usize>,
    values: Vec<f64>,
}

/// Whether (z, k), z ≥ k, is in the pattern of A (cyclic distance ≤ 3).
#[inline]
fn in_matrix(z: usize, k: usize, m: usize) -> bool {
    let d = z - k;
    d <= 3 || m - d <= 3
}

impl CyclicBandCholesky {
    /// Factors the `m × m` matrix whose structural entries (z, k), z ≥ k, are
    /// `entry(z, k)`. `None` if it is not positive definite.
    pub(crate) fn factor(m: usize, entry: impl Fn(usize, usize) -> f64) -> Option<Self> {
        let mut offsets = Vec::with_capacity(m + 1);
        let mut rows = Vec::with_capacity(7 * m);
        for k in 0..m {
            offsets.push(rows.len());
            let band_end = (k + 4).min(m);
            rows.extend(k..band_end);
            rows.extend((m.saturating_sub(3)).max(band_end)..m);
        }
        offsets.push(rows.len());
        let mut values = vec![0.0; rows.len()];
        // The next unused entry of each column: its row is the column being
        // factored when that column is in the row's pattern.
        let mut next: Vec<usize> = offsets[..m].to_vec();
        let mut x = vec![0.0_f64; m];
        for k in 0..m {
            for &z in &rows[offsets[k]..offsets[k + 1]] {
                if in_matrix(z, k, m) {
                    x[z] = entry(z, k);
                }
            }
            // The columns j ≤ k whose pattern holds row k, ascending: the
            // band's, or every column for a closing row.
            let first_j = if k + 3 >= m { 0 } else { k.saturating_sub(3) };
            for j in first_j..=k {
                let at = next[j];
                let factor = -values[at];
                next[j] += 1;
                if j < k {
                    let end = offsets[j + 1];
                    for (&z, &l) in rows[at..end].iter().zip(&values[at..end]) {
                        x[z] += l * factor;
                    }
                }
            }
            let diag = x[k];
            // Not positive, or NaN.
            if diag.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                return None;
            }
            let denom = diag.sqrt();
            let (start, end) = (offsets[k], offsets[k + 1]);
            for (&z, l) in rows[start..end].iter().zip(&mut values[start..end]) {
                *l = x[z] / denom;
                x[z] = 0.0;
            }
        }
        Some(CyclicBandCholesky {
            offsets,
            rows,
            values,
        })
    }

    /// Solves `A x = b` in place (`b` of the matrix's size).
    pub(crate) fn solve_in_place(&self, b: &mut [f64]) {
        let m = self.offsets.len() - 1;
        // L y = b, column by column.
        for k in 0..m {
            let (start, end) = (self.offsets[k], self.offsets[k + 1]);
            b[k] /= self.values[start];
            let xk = b[k];
            let below = start + 1..end;
            for (&z, &l) in self.rows[below.clone()].iter().zip(&self.values[below]) {
                b[z] -= l * xk;
            }
        }
        // Lᵀ x = y, row by row from the last.
        for i in (0..m).rev() {
            let (start, end) = (self.offsets[i], self.offsets[i + 1]);
            let mut xi = b[i];
            let below = start + 1..end;
            for (&z, &l) in self.rows[below.clone()].iter().zip(&self.values[below]) {
                xi -= l * b[z];
            }
            b[i] = xi / self.values[start];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;
    use nalgebra_sparse::factorization::CscCholesky;
    use nalgebra_sparse::CscMatrix;

    /// A symmetric positive-definite cyclic band matrix with uneven entries.
    fn matrix(m: usize) -> impl Fn(usize, usize) -> f64 {
        move |z: usize, k: usize| {
            let (lo, hi) = (z.min(k), z.max(k));
            let d = (hi - lo).min(m - (hi - lo));
            let wobble = ((lo * 7 + hi * 13) % 11) as f64 / 11.0;
            match d {
                0 => 6.0 + wobble,
                1 => -1.5 + 0.3 * wobble,
                2 => 0.4 - 0.2 * wobble,
                _ => 0.1 * wobble,
            }
        }
    }

    /// The same matrix as nalgebra-sparse's compressed columns, laid out as
    /// `PeriodicFit` laid it out: each column's rows c − 3 … c + 3 (mod m),
    /// sorted, one entry each.
    fn csc(m: usize, a: &dyn Fn(usize, usize) -> f64) -> CscMatrix<f64> {
        let mut offsets = vec![0];
        let (mut rows, mut values) = (Vec::new(), Vec::new());
        for c in 0..m {
            let mut column: Vec<usize> = (0..m.min(7)).map(|s| (c + m + s - 3) % m).collect();
            column.sort_unstable();
            column.dedup();
            for r in column {
                rows.push(r);
                values.push(a(r.max(c), r.min(c)));
            }
            offsets.push(rows.len());
        }
        CscMatrix::try_from_csc_data(m, m, offsets, rows, values).unwrap()
    }

    #[test]
    fn the_same_bits_as_nalgebra_sparse() {
        for m in (4..=20).chain([40, 41, 777, 3884]) {
            let a = matrix(m);
            let ours = CyclicBandCholesky::factor(m, &a).unwrap();
            let theirs = CscCholesky::factor(&csc(m, &a)).unwrap();
            for seed in 0..3 {
                let b: Vec<f64> = (0..m)
                    .map(|i| ((i * 31 + seed * 17) % 23) as f64 - 11.3)
                    .collect();
                let mut x = b.clone();
                ours.solve_in_place(&mut x);
                let y = theirs.solve(&DMatrix::from_column_slice(m, 1, &b));
                for i in 0..m {
                    assert_eq!(x[i].to_bits(), y[i].to_bits(), "m {m}, entry {i}");
                }
            }
        }
    }

    #[test]
    fn a_matrix_that_is_not_positive_definite_is_refused() {
        let a = |z: usize, k: usize| if z == k { -1.0 } else { 0.0 };
        assert!(CyclicBandCholesky::factor(12, a).is_none());
        let nan = |_: usize, _: usize| f64::NAN;
        assert!(CyclicBandCholesky::factor(12, nan).is_none());
    }
}

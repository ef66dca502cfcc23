//! DTLZ1 and DTLZ2 (Deb, Thiele, Laumanns & Zitzler 2002) for M objectives and
//! n = M + k − 1 variables in [0, 1]. The last k variables form g, which is zero on the
//! Pareto-optimal set (x_i = 0.5):
//!
//! * DTLZ1: g = 100 [k + Σ ((x_i − ½)² − cos(20π(x_i − ½)))]; the front is the simplex
//!   Σ f_m = ½.
//! * DTLZ2: g = Σ (x_i − ½)²; the front is the unit-sphere octant Σ f_m² = 1.

use std::f64::consts::PI;

use crate::evaluation::Evaluation;
use crate::problem::Problem;
use crate::spec::ProblemSpec;

use super::real_spec;

/// Which DTLZ function.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DtlzKind {
    /// Linear front, multimodal g (11ᵏ − 1 local fronts).
    Dtlz1,
    /// Spherical front.
    Dtlz2,
}

/// A DTLZ problem.
#[derive(Clone, Debug)]
pub struct Dtlz {
    kind: DtlzKind,
    objectives: usize,
    spec: ProblemSpec,
    name: &'static str,
}

impl Dtlz {
    /// The standard sizes: three objectives, k = 5 (DTLZ1, n = 7) or k = 10 (DTLZ2, n = 12).
    pub fn new(kind: DtlzKind) -> Self {
        let k = match kind {
            DtlzKind::Dtlz1 => 5,
            DtlzKind::Dtlz2 => 10,
        };
        Self::with_size(kind, 3, 3 + k - 1)
    }

    /// `objectives` ≥ 2 and `variables` ≥ `objectives`.
    pub fn with_size(kind: DtlzKind, objectives: usize, variables: usize) -> Self {
        let m = objectives.max(2);
        let n = variables.max(m);
        let name = match kind {
            DtlzKind::Dtlz1 => "dtlz1",
            DtlzKind::Dtlz2 => "dtlz2",
        };
        Dtlz {
            kind,
            objectives: m,
            spec: real_spec(&vec![(0.0, 1.0); n], m),
            name,
        }
    }
}

/// Simplex-lattice (Das & Dennis 1998) weights: all w ≥ 0 with Σ w = 1 and w·h whole, for
/// the largest h whose lattice has at most `n` points (at least h = 1).
pub(crate) fn simplex_lattice(m: usize, n: usize) -> Vec<Vec<f64>> {
    let count = |h: usize| -> usize {
        // C(h + m − 1, m − 1), saturating.
        let mut c: u128 = 1;
        for i in 1..m {
            c = c * (h + i) as u128 / i as u128;
            if c > u64::MAX as u128 {
                return usize::MAX;
            }
        }
        c as usize
    };
    let mut h = 1;
    while count(h + 1) <= n {
        h += 1;
    }
    let mut out = Vec::new();
    let mut current = vec![0usize; m];
    fn fill(k: usize, left: usize, current: &mut Vec<usize>, h: usize, out: &mut Vec<Vec<f64>>) {
        let m = current.len();
        if k == m - 1 {
            current[k] = left;
            out.push(current.iter().map(|&c| c as f64 / h as f64).collect());
            return;
        }
        for c in 0..=left {
            current[k] = c;
            fill(k + 1, left - c, current, h, out);
        }
    }
    fill(0, h, &mut current, h, &mut out);
    out
}

impl Problem for Dtlz {
    fn name(&self) -> &str {
        self.name
    }

    fn spec(&self) -> &ProblemSpec {
        &self.spec
    }

    fn evaluate(&self, x: &[f64]) -> Evaluation {
        if x.len() != self.spec.n_variables() {
            return Evaluation::failed(format!("expected {} variables", self.spec.n_variables()));
        }
        let m = self.objectives;
        let (head, tail) = x.split_at(m - 1);
        let mut f = vec![0.0; m];
        match self.kind {
            DtlzKind::Dtlz1 => {
                let g = 100.0
                    * (tail.len() as f64
                        + tail
                            .iter()
                            .map(|v| (v - 0.5).powi(2) - (20.0 * PI * (v - 0.5)).cos())
                            .sum::<f64>());
                for (i, fi) in f.iter_mut().enumerate() {
                    // f_i = ½(1+g) Π_{j < M−1−i} x_j · (1 − x_{M−1−i} if i > 0)
                    let mut v = 0.5 * (1.0 + g);
                    for xj in &head[..m - 1 - i] {
                        v *= xj;
                    }
                    if i > 0 {
                        v *= 1.0 - head[m - 1 - i];
                    }
                    *fi = v;
                }
            }
            DtlzKind::Dtlz2 => {
                let g: f64 = tail.iter().map(|v| (v - 0.5).powi(2)).sum();
                for (i, fi) in f.iter_mut().enumerate() {
                    let mut v = 1.0 + g;
                    for xj in &head[..m - 1 - i] {
                        v *= (xj * PI / 2.0).cos();
                    }
                    if i > 0 {
                        v *= (head[m - 1 - i] * PI / 2.0).sin();
                    }
                    *fi = v;
                }
            }
        }
        Evaluation::new(f)
    }

    /// A simplex lattice of at most `n` points (the largest that fits), scaled onto the
    /// simplex Σf = ½ (DTLZ1) or projected radially onto the unit sphere (DTLZ2).
    fn true_front(&self, n: usize) -> Option<Vec<Vec<f64>>> {
        let w = simplex_lattice(self.objectives, n.max(self.objectives));
        Some(
            w.into_iter()
                .map(|w| match self.kind {
                    DtlzKind::Dtlz1 => w.iter().map(|v| 0.5 * v).collect(),
                    DtlzKind::Dtlz2 => {
                        let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt();
                        w.iter().map(|v| v / norm).collect()
                    }
                })
                .collect(),
        )
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![1.1; self.objectives])
    }

    /// With k = n − M + 1 distance variables: DTLZ1's g ∈ [0, 225k] (each
    /// term (x − ½)² − cos(20π(x − ½)) lies in [−1, 1.25]) and
    /// fᵢ ∈ [0, ½(1 + g)]; DTLZ2's g ∈ [0, k/4] and fᵢ ∈ [0, 1 + g].
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        let k = (self.spec.n_variables() + 1 - self.objectives) as f64;
        let high = match self.kind {
            DtlzKind::Dtlz1 => 0.5 * (1.0 + 225.0 * k),
            DtlzKind::Dtlz2 => 1.0 + 0.25 * k,
        };
        Some(vec![(0.0, high); self.objectives])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_sizes() {
        assert_eq!(simplex_lattice(3, 91).len(), 91); // h = 12
        assert_eq!(simplex_lattice(3, 100).len(), 91);
        assert_eq!(simplex_lattice(2, 5).len(), 5);
        for w in simplex_lattice(4, 50) {
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        }
    }
}

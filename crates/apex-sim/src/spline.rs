//! Periodic cubic smoothing splines (P-splines) for closed survey lines.
//!
//! A closed line sampled with noise — smoothed GPS of a circuit, a racing
//! line — is fitted coordinate by coordinate as a periodic uniform cubic
//! B-spline with one knot per data point and a second-difference penalty on
//! its coefficients (Eilers & Marx, "Flexible smoothing with B-splines and
//! penalties", Statistical Science 11(2), 1996):
//!
//! ```text
//! minimise  Σᵢ (yᵢ − f(tᵢ))²  +  λ Σⱼ (c_{j−1} − 2 c_j + c_{j+1})²
//! ```
//!
//! The penalty weight is not a free number: it is set from a **cut-off
//! wavelength** ℓ_c. For evenly spread data (ρ points per knot spacing h) the
//! fit passes a sinusoid of wavelength ℓ with the gain
//! `ρ G² / (ρ G² + λ (2 − 2 cos ωh)²)`, `ω = 2π/ℓ`, `G = (2 + cos ωh)/3` (the
//! cubic B-spline's own response at the knots); λ is chosen so that this gain
//! is ½ at ℓ_c. Longer features pass almost unchanged (gain > 0.9 beyond
//! 1.8 ℓ_c), shorter ones — kinks, jitter — are removed. The spline is C²,
//! so the curvature of a fitted line is continuous.
//!
//! The normal equations are cyclic banded (seven diagonals and the corners
//! that close the loop); they are solved by a Cholesky factor whose pattern
//! is known in closed form ([`crate::cyclic_band`]: the closing rows fill in,
//! nothing else), O(M) in time and memory.

use crate::cyclic_band::CyclicBandCholesky;
use crate::periodic::rem_euclid_near;
use nalgebra::DVector;

/// A periodic uniform cubic B-spline: `M` coefficients on knots `j h`,
/// period `M h`.
#[derive(Debug, Clone, PartialEq)]
pub struct PeriodicSpline {
    coefficients: Vec<f64>,
    knot_spacing: f64,
}

/// `i mod m` for the small multiples of `m` the cyclic band's indices reach
/// (a subtraction or two, not a division: these run per point and per knot).
#[inline]
fn cyclic(mut i: usize, m: usize) -> usize {
    while i >= m {
        i -= m;
    }
    i
}

/// Basis weights of the four coefficients active at local position τ ∈ [0, 1)
/// of a knot interval, and of their first and second derivatives (per unit τ).
#[inline]
fn basis(tau: f64) -> ([f64; 4], [f64; 4], [f64; 4]) {
    let u = 1.0 - tau;
    (
        value_basis(tau),
        slope_basis(tau),
        [u, 3.0 * tau - 2.0, -3.0 * tau + 1.0, tau],
    )
}

/// The value weights of [`basis`] alone.
#[inline]
fn value_basis(tau: f64) -> [f64; 4] {
    let t2 = tau * tau;
    let t3 = t2 * tau;
    let u = 1.0 - tau;
    [
        u * u * u / 6.0,
        (3.0 * t3 - 6.0 * t2 + 4.0) / 6.0,
        (-3.0 * t3 + 3.0 * t2 + 3.0 * tau + 1.0) / 6.0,
        t3 / 6.0,
    ]
}

/// The first-derivative weights of [`basis`] alone (per unit τ).
#[inline]
fn slope_basis(tau: f64) -> [f64; 4] {
    let t2 = tau * tau;
    let u = 1.0 - tau;
    [
        -u * u / 2.0,
        (3.0 * t2 - 4.0 * tau) / 2.0,
        (-3.0 * t2 + 2.0 * tau + 1.0) / 2.0,
        t2 / 2.0,
    ]
}

/// Penalty weight λ that puts the fit's half-gain point at `cutoff_wavelength`
/// for data of `points_per_knot` points per knot spacing `knot_spacing`.
pub fn penalty_for_cutoff(cutoff_wavelength: f64, knot_spacing: f64, points_per_knot: f64) -> f64 {
    let wh = std::f64::consts::TAU * knot_spacing / cutoff_wavelength;
    // Beyond the Nyquist wavelength of the knots (2 h) no cut-off is possible: smooth hard.
    let wh = wh.min(std::f64::consts::PI);
    let g = (2.0 + wh.cos()) / 3.0;
    let d = 2.0 - 2.0 * wh.cos();
    points_per_knot * g * g / (d * d)
}

/// Normal-equation system of a periodic fit: its Cholesky factor, reusable for
/// several coordinates sampled at the same parameters.
pub struct PeriodicFit {
    n_knots: usize,
    knot_spacing: f64,
    /// Per data point: first coefficient index and the four basis weights.
    rows: Vec<(usize, [f64; 4])>,
    cholesky: CyclicBandCholesky,
}

impl PeriodicFit {
    /// Sets up the fit of data at parameters `t` (in `[0, period)`) with `n_knots`
    /// knots and penalty `lambda`. `None` if the system is singular (it is not for
    /// λ > 0 and at least four points).
    pub fn new(t: &[f64], period: f64, n_knots: usize, lambda: f64) -> Option<PeriodicFit> {
        let m = n_knots;
        if m < 4 || period.is_nan() || period <= 0.0 || lambda.is_nan() || lambda < 0.0 {
            return None;
        }
        let h = period / m as f64;
        // The system is cyclic banded: entry (i, j) is non-zero only for
        // j − i ∈ {−3, …, 3} (mod m). It is summed into those diagonals —
        // `band[i][slot(i, j)]`, slot = (j − i + 3) mod m, one per column for
        // m < 7.
        let slot = |i: usize, j: usize| cyclic(j + m + 3 - i, m);
        let mut band = vec![[0.0_f64; 7]; m];
        let mut rows = Vec::with_capacity(t.len());
        for &ti in t {
            let u = rem_euclid_near(ti, period) / h;
            // Truncation is the floor of u ≥ 0, without a call to `floor`.
            let k = (u as usize).min(m - 1);
            let (w, _, _) = basis(u - k as f64);
            // Coefficients k−1, k, k+1, k+2 (mod m) are active.
            let first = if k == 0 { m - 1 } else { k - 1 };
            for (p, wp) in w.iter().enumerate() {
                let i = cyclic(first + p, m);
                for (q, wq) in w.iter().enumerate() {
                    // With seven or more knots the diagonal is q − p + 3.
                    let sl = if m >= 7 {
                        q + 3 - p
                    } else {
                        slot(i, cyclic(first + q, m))
                    };
                    band[i][sl] += wp * wq;
                }
            }
            rows.push((first, w));
        }
        // λ DᵀD for the cyclic second difference: rows (1, −2, 1) at j−1, j, j+1.
        let d = [1.0, -2.0, 1.0];
        for j in 0..m {
            let idx = [cyclic(j + m - 1, m), j, cyclic(j + 1, m)];
            for p in 0..3 {
                for q in 0..3 {
                    let sl = if m >= 7 {
                        q + 3 - p
                    } else {
                        slot(idx[p], idx[q])
                    };
                    band[idx[p]][sl] += lambda * d[p] * d[q];
                }
            }
        }
        // Entry (z, k) of the symmetric system is band[z][slot(z, k)].
        let cholesky = CyclicBandCholesky::factor(m, |z, k| band[z][slot(z, k)])?;
        Some(PeriodicFit {
            n_knots: m,
            knot_spacing: h,
            rows,
            cholesky,
        })
    }

    /// The smoothing spline of values `y` (one per parameter given to [`PeriodicFit::new`]).
    pub fn fit(&self, y: &[f64]) -> PeriodicSpline {
        let m = self.n_knots;
        let mut coefficients = vec![0.0; m];
        for (&(first, w), &yi) in self.rows.iter().zip(y) {
            for (p, wp) in w.iter().enumerate() {
                coefficients[cyclic(first + p, m)] += wp * yi;
            }
        }
        self.cholesky.solve_in_place(&mut coefficients);
        PeriodicSpline {
            coefficients,
            knot_spacing: self.knot_spacing,
        }
    }
}

impl PeriodicSpline {
    /// The period of the parameter.
    pub fn period(&self) -> f64 {
        self.knot_spacing * self.coefficients.len() as f64
    }

    /// The first of the four coefficients active at parameter `t` (any real:
    /// periodic) and the local position τ ∈ [0, 1) in its knot interval.
    #[inline]
    fn locate(&self, t: f64) -> (usize, f64) {
        let m = self.coefficients.len();
        let h = self.knot_spacing;
        let period = self.period();
        let u = rem_euclid_near(t, period) / h;
        let k = (u as usize).min(m - 1);
        (if k == 0 { m - 1 } else { k - 1 }, u - k as f64)
    }

    /// Value and first and second derivatives at parameter `t` (any real: periodic).
    #[inline]
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let m = self.coefficients.len();
        let h = self.knot_spacing;
        let (first, tau) = self.locate(t);
        let (w, dw, ddw) = basis(tau);
        let (mut f, mut df, mut ddf) = (0.0, 0.0, 0.0);
        for p in 0..4 {
            let c = self.coefficients[cyclic(first + p, m)];
            f += w[p] * c;
            df += dw[p] * c;
            ddf += ddw[p] * c;
        }
        (f, df / h, ddf / (h * h))
    }

    /// [`Self::eval`] of two splines on the same knots (a curve's x and y)
    /// at `t`: the same numbers, bit for bit, with the basis found once.
    #[inline]
    pub fn eval_pair(
        x: &PeriodicSpline,
        y: &PeriodicSpline,
        t: f64,
    ) -> ((f64, f64, f64), (f64, f64, f64)) {
        debug_assert!(
            x.coefficients.len() == y.coefficients.len() && x.knot_spacing == y.knot_spacing
        );
        let m = x.coefficients.len();
        let h = x.knot_spacing;
        let (first, tau) = x.locate(t);
        let (w, dw, ddw) = basis(tau);
        let (mut fx, mut dfx, mut ddfx) = (0.0, 0.0, 0.0);
        let (mut fy, mut dfy, mut ddfy) = (0.0, 0.0, 0.0);
        for p in 0..4 {
            let i = cyclic(first + p, m);
            let (cx, cy) = (x.coefficients[i], y.coefficients[i]);
            fx += w[p] * cx;
            dfx += dw[p] * cx;
            ddfx += ddw[p] * cx;
            fy += w[p] * cy;
            dfy += dw[p] * cy;
            ddfy += ddw[p] * cy;
        }
        ((fx, dfx / h, ddfx / (h * h)), (fy, dfy / h, ddfy / (h * h)))
    }

    /// The values of two splines on the same knots (a curve's x and y) at
    /// `t`: the same numbers, bit for bit, as [`Self::eval`] gives for each,
    /// without the derivatives (a position is all a line's clearance needs).
    #[inline]
    pub fn values_pair(x: &PeriodicSpline, y: &PeriodicSpline, t: f64) -> (f64, f64) {
        debug_assert!(
            x.coefficients.len() == y.coefficients.len() && x.knot_spacing == y.knot_spacing
        );
        let (first, tau) = x.locate(t);
        Self::weighted_pair(x, y, first, &value_basis(tau))
    }

    /// Σ w_p c_{first+p} of both splines' coefficients, in the order
    /// [`Self::eval`] sums them.
    #[inline]
    fn weighted_pair(
        x: &PeriodicSpline,
        y: &PeriodicSpline,
        first: usize,
        w: &[f64; 4],
    ) -> (f64, f64) {
        let m = x.coefficients.len();
        let (mut fx, mut fy) = (0.0, 0.0);
        for (p, wp) in w.iter().enumerate() {
            let i = cyclic(first + p, m);
            fx += wp * x.coefficients[i];
            fy += wp * y.coefficients[i];
        }
        (fx, fy)
    }

    /// The first derivatives of two splines on the same knots (a curve's x
    /// and y) at `t`: the same numbers, bit for bit, as [`Self::eval`] gives
    /// for each, with the basis found and weighted once. Arc lengths
    /// integrate only these, and at tens of points per knot.
    #[inline]
    pub fn slopes(x: &PeriodicSpline, y: &PeriodicSpline, t: f64) -> (f64, f64) {
        debug_assert!(
            x.coefficients.len() == y.coefficients.len() && x.knot_spacing == y.knot_spacing
        );
        let (first, tau) = x.locate(t);
        let (dx, dy) = Self::weighted_pair(x, y, first, &slope_basis(tau));
        (dx / x.knot_spacing, dy / x.knot_spacing)
    }
}

/// A natural cubic spline through points `(xᵢ, yᵢ)` (x increasing): C²,
/// zero curvature at both ends, constant beyond them (the end value).
#[derive(Debug, Clone, PartialEq)]
pub struct NaturalSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the points.
    m: Vec<f64>,
}

impl NaturalSpline {
    /// `None` unless there are at least two points with strictly increasing,
    /// finite x and finite y.
    pub fn through(points: &[(f64, f64)]) -> Option<NaturalSpline> {
        let n = points.len();
        if n < 2
            || points.iter().any(|p| !(p.0.is_finite() && p.1.is_finite()))
            || points.windows(2).any(|w| w[1].0 <= w[0].0)
        {
            return None;
        }
        let x: Vec<f64> = points.iter().map(|p| p.0).collect();
        let y: Vec<f64> = points.iter().map(|p| p.1).collect();
        let mut m = vec![0.0; n];
        if n > 2 {
            // The interior second derivatives: a tridiagonal system (natural ends m₀ = mₙ₋₁ = 0).
            let k = n - 2;
            let mut a = nalgebra::DMatrix::<f64>::zeros(k, k);
            let mut b = DVector::<f64>::zeros(k);
            for i in 1..n - 1 {
                let (h0, h1) = (x[i] - x[i - 1], x[i + 1] - x[i]);
                let r = i - 1;
                a[(r, r)] = (h0 + h1) / 3.0;
                if r > 0 {
                    a[(r, r - 1)] = h0 / 6.0;
                }
                if r + 1 < k {
                    a[(r, r + 1)] = h1 / 6.0;
                }
                b[r] = (y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0;
            }
            let sol = a.lu().solve(&b)?;
            m[1..n - 1].copy_from_slice(sol.as_slice());
        }
        Some(NaturalSpline { x, y, m })
    }

    /// Value, first and second derivative at `t`.
    pub fn eval(&self, t: f64) -> (f64, f64, f64) {
        let n = self.x.len();
        if t <= self.x[0] {
            return (self.y[0], 0.0, 0.0);
        }
        if t >= self.x[n - 1] {
            return (self.y[n - 1], 0.0, 0.0);
        }
        let i = self.x.partition_point(|&xi| xi <= t).clamp(1, n - 1) - 1;
        let h = self.x[i + 1] - self.x[i];
        let (a, b) = ((self.x[i + 1] - t) / h, (t - self.x[i]) / h);
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let (y0, y1) = (self.y[i], self.y[i + 1]);
        let f = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
        let df = (y1 - y0) / h + ((1.0 - 3.0 * a * a) * m0 + (3.0 * b * b - 1.0) * m1) * h / 6.0;
        let ddf = a * m0 + b * m1;
        (f, df, ddf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    fn gain_at(wavelength: f64, cutoff: f64) -> f64 {
        // 400 points, one per knot, 1 m apart: a sinusoid of the given wavelength.
        let n = 400;
        let period = n as f64;
        let t: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let cycles = (period / wavelength).round();
        let y: Vec<f64> = t
            .iter()
            .map(|&x| (TAU * cycles * x / period).sin())
            .collect();
        let lambda = penalty_for_cutoff(period / cycles * (cutoff / wavelength), 1.0, 1.0);
        let fit = PeriodicFit::new(&t, period, n, lambda).unwrap();
        let s = fit.fit(&y);
        // Amplitude of the fitted sinusoid by projection.
        let mut dot = 0.0;
        for (&x, &yi) in t.iter().zip(&y) {
            dot += s.eval(x).0 * yi;
        }
        dot / y.iter().map(|v| v * v).sum::<f64>()
    }

    #[test]
    fn a_natural_spline_passes_its_points_with_continuous_curvature() {
        let pts = [(0.0, 0.0), (10.0, 1.0), (25.0, -0.5), (40.0, 0.0)];
        let sp = NaturalSpline::through(&pts).unwrap();
        for &(x, y) in &pts {
            assert!((sp.eval(x).0 - y).abs() < 1e-12);
        }
        // Second derivative continuous across a knot, zero at the ends.
        let (l, r) = (sp.eval(10.0 - 1e-7).2, sp.eval(10.0 + 1e-7).2);
        assert!((l - r).abs() < 1e-5, "{l} {r}");
        assert!(sp.eval(0.0).2.abs() < 1e-12 && sp.eval(40.0 - 1e-9).2.abs() < 1e-6);
        assert!(NaturalSpline::through(&[(0.0, 1.0), (0.0, 2.0)]).is_none());
    }

    #[test]
    fn slopes_and_pairs_are_the_bits_eval_gives() {
        let n = 37;
        let period = 91.0;
        let t: Vec<f64> = (0..n).map(|i| period * i as f64 / n as f64).collect();
        let x: Vec<f64> = t
            .iter()
            .map(|&s| (s * 0.3).sin() * 7.0 + s * 0.01)
            .collect();
        let y: Vec<f64> = t.iter().map(|&s| (s * 0.17).cos() * 3.0).collect();
        let fit = PeriodicFit::new(&t, period, n, 0.5).unwrap();
        let (sx, sy) = (fit.fit(&x), fit.fit(&y));
        for i in -50..450 {
            let at = i as f64 * 0.2337;
            let (dx, dy) = PeriodicSpline::slopes(&sx, &sy, at);
            assert_eq!(dx.to_bits(), sx.eval(at).1.to_bits(), "x at {at}");
            assert_eq!(dy.to_bits(), sy.eval(at).1.to_bits(), "y at {at}");
            let (px, py) = PeriodicSpline::eval_pair(&sx, &sy, at);
            let (vx, vy) = PeriodicSpline::values_pair(&sx, &sy, at);
            assert_eq!(
                [vx.to_bits(), vy.to_bits()],
                [px.0.to_bits(), py.0.to_bits()]
            );
            let bits = |v: (f64, f64, f64)| [v.0.to_bits(), v.1.to_bits(), v.2.to_bits()];
            assert_eq!(bits(px), bits(sx.eval(at)), "x at {at}");
            assert_eq!(bits(py), bits(sy.eval(at)), "y at {at}");
        }
    }

    /// The banded assembly solves the same least-squares problem as the
    /// dense normal equations, also when the band wraps onto itself (m < 7).
    #[test]
    fn banded_system_matches_the_dense_normal_equations() {
        for (m, points) in [(4, 9), (5, 5), (6, 13), (7, 7), (40, 57)] {
            let period = 10.0 * m as f64;
            let t: Vec<f64> = (0..points)
                .map(|i| (i as f64 * period / points as f64 + 0.37 * (i % 3) as f64) % period)
                .collect();
            let y: Vec<f64> = t.iter().map(|&x| (x * 0.05).sin() + 0.01 * x).collect();
            let lambda = 3.5;
            let s = PeriodicFit::new(&t, period, m, lambda).unwrap().fit(&y);
            // Dense: A = BᵀB + λ DᵀD, b = Bᵀy.
            let h = period / m as f64;
            let mut a = nalgebra::DMatrix::<f64>::zeros(m, m);
            let mut b = DVector::<f64>::zeros(m);
            for (&ti, &yi) in t.iter().zip(&y) {
                let u = ti / h;
                let k = (u.floor() as usize).min(m - 1);
                let (w, _, _) = basis(u - k as f64);
                let first = (k + m - 1) % m;
                for p in 0..4 {
                    b[(first + p) % m] += w[p] * yi;
                    for q in 0..4 {
                        a[((first + p) % m, (first + q) % m)] += w[p] * w[q];
                    }
                }
            }
            for j in 0..m {
                let idx = [cyclic(j + m - 1, m), j, cyclic(j + 1, m)];
                let d = [1.0, -2.0, 1.0];
                for p in 0..3 {
                    for q in 0..3 {
                        a[(idx[p], idx[q])] += lambda * d[p] * d[q];
                    }
                }
            }
            let c = a.cholesky().unwrap().solve(&b);
            for j in 0..m {
                assert!(
                    (s.coefficients[j] - c[j]).abs() < 1e-9,
                    "m {m}: coefficient {j}: {} vs {}",
                    s.coefficients[j],
                    c[j]
                );
            }
        }
    }

    #[test]
    fn cutoff_sets_half_gain() {
        let g = gain_at(20.0, 20.0);
        assert!((g - 0.5).abs() < 0.02, "gain at the cut-off {g}");
        assert!(gain_at(40.0, 20.0) > 0.9, "long waves pass");
        assert!(gain_at(8.0, 20.0) < 0.05, "short waves are removed");
    }

    #[test]
    fn reproduces_a_circle_with_continuous_derivatives() {
        let n = 120;
        let r = 50.0;
        let period = TAU * r;
        let t: Vec<f64> = (0..n).map(|i| period * i as f64 / n as f64).collect();
        let x: Vec<f64> = t.iter().map(|&s| r * (s / r).cos()).collect();
        let fit = PeriodicFit::new(&t, period, n, 1e-6).unwrap();
        let sx = fit.fit(&x);
        for i in 0..500 {
            let s = period * i as f64 / 500.0;
            let (f, df, ddf) = sx.eval(s);
            assert!((f - r * (s / r).cos()).abs() < 1e-3, "{f}");
            assert!((df + (s / r).sin()).abs() < 1e-3, "{df}");
            assert!((ddf + (s / r).cos() / r).abs() < 1e-3, "{ddf}");
        }
        // Periodic: the same value one period on.
        assert!((sx.eval(3.0).0 - sx.eval(3.0 + period).0).abs() < 1e-12);
    }
}

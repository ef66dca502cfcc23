//! Constrained two-objective benchmarks (as stated in Deb 2001, ch. 7 and 8). The violation
//! is the sum of the raw amounts by which the constraints are exceeded.

use std::f64::consts::PI;

use crate::evaluation::Evaluation;
use crate::problem::Problem;
use crate::spec::ProblemSpec;

use super::{real_spec, thin_front};

fn check_len(spec: &ProblemSpec, x: &[f64]) -> Option<Evaluation> {
    (x.len() != spec.n_variables())
        .then(|| Evaluation::failed(format!("expected {} variables", spec.n_variables())))
}

/// Binh & Korn (1997):
/// f₁ = 4x₁² + 4x₂², f₂ = (x₁ − 5)² + (x₂ − 5)², x₁ ∈ [0, 5], x₂ ∈ [0, 3], subject to
/// (x₁ − 5)² + x₂² ≤ 25 and (x₁ − 8)² + (x₂ + 3)² ≥ 7.7.
///
/// Pareto set: x₁ = x₂ ∈ [0, 3], then x₁ ∈ [3, 5] with x₂ = 3 (neither constraint is active
/// there), so the front is f₁ = 8t², f₂ = 2(t − 5)² for t ∈ [0, 3], then
/// f₁ = 4x₁² + 36, f₂ = (x₁ − 5)² + 4.
#[derive(Clone, Debug)]
pub struct Bnh {
    spec: ProblemSpec,
}

impl Bnh {
    /// The problem.
    pub fn new() -> Self {
        Bnh {
            spec: real_spec(&[(0.0, 5.0), (0.0, 3.0)], 2),
        }
    }
}

impl Default for Bnh {
    fn default() -> Self {
        Self::new()
    }
}

impl Problem for Bnh {
    fn name(&self) -> &str {
        "bnh"
    }

    fn spec(&self) -> &ProblemSpec {
        &self.spec
    }

    fn evaluate(&self, x: &[f64]) -> Evaluation {
        if let Some(e) = check_len(&self.spec, x) {
            return e;
        }
        let (a, b) = (x[0], x[1]);
        let f1 = 4.0 * a * a + 4.0 * b * b;
        let f2 = (a - 5.0).powi(2) + (b - 5.0).powi(2);
        let c1 = ((a - 5.0).powi(2) + b * b - 25.0).max(0.0);
        let c2 = (7.7 - (a - 8.0).powi(2) - (b + 3.0).powi(2)).max(0.0);
        Evaluation::constrained(vec![f1, f2], c1 + c2)
    }

    /// `n` points evenly spaced in f₁ ∈ [0, 136].
    fn true_front(&self, n: usize) -> Option<Vec<Vec<f64>>> {
        let n = n.max(2);
        Some(
            (0..n)
                .map(|i| {
                    let f1 = 136.0 * i as f64 / (n - 1) as f64;
                    if f1 <= 72.0 {
                        let t = (f1 / 8.0).sqrt();
                        vec![f1, 2.0 * (t - 5.0).powi(2)]
                    } else {
                        let a = ((f1 - 36.0) / 4.0).sqrt();
                        vec![f1, (a - 5.0).powi(2) + 4.0]
                    }
                })
                .collect(),
        )
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![140.0, 55.0])
    }

    /// x₁ ∈ [0, 5], x₂ ∈ [0, 3]: f₁ ∈ [0, 136], f₂ ∈ [0, 50].
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        Some(vec![(0.0, 136.0), (0.0, 50.0)])
    }
}

/// Tanaka et al. (1995): f₁ = x₁, f₂ = x₂, x ∈ [0, π]², subject to
/// x₁² + x₂² − 1 − 0.1 cos(16 atan(x₁/x₂)) ≥ 0 and (x₁ − ½)² + (x₂ − ½)² ≤ ½.
///
/// The front lies on the first constraint's boundary r(φ) = √(1 + 0.1 cos 16φ), where φ is
/// the angle from the x₂ axis, restricted to the part inside the second constraint and not
/// dominated; it is sampled densely and thinned.
#[derive(Clone, Debug)]
pub struct Tnk {
    spec: ProblemSpec,
}

impl Tnk {
    /// The problem.
    pub fn new() -> Self {
        Tnk {
            spec: real_spec(&[(0.0, PI), (0.0, PI)], 2),
        }
    }
}

impl Default for Tnk {
    fn default() -> Self {
        Self::new()
    }
}

impl Problem for Tnk {
    fn name(&self) -> &str {
        "tnk"
    }

    fn spec(&self) -> &ProblemSpec {
        &self.spec
    }

    fn evaluate(&self, x: &[f64]) -> Evaluation {
        if let Some(e) = check_len(&self.spec, x) {
            return e;
        }
        let (a, b) = (x[0], x[1]);
        // atan(x₁/x₂) as the angle from the x₂ axis; atan2 is defined at x₂ = 0 too.
        let angle = a.atan2(b);
        let c1 = (1.0 + 0.1 * (16.0 * angle).cos() - a * a - b * b).max(0.0);
        let c2 = ((a - 0.5).powi(2) + (b - 0.5).powi(2) - 0.5).max(0.0);
        Evaluation::constrained(vec![a, b], c1 + c2)
    }

    fn true_front(&self, n: usize) -> Option<Vec<Vec<f64>>> {
        let dense = (50 * n).max(20_000);
        let points: Vec<Vec<f64>> = (0..=dense)
            .map(|i| {
                let phi = PI / 2.0 * i as f64 / dense as f64;
                let r = (1.0 + 0.1 * (16.0 * phi).cos()).sqrt();
                vec![r * phi.sin(), r * phi.cos()]
            })
            .filter(|p| (p[0] - 0.5).powi(2) + (p[1] - 0.5).powi(2) <= 0.5)
            .collect();
        Some(thin_front(points, n))
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![1.2, 1.2])
    }

    /// The objectives are the variables: [0, π] each.
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        Some(vec![(0.0, PI), (0.0, PI)])
    }
}

/// Osyczka & Kundu (1995), six variables and six constraints:
///
/// f₁ = −[25(x₁−2)² + (x₂−2)² + (x₃−1)² + (x₄−4)² + (x₅−1)²], f₂ = Σ xᵢ²,
/// subject to x₁+x₂−2 ≥ 0, 6−x₁−x₂ ≥ 0, 2−x₂+x₁ ≥ 0, 2−x₁+3x₂ ≥ 0, 4−(x₃−3)²−x₄ ≥ 0,
/// (x₅−3)²+x₆−4 ≥ 0, with x₁, x₂, x₆ ∈ [0, 10], x₃, x₅ ∈ [1, 5], x₄ ∈ [0, 6].
///
/// The front consists of five pieces (Deb 2001, table on OSY), all with x₄ = x₆ = 0:
/// x₁ = 5, x₂ = 1, x₅ = 5 or x₅ = 1, x₃ ∈ [1, 5]; x₁ ∈ [4.056, 5], x₂ = (x₁ − 2)/3, x₃ = x₅ = 1;
/// x₁ = 0, x₂ = 2, x₃ ∈ [1, 3.732], x₅ = 1; x₁ ∈ [0, 1], x₂ = 2 − x₁, x₃ = x₅ = 1.
/// The pieces are sampled densely, filtered for non-dominance and thinned.
#[derive(Clone, Debug)]
pub struct Osy {
    spec: ProblemSpec,
}

impl Osy {
    /// The problem.
    pub fn new() -> Self {
        Osy {
            spec: real_spec(
                &[
                    (0.0, 10.0),
                    (0.0, 10.0),
                    (1.0, 5.0),
                    (0.0, 6.0),
                    (1.0, 5.0),
                    (0.0, 10.0),
                ],
                2,
            ),
        }
    }

    fn objectives(x: &[f64]) -> Vec<f64> {
        let f1 = -(25.0 * (x[0] - 2.0).powi(2)
            + (x[1] - 2.0).powi(2)
            + (x[2] - 1.0).powi(2)
            + (x[3] - 4.0).powi(2)
            + (x[4] - 1.0).powi(2));
        let f2 = x.iter().map(|v| v * v).sum();
        vec![f1, f2]
    }
}

impl Default for Osy {
    fn default() -> Self {
        Self::new()
    }
}

impl Problem for Osy {
    fn name(&self) -> &str {
        "osy"
    }

    fn spec(&self) -> &ProblemSpec {
        &self.spec
    }

    fn evaluate(&self, x: &[f64]) -> Evaluation {
        if let Some(e) = check_len(&self.spec, x) {
            return e;
        }
        let c = [
            x[0] + x[1] - 2.0,
            6.0 - x[0] - x[1],
            2.0 - x[1] + x[0],
            2.0 - x[0] + 3.0 * x[1],
            4.0 - (x[2] - 3.0).powi(2) - x[3],
            (x[4] - 3.0).powi(2) + x[5] - 4.0,
        ];
        let violation: f64 = c.iter().map(|v| (-v).max(0.0)).sum();
        Evaluation::constrained(Self::objectives(x), violation)
    }

    fn true_front(&self, n: usize) -> Option<Vec<Vec<f64>>> {
        let per = (20 * n).max(5_000);
        let t = |i: usize| i as f64 / per as f64;
        let mut dense = Vec::with_capacity(5 * (per + 1));
        for i in 0..=per {
            let s = t(i);
            let x3 = 1.0 + 4.0 * s;
            dense.push(Self::objectives(&[5.0, 1.0, x3, 0.0, 5.0, 0.0]));
            dense.push(Self::objectives(&[5.0, 1.0, x3, 0.0, 1.0, 0.0]));
            let x1 = 4.056 + (5.0 - 4.056) * s;
            dense.push(Self::objectives(&[
                x1,
                (x1 - 2.0) / 3.0,
                1.0,
                0.0,
                1.0,
                0.0,
            ]));
            let x3 = 1.0 + (3.732 - 1.0) * s;
            dense.push(Self::objectives(&[0.0, 2.0, x3, 0.0, 1.0, 0.0]));
            dense.push(Self::objectives(&[s, 2.0 - s, 1.0, 0.0, 1.0, 0.0]));
        }
        Some(thin_front(dense, n))
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![0.0, 80.0])
    }

    /// Over the variable bounds: f₁ ∈ [−(25·8² + 8² + 4² + 4² + 4²), 0] =
    /// [−1712, 0], f₂ ∈ [0, 10² + 10² + 5² + 6² + 5² + 10²] = [0, 386].
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        Some(vec![(-1712.0, 0.0), (0.0, 386.0)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn front_points_of_the_constrained_problems_are_feasible() {
        // BNH's Pareto set, OSY's pieces and TNK's boundary are feasible by construction.
        let b = Bnh::new();
        for t in [0.0, 1.0, 3.0] {
            assert_eq!(b.evaluate(&[t, t]).violation, 0.0);
        }
        assert_eq!(b.evaluate(&[4.0, 3.0]).violation, 0.0);
        assert!(
            b.evaluate(&[0.0, 3.0]).violation > 0.0,
            "outside the first circle"
        );
        // The second constraint cannot bind inside the box: its disc lies outside.
        assert_eq!(b.evaluate(&[5.0, 0.0]).violation, 0.0);
        let o = Osy::new();
        assert_eq!(o.evaluate(&[5.0, 1.0, 3.0, 0.0, 5.0, 0.0]).violation, 0.0);
        assert_eq!(o.evaluate(&[0.5, 1.5, 1.0, 0.0, 1.0, 0.0]).violation, 0.0);
        assert!(o.evaluate(&[0.0, 0.0, 1.0, 0.0, 1.0, 0.0]).violation > 0.0);
        let front = Osy::new().true_front(200).unwrap();
        let (lo, hi) = front
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
                (a.min(p[0]), b.max(p[0]))
            });
        assert!(
            (lo + 274.0).abs() < 1e-9 && (hi + 42.0).abs() < 1e-9,
            "{lo} {hi}"
        );
        let tnk = Tnk::new().true_front(100).unwrap();
        for p in &tnk {
            let e = Tnk::new().evaluate(p);
            assert!(e.violation < 1e-12, "{p:?} {}", e.violation);
        }
    }
}

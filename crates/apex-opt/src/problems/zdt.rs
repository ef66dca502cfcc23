//! The ZDT suite (Zitzler, Deb & Thiele 2000). With g(x₂..xₙ) = 1 on the Pareto-optimal
//! set, the fronts are f₂ = 1 − √f₁ (ZDT1, ZDT4), 1 − f₁² (ZDT2, ZDT6 with
//! f₁ ∈ [0.2807753191, 1]), and the disconnected 1 − √f₁ − f₁ sin(10π f₁) (ZDT3).

use std::f64::consts::PI;

use crate::evaluation::Evaluation;
use crate::problem::Problem;
use crate::spec::ProblemSpec;

use super::{real_spec, thin_front};

/// Which ZDT function.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZdtKind {
    /// Convex front, n = 30.
    Zdt1,
    /// Concave front, n = 30.
    Zdt2,
    /// Five disconnected convex pieces, n = 30.
    Zdt3,
    /// ZDT1's front behind 21⁹ local fronts (Rastrigin-like g), n = 10.
    Zdt4,
    /// Concave front, non-uniform density along f₁, n = 10.
    Zdt6,
}

/// Smallest f₁ on ZDT6's front: f₁ = 1 − exp(−4x₁) sin⁶(6πx₁) minimised over x₁ ∈ [0, 1]
/// (at x₁ ≈ 0.0815), as given with the problem.
pub const ZDT6_MIN_F1: f64 = 0.280_775_319_1;

/// A ZDT problem.
#[derive(Clone, Debug)]
pub struct Zdt {
    kind: ZdtKind,
    spec: ProblemSpec,
    name: &'static str,
}

impl Zdt {
    /// The standard size: n = 30 for ZDT1–3, 10 for ZDT4 and ZDT6.
    pub fn new(kind: ZdtKind) -> Self {
        let n = match kind {
            ZdtKind::Zdt1 | ZdtKind::Zdt2 | ZdtKind::Zdt3 => 30,
            ZdtKind::Zdt4 | ZdtKind::Zdt6 => 10,
        };
        Self::with_variables(kind, n)
    }

    /// Any number of variables n ≥ 2.
    pub fn with_variables(kind: ZdtKind, n: usize) -> Self {
        let n = n.max(2);
        let mut bounds = vec![(0.0, 1.0); n];
        if kind == ZdtKind::Zdt4 {
            for b in &mut bounds[1..] {
                *b = (-5.0, 5.0);
            }
        }
        let name = match kind {
            ZdtKind::Zdt1 => "zdt1",
            ZdtKind::Zdt2 => "zdt2",
            ZdtKind::Zdt3 => "zdt3",
            ZdtKind::Zdt4 => "zdt4",
            ZdtKind::Zdt6 => "zdt6",
        };
        Zdt {
            kind,
            spec: real_spec(&bounds, 2),
            name,
        }
    }

    fn front_f2(&self, f1: f64) -> f64 {
        match self.kind {
            ZdtKind::Zdt1 | ZdtKind::Zdt4 => 1.0 - f1.sqrt(),
            ZdtKind::Zdt2 | ZdtKind::Zdt6 => 1.0 - f1 * f1,
            ZdtKind::Zdt3 => 1.0 - f1.sqrt() - f1 * (10.0 * PI * f1).sin(),
        }
    }
}

impl Problem for Zdt {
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
        let n = x.len() as f64;
        let tail = &x[1..];
        let (f1, g) = match self.kind {
            ZdtKind::Zdt1 | ZdtKind::Zdt2 | ZdtKind::Zdt3 => {
                (x[0], 1.0 + 9.0 * tail.iter().sum::<f64>() / (n - 1.0))
            }
            ZdtKind::Zdt4 => (
                x[0],
                1.0 + 10.0 * (n - 1.0)
                    + tail
                        .iter()
                        .map(|v| v * v - 10.0 * (4.0 * PI * v).cos())
                        .sum::<f64>(),
            ),
            ZdtKind::Zdt6 => (
                1.0 - (-4.0 * x[0]).exp() * (6.0 * PI * x[0]).sin().powi(6),
                1.0 + 9.0 * (tail.iter().sum::<f64>() / (n - 1.0)).powf(0.25),
            ),
        };
        let h = match self.kind {
            ZdtKind::Zdt1 | ZdtKind::Zdt4 => 1.0 - (f1 / g).sqrt(),
            ZdtKind::Zdt2 | ZdtKind::Zdt6 => 1.0 - (f1 / g).powi(2),
            ZdtKind::Zdt3 => 1.0 - (f1 / g).sqrt() - (f1 / g) * (10.0 * PI * f1).sin(),
        };
        Evaluation::new(vec![f1, g * h])
    }

    /// `n` points, evenly spaced in f₁ (ZDT3: the non-dominated part of a dense sample,
    /// thinned evenly).
    fn true_front(&self, n: usize) -> Option<Vec<Vec<f64>>> {
        let n = n.max(2);
        let (lo, hi) = match self.kind {
            ZdtKind::Zdt6 => (ZDT6_MIN_F1, 1.0),
            _ => (0.0, 1.0),
        };
        let sample = |count: usize| -> Vec<Vec<f64>> {
            (0..count)
                .map(|i| {
                    let f1 = lo + (hi - lo) * i as f64 / (count - 1) as f64;
                    vec![f1, self.front_f2(f1)]
                })
                .collect()
        };
        Some(match self.kind {
            ZdtKind::Zdt3 => thin_front(sample((50 * n).max(20_000)), n),
            _ => sample(n),
        })
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![1.1, 1.1])
    }

    /// f₁ ∈ [0, 1] (ZDT6's 1 − e^(−4x) sin⁶(6πx) too); g ∈ [1, 10] for
    /// ZDT1–3 and 6, g ∈ [1, 1 + 45(n − 1)] for ZDT4 (each term x² −
    /// 10 cos(4πx) lies in [−10, 35]); h ∈ [0, 1], ZDT3's h ∈ [−1, 2].
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        let n = self.spec.n_variables() as f64;
        let g_max = match self.kind {
            ZdtKind::Zdt4 => 1.0 + 45.0 * (n - 1.0),
            _ => 10.0,
        };
        let f2 = match self.kind {
            ZdtKind::Zdt3 => (-g_max, 2.0 * g_max),
            _ => (0.0, g_max),
        };
        Some(vec![(0.0, 1.0), f2])
    }
}

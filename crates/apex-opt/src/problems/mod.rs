//! Benchmark problems with known Pareto fronts, and a registry by name.
//!
//! * ZDT1, ZDT2, ZDT3, ZDT4, ZDT6 — Zitzler, Deb & Thiele (2000), "Comparison of
//!   multiobjective evolutionary algorithms: empirical results", Evolutionary Computation
//!   8(2) 173–195. Two objectives; n = 30, 30, 30, 10, 10.
//! * DTLZ1, DTLZ2 — Deb, Thiele, Laumanns & Zitzler (2002), "Scalable multi-objective
//!   optimization test problems", CEC 2002. Three objectives by default, n = M + k − 1 with
//!   k = 5 (DTLZ1) and k = 10 (DTLZ2), i.e. n = 7 and 12.
//! * BNH, TNK, OSY — constrained two-objective problems from Deb (2001), "Multi-objective
//!   optimization using evolutionary algorithms", Wiley (Binh & Korn 1997; Tanaka et al.
//!   1995; Osyczka & Kundu 1995).
//!
//! Constraint violations are reported as the sum of the raw amounts by which each
//! constraint is exceeded.

mod constrained;
mod dtlz;
mod zdt;

pub use constrained::{Bnh, Osy, Tnk};
pub use dtlz::{Dtlz, DtlzKind};
pub use zdt::{Zdt, ZdtKind};

use crate::problem::Problem;
use crate::spec::{ProblemSpec, Variable};

const NAMES: [&str; 10] = [
    "zdt1", "zdt2", "zdt3", "zdt4", "zdt6", "dtlz1", "dtlz2", "bnh", "tnk", "osy",
];

/// Names accepted by [`problem_by_name`].
pub fn benchmark_names() -> &'static [&'static str] {
    &NAMES
}

/// A benchmark problem in its standard size, by (case-insensitive) name.
pub fn problem_by_name(name: &str) -> Option<Box<dyn Problem>> {
    let p: Box<dyn Problem> = match name.to_ascii_lowercase().as_str() {
        "zdt1" => Box::new(Zdt::new(ZdtKind::Zdt1)),
        "zdt2" => Box::new(Zdt::new(ZdtKind::Zdt2)),
        "zdt3" => Box::new(Zdt::new(ZdtKind::Zdt3)),
        "zdt4" => Box::new(Zdt::new(ZdtKind::Zdt4)),
        "zdt6" => Box::new(Zdt::new(ZdtKind::Zdt6)),
        "dtlz1" => Box::new(Dtlz::new(DtlzKind::Dtlz1)),
        "dtlz2" => Box::new(Dtlz::new(DtlzKind::Dtlz2)),
        "bnh" => Box::new(Bnh::new()),
        "tnk" => Box::new(Tnk::new()),
        "osy" => Box::new(Osy::new()),
        _ => return None,
    };
    Some(p)
}

/// A spec of real variables `x1..xn` with the given bounds and objectives `f1..fm`.
fn real_spec(bounds: &[(f64, f64)], objectives: usize) -> ProblemSpec {
    ProblemSpec::new(
        bounds
            .iter()
            .enumerate()
            .map(|(i, &(lo, hi))| Variable::real(format!("x{}", i + 1), lo, hi))
            .collect(),
        (1..=objectives).map(|i| format!("f{i}")).collect(),
    )
}

/// Reduce a dense sample of a front to its non-dominated points, sorted by the first
/// objective, then keep `n` of them evenly spaced by index (all if fewer).
fn thin_front(mut dense: Vec<Vec<f64>>, n: usize) -> Vec<Vec<f64>> {
    let keep = crate::sorting::non_dominated(&dense);
    let mut nd: Vec<Vec<f64>> = keep
        .into_iter()
        .map(|i| std::mem::take(&mut dense[i]))
        .collect();
    nd.sort_by(|a, b| a[0].total_cmp(&b[0]));
    if n == 0 {
        return Vec::new();
    }
    if nd.len() <= n {
        return nd;
    }
    if n == 1 {
        return vec![nd.swap_remove(0)];
    }
    let last = nd.len() - 1;
    (0..n).map(|i| nd[i * last / (n - 1)].clone()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::indicators::hypervolume;

    #[test]
    fn registry_knows_every_name_and_nothing_else() {
        for name in benchmark_names() {
            let p = problem_by_name(name).unwrap();
            assert_eq!(p.name(), *name);
            assert!(p.spec().validate().is_ok());
            let front = p.true_front(200).unwrap();
            assert!(front.len() >= 100, "{name}: {}", front.len());
            assert!(front.iter().all(|f| f.len() == p.spec().n_objectives()));
            assert!(p.reference_point().is_some());
        }
        assert!(problem_by_name("ZDT1").is_some());
        assert!(problem_by_name("zdt5").is_none());
    }

    #[test]
    fn standard_sizes() {
        let n = |name: &str| problem_by_name(name).unwrap().spec().n_variables();
        assert_eq!(
            [
                n("zdt1"),
                n("zdt2"),
                n("zdt3"),
                n("zdt4"),
                n("zdt6"),
                n("dtlz1"),
                n("dtlz2")
            ],
            [30, 30, 30, 10, 10, 7, 12]
        );
        assert_eq!(problem_by_name("dtlz2").unwrap().spec().n_objectives(), 3);
    }

    #[test]
    fn sampled_fronts_reach_their_analytic_hypervolume() {
        // ZDT1 with reference 1.1: 1.21 − ∫₀¹ (1 − √f) df = 1.21 − 1/3.
        let zdt1 = problem_by_name("zdt1").unwrap().true_front(20_000).unwrap();
        let hv = hypervolume(&zdt1, &[1.1, 1.1]);
        assert!((hv - (1.21 - 1.0 / 3.0)).abs() < 1e-4, "{hv}");
        // ZDT2: 1.21 − ∫₀¹ (1 − f²) df = 1.21 − 2/3.
        let zdt2 = problem_by_name("zdt2").unwrap().true_front(20_000).unwrap();
        let hv = hypervolume(&zdt2, &[1.1, 1.1]);
        assert!((hv - (1.21 - 2.0 / 3.0)).abs() < 1e-4, "{hv}");
        // DTLZ2: the cube 1.1³ minus the unit-sphere octant π/6.
        let dtlz2 = problem_by_name("dtlz2")
            .unwrap()
            .true_front(20_000)
            .unwrap();
        let hv = hypervolume(&dtlz2, &[1.1, 1.1, 1.1]);
        let exact = 1.331 - std::f64::consts::PI / 6.0;
        assert!(hv < exact && exact - hv < 0.01, "{hv} vs {exact}");
        // DTLZ1: the cube minus the simplex corner of side 0.5: 1.331 − 0.5³/6.
        let dtlz1 = problem_by_name("dtlz1")
            .unwrap()
            .true_front(20_000)
            .unwrap();
        let hv = hypervolume(&dtlz1, &[1.1, 1.1, 1.1]);
        let exact = 1.331 - 0.125 / 6.0;
        assert!(hv < exact && exact - hv < 0.01, "{hv} vs {exact}");
    }

    #[test]
    fn front_points_evaluate_onto_the_front() {
        // The Pareto-optimal sets are known; evaluating them must land on the sampled front.
        let z = Zdt::new(ZdtKind::Zdt1);
        let mut x = vec![0.0; 30];
        x[0] = 0.25;
        let f = z.evaluate(&x).objectives;
        assert!((f[1] - 0.5).abs() < 1e-15);
        let d = Dtlz::new(DtlzKind::Dtlz2);
        let mut x = vec![0.5; 12];
        x[0] = 0.3;
        x[1] = 0.8;
        let f = d.evaluate(&x).objectives;
        let r: f64 = f.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!((r - 1.0).abs() < 1e-12);
        let d1 = Dtlz::new(DtlzKind::Dtlz1);
        let f = d1.evaluate(&x[..7]).objectives;
        assert!((f.iter().sum::<f64>() - 0.5).abs() < 1e-12);
    }

    /// Issue 13: every benchmark declares the range of its objectives, and
    /// every vector of its domain — random ones and the corners of the box —
    /// evaluates inside it, so an honest report is never refused.
    #[test]
    fn every_benchmark_stays_inside_its_declared_objective_range() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        for name in benchmark_names() {
            let p = problem_by_name(name).unwrap();
            let bounds = p.objective_bounds().expect("declared");
            assert_eq!(bounds.len(), p.spec().n_objectives(), "{name}");
            let ranges: Vec<(f64, f64)> = p.spec().variables.iter().map(|v| v.range()).collect();
            let mut xs: Vec<Vec<f64>> = (0..20_000)
                .map(|_| {
                    ranges
                        .iter()
                        .map(|&(lo, hi)| rng.gen_range(lo..=hi))
                        .collect()
                })
                .collect();
            xs.push(ranges.iter().map(|r| r.0).collect());
            xs.push(ranges.iter().map(|r| r.1).collect());
            for bits in 0..64u32 {
                xs.push(
                    ranges
                        .iter()
                        .enumerate()
                        .map(|(i, r)| if bits >> (i % 6) & 1 == 1 { r.1 } else { r.0 })
                        .collect(),
                );
            }
            for x in &xs {
                let e = p.evaluate(x);
                if let Err(why) = crate::check_reported(p.as_ref(), &e) {
                    panic!("{name} at {x:?}: {why}");
                }
            }
        }
    }

    #[test]
    fn reports_out_of_range_non_finite_or_of_the_wrong_shape_are_refused() {
        use crate::{check_reported, Evaluation};
        let p = problem_by_name("zdt1").unwrap();
        let ok = Evaluation::new(vec![0.5, 1.0]);
        assert_eq!(check_reported(p.as_ref(), &ok), Ok(()));
        assert_eq!(
            check_reported(p.as_ref(), &Evaluation::failed("worker crashed")),
            Ok(())
        );
        let refused = [
            Evaluation::new(vec![-1e308, 1.0]),
            Evaluation::new(vec![0.5, 11.0]),
            Evaluation::new(vec![f64::NAN, 1.0]),
            Evaluation::new(vec![0.5, f64::INFINITY]),
            Evaluation::new(vec![0.5]),
            Evaluation::new(vec![0.5, 1.0]).with_metrics(vec![1.0]),
            Evaluation::constrained(vec![0.5, 1.0], -1.0),
            Evaluation::constrained(vec![0.5, 1.0], f64::NAN),
            Evaluation::constrained(vec![0.5, 1.0], f64::INFINITY),
            Evaluation {
                failure: None,
                ..Evaluation::failed("")
            },
            Evaluation::failed("x".repeat(crate::MAX_FAILURE_REASON_BYTES + 1)),
        ];
        for e in refused {
            assert!(check_reported(p.as_ref(), &e).is_err(), "{e:?}");
        }
        let why = check_reported(p.as_ref(), &Evaluation::new(vec![-1e308, 1.0])).unwrap_err();
        assert!(why.contains("f1") && why.contains("[0, 1]"), "{why}");
    }
}

//! Any decision vector within ±30 % of the baseline (an absolute range where the
//! baseline is 0) gives a finite summary, and either a feasible run or the reasons
//! why not. Never a panic, never NaN.

use apex_sim::{Scenario, SimConfig, ViolationKind};
use proptest::prelude::*;

fn bounds() -> Vec<(f64, f64)> {
    let base = Scenario::baseline().driver.decision();
    base.iter()
        .enumerate()
        .map(|(i, &b)| match i {
            18 => (1.0, 3.0),  // corner gear: 1st to 3rd
            19 => (-1.5, 1.5), // Ay: absolute range, baseline 0
            _ if b == 0.0 => (-1.0, 1.0),
            _ => {
                let (lo, hi) = (0.7 * b, 1.3 * b);
                (lo.min(hi), lo.max(hi))
            }
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn random_plans_never_panic_or_nan(unit in prop::collection::vec(0.0f64..=1.0, 20)) {
        let sc = Scenario::baseline();
        let d: Vec<f64> = bounds()
            .iter()
            .zip(&unit)
            .enumerate()
            .map(|(i, ((lo, hi), u))| {
                let x = lo + u * (hi - lo);
                // Pedals stay pedals: the plan rejects values outside [0, 1].
                match i { 9 | 11 | 15 => x.clamp(0.0, 1.0), 18 => x.round(), _ => x }
            })
            .collect();
        let r = sc.run_decision(&d, &SimConfig::default()).unwrap();
        let s = &r.summary;
        for (name, v) in [
            ("section_time_s", s.time_or_stop_s()), ("exit_speed_kmh", s.speed_or_stop_kmh()),
            ("min_speed_kmh", s.min_speed_kmh), ("path_length_m", s.path_length_m),
            ("peak_decel_ms2", s.peak_decel_ms2), ("peak_lateral_acc_ms2", s.peak_lateral_acc_ms2),
            ("peak_yaw_rate_degs", s.peak_yaw_rate_degs), ("peak_rear_slip_deg", s.peak_rear_slip_deg),
            ("max_track_deviation_m", s.max_track_deviation_m), ("deviation_at_b_m", s.deviation_at_b_m.unwrap_or(0.0)),
            ("deviation_at_c_m", s.deviation_at_c_m.unwrap_or(0.0)),
        ] {
            prop_assert!(v.is_finite(), "{} is {} for {:?}", name, v, d);
        }
        prop_assert_eq!(s.feasible, s.violations.is_empty());
        if !s.feasible {
            prop_assert!(s.violations.iter().all(|v| matches!(v.kind,
                ViolationKind::OffTrack | ViolationKind::Spin | ViolationKind::WheelLock | ViolationKind::TimeCap
                | ViolationKind::Unfinished | ViolationKind::GateMissed)),
                "{:?}", s.violations);
            prop_assert!(s.violations.iter().all(|v| v.amount.is_finite() && v.amount > 0.0 && !v.detail.is_empty()));
            prop_assert_eq!(s.reached_c, s.section_time_s.is_some());
            prop_assert_eq!(s.reached_c, s.stopped.is_none());
        } else {
            prop_assert!(s.reached_c);
        }
    }
}

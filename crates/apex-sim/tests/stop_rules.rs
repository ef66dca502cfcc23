//! The stop rules and monitor thresholds are read from the vehicle file's
//! data (`[stop_rules]`, `geometry.tyre_half_width_m`), not from code.

use apex_sim::model::Vehicle;
use apex_sim::sim::ViolationKind;
use apex_sim::{Scenario, SimConfig};

fn with_params(edit: impl FnOnce(&mut apex_sim::VehicleParams)) -> Scenario {
    let mut sc = Scenario::baseline();
    let mut p = sc.vehicle.params.clone();
    edit(&mut p);
    p.validate("edited").unwrap();
    sc.vehicle = Vehicle::new(p);
    sc
}

/// A run stopped by the time cap is sized by its shortfall plus
/// `stop_rules.unfinished_min_amount`.
#[test]
fn the_unfinished_amount_comes_from_the_data() {
    let amount = |extra: f64| {
        let mut sc = with_params(|p| p.stop_rules.unfinished_min_amount = extra);
        sc.track = sc.track.with_time_cap(4.0).unwrap();
        let run = sc.run(&SimConfig::default()).unwrap();
        let v = run
            .summary
            .violations
            .iter()
            .find(|v| v.kind == ViolationKind::TimeCap)
            .cloned()
            .expect("a time-capped run");
        v.amount
    };
    let (a, b) = (amount(0.01), amount(0.5));
    assert!((b - a - 0.49).abs() < 1e-12, "{a} {b}");
}

/// The track-limit check places the tyre's outer edge
/// `geometry.tyre_half_width_m` outside its centre.
#[test]
fn the_tyre_half_width_comes_from_the_data() {
    let clearance = |w: f64| {
        let sc = with_params(|p| p.geometry.tyre_half_width_m = w);
        sc.run(&SimConfig::default())
            .unwrap()
            .summary
            .min_edge_clearance_m
    };
    let (a, b) = (clearance(0.1), clearance(0.15));
    assert!((a - b - 0.05).abs() < 1e-9, "{a} {b}");
}

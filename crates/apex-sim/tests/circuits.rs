//! Real circuits: the shipped racetrack-database circuits imported, driven for
//! a whole lap by the closed-loop driver against Apex's own QSS bound, the
//! physics directions of car and road changes, and the QSS envelope checked
//! against separate runs of the full model (issue "Real circuits").
//!
//! `cargo test -p apex-sim --test circuits -- --nocapture` prints the numbers
//! that docs/validation.md tables.

mod common;

use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::closed_loop::{ClosedLoopFile, LineFollower};
use apex_sim::driver::{Driver, DriverInputs, StartState};
use apex_sim::envelope::Envelope;
use apex_sim::lap::{drive_lap, LapPlan};
use apex_sim::line::LineProfile;
use apex_sim::qss::{QssPoint, QssProfile};
use apex_sim::track::{Environment, Segment, Track, TrackParams};
use apex_sim::{simulate, Scenario, SimConfig, Vehicle};

const CIRCUITS: [&str; 3] = ["BrandsHatch", "Oschersleben", "Norisring"];

fn data(name: &str) -> String {
    let path = format!(
        "{}/../../data/tracks/racetrack-database/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn circuit(name: &str) -> Circuit {
    Circuit::from_csv(&format!("{name}.csv"), &data(&format!("{name}.csv"))).unwrap()
}

fn raceline(c: &Circuit, name: &str) -> ReferenceLine {
    let file = format!("{name}_raceline.csv");
    ReferenceLine::from_raceline_csv(c, &file, &data(&file)).unwrap()
}

/// One flying lap: (lap time, QSS time, clearance to the edge) with its checks.
fn lap(c: &Circuit, line: &ReferenceLine, vehicle: &Vehicle, label: &str) -> (f64, f64, f64) {
    let driver = ClosedLoopFile::builtin();
    let envelope = Envelope::measure(vehicle, c.environment()).unwrap();
    let plan = LapPlan::new(c, line, vehicle, &envelope, &driver).unwrap();
    let run = drive_lap(&plan, vehicle, &envelope, &driver, &SimConfig::default()).unwrap();
    let s = &run.result.summary;
    let t = s
        .section_time_s
        .unwrap_or_else(|| panic!("{label}: the lap did not finish: {:?}", s.violations));
    let qss = plan.qss_lap_time_s();
    println!(
        "{label}: lap {t:.3} s, QSS {qss:.3} s ({:+.2} %), closest to an edge {:.2} m at s = {:.0} m",
        100.0 * (t / qss - 1.0),
        s.min_edge_clearance_m,
        s.min_edge_clearance_at_m
    );
    assert!(s.feasible, "{label}: {:?}", s.violations);
    assert_eq!(s.max_off_road_m, 0.0, "{label}: on the road all the way");
    assert!(s.min_edge_clearance_m > 0.0, "{label}");
    (t, qss, s.min_edge_clearance_m)
}

#[test]
fn the_shipped_circuits_import_with_their_corners() {
    for (name, length, corners) in [
        ("BrandsHatch", 3904.0, 13),
        ("Oschersleben", 3692.0, 14),
        ("Norisring", 2294.0, 5),
    ] {
        let c = circuit(name);
        let f = c.fit_report();
        println!(
            "{name}: {:.1} m, {} corners, fit max {:.2} m RMS {:.3} m",
            c.length_m(),
            c.corners().len(),
            f.max_offset_m,
            f.rms_offset_m
        );
        assert!(
            (c.length_m() - length).abs() < 5.0,
            "{name}: {}",
            c.length_m()
        );
        assert_eq!(c.corners().len(), corners, "{name}");
        assert!(
            f.max_offset_m < 1.0 && f.rms_offset_m < 0.1,
            "{name}: {f:?}"
        );
        let (lo, hi) = c.width_range_m();
        assert!(lo > 5.0 && hi < 40.0, "{name}: {lo}..{hi}");
        // The racing line covers the lap once; kept inside the edges it keeps the
        // distance asked for everywhere.
        let line = raceline(&c, name);
        let clearance = |line: &ReferenceLine| {
            line.on_circuit(&c)
                .iter()
                .map(|&(_, s, n)| {
                    let q = c.point_at(s);
                    (q.width_left_m - n).min(q.width_right_m + n)
                })
                .fold(f64::INFINITY, f64::min)
        };
        let placed = line.on_circuit(&c);
        let s_last = placed[placed.len() - 1].1;
        assert!(placed[0].1 >= 0.0 && s_last < c.length_m() && s_last > 0.99 * c.length_m());
        let keep = 1.7;
        let kept = clearance(&line.kept_inside(&c, keep));
        println!(
            "{name}: the racing line comes {:.2} m to an edge, {kept:.2} m kept {keep} m inside",
            clearance(&line)
        );
        assert!(kept >= keep - 0.02, "{name}: {kept}");
    }
}

#[test]
fn a_flying_lap_of_each_circuit_is_on_the_road_and_just_above_the_qss_bound() {
    let sc = Scenario::baseline();
    for name in CIRCUITS {
        let c = circuit(name);
        let (t, qss, _) = lap(&c, &raceline(&c, name), &sc.vehicle, name);
        // The driver may lose a little to transients; beating the bound by more than
        // half a percent would mean the bound is wrong.
        assert!(t >= 0.995 * qss && t <= 1.06 * qss, "{name}: {t} vs {qss}");
    }
}

#[test]
fn car_and_road_changes_move_the_lap_time_the_right_way() {
    let base = Scenario::baseline().vehicle;
    let mut heavy = base.params.clone();
    heavy.mass.total_kg += 200.0;
    let heavy = Vehicle::new(heavy);
    let mut weak = base.params.clone();
    for p in &mut weak.powertrain.full_load_torque {
        p[1] *= 0.8;
    }
    let weak = Vehicle::new(weak);
    for name in CIRCUITS {
        let c = circuit(name);
        let line = raceline(&c, name);
        let with_mu = |scale: f64| {
            let mut e = c.environment().clone();
            e.road_friction *= scale;
            c.with_environment("test", e).unwrap()
        };
        let (t0, _, _) = lap(&c, &line, &base, &format!("{name} base"));
        let (t_heavy, _, _) = lap(&c, &line, &heavy, &format!("{name} +200 kg"));
        let (t_weak, _, _) = lap(&c, &line, &weak, &format!("{name} torque −20 %"));
        let (t_slip, _, _) = lap(&with_mu(0.8), &line, &base, &format!("{name} μ −20 %"));
        let (t_grip, _, _) = lap(&with_mu(1.2), &line, &base, &format!("{name} μ +20 %"));
        assert!(t_heavy > t0, "{name}: +200 kg {t_heavy} vs {t0}");
        assert!(t_weak > t0, "{name}: torque −20 % {t_weak} vs {t0}");
        assert!(t_slip > t0, "{name}: friction −20 % {t_slip} vs {t0}");
        assert!(t_grip < t0, "{name}: friction +20 % {t_grip} vs {t0}");
    }
}

/// A circle of `radius`, a straight run-up and many laps of the arc, wide
/// enough not to limit the car.
fn skid_pad(radius: f64, environment: &Environment) -> Track {
    let p = TrackParams {
        name: format!("skid pad R {radius} m"),
        notes: String::new(),
        width_m: 30.0,
        curb_width_m: 0.0,
        point_b_m: 50.0,
        point_c_m: 9000.0,
        time_cap_s: 900.0,
        gate_limit_m: None,
        environment: environment.clone(),
        segments: vec![
            Segment::Straight { length_m: 30.0 },
            Segment::Arc {
                length_m: 9500.0,
                curvature_per_m: 1.0 / radius,
            },
        ],
        curbs: vec![],
    };
    Track::new("skid pad", p).unwrap()
}

#[test]
fn the_envelope_matches_a_steady_circle_and_a_full_stop_of_the_full_model() {
    let sc = Scenario::baseline();
    let env = circuit("BrandsHatch").environment().clone();
    let envelope = Envelope::measure(&sc.vehicle, &env).unwrap();
    let driver = ClosedLoopFile::builtin();

    // Steady-state circle (constant radius, speed raised very slowly): the
    // highest lateral acceleration held within 1 m of the circle.
    for radius in [40.0, 80.0] {
        let track = skid_pad(radius, &env);
        let line = LineProfile::centre(&track, 0.5);
        let (v0, v1) = (0.7 * (8.0 * radius).sqrt(), 1.2 * (10.0 * radius).sqrt());
        let length = 9000.0;
        let points: Vec<QssPoint> = (0..=(length / 0.5) as usize)
            .map(|i| {
                let s = i as f64 * 0.5;
                let v = v0 + (v1 - v0) * (s / length);
                QssPoint {
                    s_m: s,
                    distance_m: s,
                    speed_ms: v,
                    ax_ms2: v * (v1 - v0) / length,
                    ay_ms2: v * v / radius,
                    time_s: 0.0,
                }
            })
            .collect();
        let target = QssProfile {
            points,
            time_s: 0.0,
            spacing_m: 0.5,
        };
        let gear = sc.vehicle.gear_for_speed(v0, 6500.0);
        let mut d = LineFollower::new(
            &driver,
            &sc.vehicle,
            &envelope,
            &line,
            &target,
            gear,
            env.air_density_kgm3(),
        );
        let start = StartState {
            speed_kmh: v0 * 3.6,
            gear,
            lateral_offset_m: 0.0,
            heading_offset_deg: 0.0,
        };
        let r = simulate(
            &sc.vehicle,
            &track,
            &start,
            &mut d,
            &SimConfig {
                record_interval_s: Some(0.01),
                enforce_track: false,
                ..SimConfig::default()
            },
        )
        .unwrap();
        // ay averaged over 1 s, while the car holds the circle.
        let tr = &r.trace;
        let mut best = (0.0, 0.0);
        for w in tr.windows(100) {
            if w.iter().all(|x| x.n_m.abs() < 1.0 && x.s_m > 100.0) {
                let ay = w.iter().map(|x| x.ay_ms2.abs()).sum::<f64>() / 100.0;
                if ay > best.0 {
                    best = (ay, w[50].speed_kmh / 3.6);
                }
            }
        }
        let predicted = envelope.lateral_at(best.1);
        let err = (best.0 / predicted - 1.0) * 100.0;
        println!(
            "circle R {radius} m: held {:.2} m/s² at {:.1} km/h; envelope {predicted:.2} m/s² ({err:+.2} %)",
            best.0,
            best.1 * 3.6
        );
        assert!(err.abs() <= 3.0, "R {radius}: {err} %");
    }

    // A full stop from 100 km/h, clutch pressed, ABS working.
    struct Stop;
    impl Driver for Stop {
        fn inputs(&self, _t: f64) -> DriverInputs {
            DriverInputs {
                brake: 1.0,
                clutch: 1.0,
                gear: 3,
                ..Default::default()
            }
        }
    }
    let plane = common::dry_straight(&sc, 400.0);
    let plane = plane.with_environment("test", env.clone()).unwrap();
    let r = simulate(
        &sc.vehicle,
        &plane,
        &StartState {
            speed_kmh: 100.0,
            gear: 3,
            lateral_offset_m: 0.0,
            heading_offset_deg: 0.0,
        },
        &mut Stop,
        &SimConfig {
            record_interval_s: Some(0.01),
            enforce_track: false,
            ..SimConfig::default()
        },
    )
    .unwrap();
    let stop = r
        .trace
        .iter()
        .find(|x| x.speed_kmh < 0.5)
        .expect("the car stops");
    let predicted = envelope.stopping_distance_m(100.0 / 3.6)
        + 100.0 / 3.6 * sc.vehicle.params.brakes.pressure_lag_s;
    let err = (predicted / stop.s_m - 1.0) * 100.0;
    println!(
        "100–0 km/h: {:.2} m in {:.2} s; from the envelope and the brakes' lag {predicted:.2} m ({err:+.2} %)",
        stop.s_m, stop.t_s
    );
    assert!(err.abs() <= 3.0, "stop: {err} %");
}

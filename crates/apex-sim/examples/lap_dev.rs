//! Development aid: QSS and a closed-loop lap on a circuit.
//! `cargo run --release -p apex-sim --example lap_dev -- NAME [centre]`
use apex_sim::circuit::{Circuit, ReferenceLine};
use apex_sim::closed_loop::ClosedLoopFile;
use apex_sim::envelope::Envelope;
use apex_sim::lap::{drive_lap, LapPlan};
use apex_sim::{Scenario, SimConfig};

fn main() {
    let name = std::env::args().nth(1).unwrap_or("BrandsHatch".into());
    let centre = std::env::args().any(|a| a == "centre");
    let dir = "data/tracks/racetrack-database";
    let file = format!("{dir}/{name}.csv");
    let circuit = Circuit::from_csv(&file, &std::fs::read_to_string(&file).unwrap()).unwrap();
    let offsets = if centre {
        ReferenceLine::Centre
    } else {
        let rf = format!("{dir}/{name}_raceline.csv");
        ReferenceLine::from_raceline_csv(&circuit, &rf, &std::fs::read_to_string(&rf).unwrap())
            .unwrap()
    };
    let mut sc = Scenario::baseline();
    let mut circuit = circuit;
    match std::env::var("VARIANT").as_deref() {
        Ok("mass") => {
            let mut p = sc.vehicle.params.clone();
            p.mass.total_kg += 200.0;
            sc.vehicle = apex_sim::Vehicle::new(p);
        }
        Ok("torque") => {
            let mut p = sc.vehicle.params.clone();
            for t in &mut p.powertrain.full_load_torque {
                t[1] *= 0.8;
            }
            sc.vehicle = apex_sim::Vehicle::new(p);
        }
        Ok("mu-") => {
            let mut e = circuit.environment().clone();
            e.road_friction *= 0.8;
            circuit = circuit.with_environment("x", e).unwrap();
        }
        Ok("mu+") => {
            let mut e = circuit.environment().clone();
            e.road_friction *= 1.2;
            circuit = circuit.with_environment("x", e).unwrap();
        }
        _ => {}
    }
    let driver = match std::env::var("DRIVER") {
        Ok(f) => ClosedLoopFile::from_toml(&f, &std::fs::read_to_string(&f).unwrap()).unwrap(),
        Err(_) => ClosedLoopFile::builtin(),
    };
    let t0 = std::time::Instant::now();
    let env = Envelope::measure(&sc.vehicle, circuit.environment()).unwrap();
    let t1 = std::time::Instant::now();
    let plan = LapPlan::new(&circuit, &offsets, &sc.vehicle, &env, &driver).unwrap();
    let t2 = std::time::Instant::now();
    let cfg = SimConfig {
        dt_s: 0.01,
        record_interval_s: Some(0.1),
        enforce_track: true,
    };
    let loops: usize = std::env::var("LOOP")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut run = drive_lap(&plan, &sc.vehicle, &env, &driver, &cfg).unwrap();
    for _ in 1..loops {
        run = drive_lap(
            &plan,
            &sc.vehicle,
            &env,
            &driver,
            &SimConfig {
                record_interval_s: None,
                ..cfg
            },
        )
        .unwrap();
    }
    let t3 = std::time::Instant::now();
    let s = &run.result.summary;
    println!("{name}: L {:.1} m, QSS bound {:.3} s, target {:.3} s; lap {:?} s ({:+.2} %), feasible {}, off road {:.2} m, min {:.1} max {:.1} km/h",
        circuit.length_m(), plan.bound.time_s, plan.target.time_s, s.section_time_s,
        s.section_time_s.map_or(f64::NAN, |t| 100.0 * (t / plan.bound.time_s - 1.0)), s.feasible, s.max_off_road_m, s.min_speed_kmh, s.peak_decel_ms2);
    for v in &s.violations {
        println!("  {:?}: {}", v.kind, v.detail);
    }
    println!(
        "envelope {:?}, plan {:?}, lap {:?} ({} steps)",
        t1 - t0,
        t2 - t1,
        t3 - t2,
        s.steps
    );
    if std::env::args().any(|a| a == "trace") {
        for r in run.result.trace.iter() {
            let (vt, _) = run.target.at(r.s_m);
            let lp = run.line.at(r.s_m);
            let (wl, wr) = run.track.widths_at(r.s_m);
            println!("{:6.1} s {:7.1} n {:6.2} nl {:6.2} w {:5.2}/{:5.2} v {:6.1} vt {:6.1} ay {:6.2} ax {:6.2} st {:7.1} b {:.2} th {:.2} g {} rpm {:5.0} beta {:5.1}",
                r.t_s, r.s_m, r.n_m, lp.n_m, wl, wr, r.speed_kmh, vt * 3.6, r.ay_ms2, r.ax_ms2, r.steering_wheel_deg, r.brake, r.throttle, r.gear, r.engine_rpm, r.body_slip_deg);
        }
    }
}

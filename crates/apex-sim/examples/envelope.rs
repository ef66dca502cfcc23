//! Development aid: measures the built-in car's g-g-v envelope and prints it.
//! `cargo run --release -p apex-sim --example envelope [road_friction]`
use apex_sim::envelope::Envelope;
use apex_sim::Scenario;

fn main() {
    let sc = Scenario::baseline();
    let mut env = apex_sim::circuit::CircuitSettings::builtin().environment;
    if let Some(mu) = std::env::args().nth(1).and_then(|a| a.parse().ok()) {
        env.road_friction = mu;
    }
    let t0 = std::time::Instant::now();
    let e = Envelope::measure(&sc.vehicle, &env).unwrap();
    println!("measured in {:?}; top speed {:.1} km/h; understeer {:.4} rad s²/m ({:.1} deg of wheel per g)",
        t0.elapsed(), e.top_speed_ms * 3.6, e.understeer_rad_s2_per_m, e.understeer_rad_s2_per_m.to_degrees() * 9.81);
    for p in &e.lateral_runs {
        println!(
            "lateral run: v {:5.1} m/s ay {:5.2} m/s² steer {:5.1}° K {:.4}",
            p.speed_ms,
            p.lateral_ms2,
            p.steering_wheel_rad.to_degrees(),
            p.understeer_rad_s2_per_m
        );
    }
    for (i, v) in e.speeds_ms.iter().enumerate().step_by(5) {
        println!(
            "{:5.1} m/s  lat {:5.2}  trac {:5.2}  brake {:5.2}",
            v, e.lateral_ms2[i], e.traction_ms2[i], e.braking_ms2[i]
        );
    }
    println!(
        "stopping distance from 100 km/h: {:.2} m",
        e.stopping_distance_m(100.0 / 3.6)
    );
}

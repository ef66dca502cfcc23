//! Development aid: runs the baseline and prints the summary and a coarse trace.
//! `cargo run --release -p apex-sim --example explore [dt]`
use apex_sim::{Scenario, SimConfig};

fn main() {
    let dt: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.005);
    let mut sc = Scenario::baseline();
    if std::env::args().any(|a| a == "--free") {
        // An open plane: a wide straight, so that the run is not cut short by the track.
        let mut p = sc.track.params().expect("a segment track").clone();
        use apex_sim::track::Segment;
        p.segments = vec![
            Segment::Straight { length_m: 60.0 },
            Segment::Arc {
                length_m: 39.27,
                curvature_per_m: -0.04,
            },
            Segment::Straight { length_m: 300.0 },
        ];
        p.width_m = 49.0;
        p.point_b_m = 100.0;
        p.point_c_m = 399.0;
        p.time_cap_s = 8.5;
        sc.track = apex_sim::Track::new("free", p).unwrap();
    }
    let t0 = std::time::Instant::now();
    let r = sc
        .run(&SimConfig {
            dt_s: dt,
            record_interval_s: Some(0.25),
            enforce_track: true,
        })
        .unwrap();
    let el = t0.elapsed();
    println!("{}", serde_json::to_string_pretty(&r.summary).unwrap());
    println!("wall {:?}", el);
    println!("   t     s      n    kmh     ax     ay    yaw  rslip  steer brake thr g  rpm   fzFL  fzFR  fzRL  fzRR  kFL   kFR  aRL  aFL  aFR  bz");
    let stop = std::env::args().any(|a| a == "--quiet");
    for row in r.trace.iter().filter(|_| !stop) {
        println!(
            "{:5.2} {:6.1} {:6.2} {:6.1} {:6.2} {:6.2} {:6.1} {:6.2} {:6.1} {:5.2} {:4.2} {} {:5.0} {:5.0} {:5.0} {:5.0} {:5.0} {:5.3} {:5.3} {:5.2} {:5.2} {:5.2} {:5.2}",
            row.t_s, row.s_m, row.n_m, row.speed_kmh, row.ax_ms2, row.ay_ms2, row.yaw_rate_degs, row.rear_slip_deg,
            row.steering_wheel_deg, row.brake, row.throttle, row.gear, row.engine_rpm,
            row.fz_n[0], row.fz_n[1], row.fz_n[2], row.fz_n[3], row.slip_ratio[0], row.slip_ratio[1], row.slip_angle_deg[2], row.slip_angle_deg[0], row.slip_angle_deg[1], row.roll_deg
        );
    }
}

use apex_sim::driver::{Driver, DriverInputs, Observation, StartState};
use apex_sim::{simulate, Scenario, SimConfig, Vehicle};
struct T<'a> {
    v: &'a Vehicle,
    g: i8,
    th: f64,
}
impl Driver for T<'_> {
    fn sample(&mut self, o: &Observation) {
        if o.gear == self.g {
            self.g = self
                .v
                .gear_choice(o.gear, o.speed_ms, o.engine_rpm, 7100.0, 400.0);
        }
        let step = if o.drive_slip > 0.1 { -0.08 } else { 0.04 };
        self.th = (self.th + step).clamp(0.2, 1.0);
    }
    fn inputs(&self, _t: f64) -> DriverInputs {
        DriverInputs {
            throttle: self.th,
            gear: self.g,
            ..Default::default()
        }
    }
}
fn main() {
    let sc = Scenario::baseline();
    let mut p = sc.track.params().unwrap().clone();
    p.segments = vec![apex_sim::track::Segment::Straight { length_m: 7000.0 }; 3];
    p.width_m = 49.0;
    p.curbs.clear();
    p.point_b_m = 100.0;
    p.point_c_m = 20990.0;
    p.time_cap_s = 120.0;
    p.gate_limit_m = None;
    p.environment.road_friction = 1.0;
    let track = apex_sim::Track::new("x", p).unwrap();
    let cfg = SimConfig {
        dt_s: 0.01,
        record_interval_s: Some(0.01),
        enforce_track: false,
    };
    let start = StartState {
        speed_kmh: 10.8,
        gear: 1,
        lateral_offset_m: 0.0,
        heading_offset_deg: 0.0,
    };
    let r = simulate(
        &sc.vehicle,
        &track,
        &start,
        &mut T {
            v: &sc.vehicle,
            g: 1,
            th: 0.5,
        },
        &cfg,
    )
    .unwrap();
    for row in r.trace.iter().step_by(50) {
        println!(
            "T t {:5.2} v {:6.2} ax {:6.2} rpm {:6.0} g {} cl {:.2} th {:.2} k {:.3}",
            row.t_s,
            row.speed_kmh,
            row.ax_ms2,
            row.engine_rpm,
            row.gear,
            row.clutch,
            row.throttle,
            row.slip_ratio[0]
        );
    }
    println!("{:?}", r.summary.violations);
}

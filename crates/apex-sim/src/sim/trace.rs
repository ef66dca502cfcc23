//! The time series of a run: one row per recorded instant, and its CSV.

use serde::Serialize;

use crate::driver::DriverInputs;
use crate::model::{ix, Held, Outputs, StateVector, Vehicle};

/// One row of the time series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TraceRow {
    pub t_s: f64,
    pub x_m: f64,
    pub y_m: f64,
    pub s_m: f64,
    pub n_m: f64,
    pub speed_kmh: f64,
    pub ax_ms2: f64,
    pub ay_ms2: f64,
    pub yaw_rate_degs: f64,
    /// Body slip angle at the CG, ISO sign: atan(v/u) [deg].
    pub body_slip_deg: f64,
    /// Rear-axle slip angle with the paper's sign (negative in a right-hand corner
    /// when the tail slides out): −atan((v − r b)/u) [deg].
    pub rear_slip_deg: f64,
    pub steering_wheel_deg: f64,
    /// Road-wheel steer angle behind the column's compliance [deg].
    pub road_wheel_deg: f64,
    pub brake: f64,
    pub throttle: f64,
    pub clutch: f64,
    pub gear: i8,
    pub engine_rpm: f64,
    pub roll_deg: f64,
    pub pitch_deg: f64,
    pub slip_ratio: [f64; 4],
    pub slip_angle_deg: [f64; 4],
    pub fz_n: [f64; 4],
}

pub(super) fn trace_row(
    v: &Vehicle,
    s: &StateVector,
    o: &Outputs,
    d: &DriverInputs,
    held: &Held,
    t: f64,
    (s_m, n_m): (f64, f64),
) -> TraceRow {
    TraceRow {
        t_s: t,
        x_m: s[ix::X],
        y_m: s[ix::Y],
        s_m,
        n_m,
        speed_kmh: o.speed_ms * 3.6,
        ax_ms2: o.ax_ms2,
        ay_ms2: o.ay_ms2,
        yaw_rate_degs: s[ix::YAW_RATE].to_degrees(),
        // `max(1e-3)`: numerical guard (body slip at rest), not physics.
        body_slip_deg: s[ix::V].atan2(s[ix::U].abs().max(1e-3)).to_degrees(),
        rear_slip_deg: -v.body.rear_axle_slip_rad(s).to_degrees(),
        steering_wheel_deg: d.steering_wheel_rad.to_degrees(),
        road_wheel_deg: o.road_wheel_angle_rad.to_degrees(),
        brake: d.brake,
        throttle: held.throttle_override.unwrap_or(d.throttle),
        clutch: held.clutch,
        gear: held.gear,
        engine_rpm: o.engine_rpm,
        roll_deg: s[ix::ROLL].to_degrees(),
        pitch_deg: s[ix::PITCH].to_degrees(),
        slip_ratio: o.slip_ratio,
        slip_angle_deg: o.slip_angle_rad.map(f64::to_degrees),
        fz_n: o.fz_n,
    }
}

/// The time series as CSV text, one row per recorded instant (the columns of
/// `timeseries.csv`). Builds a string; writing it is the caller's business.
pub fn timeseries_csv(trace: &[TraceRow]) -> String {
    let wheels = ["fl", "fr", "rl", "rr"];
    let mut header = vec![
        "t_s",
        "x_m",
        "y_m",
        "s_m",
        "n_m",
        "speed_kmh",
        "ax_ms2",
        "ay_ms2",
        "yaw_rate_degs",
        "body_slip_deg",
        "rear_slip_deg",
        "steering_wheel_deg",
        "road_wheel_deg",
        "brake",
        "throttle",
        "clutch",
        "gear",
        "engine_rpm",
        "roll_deg",
        "pitch_deg",
    ]
    .into_iter()
    .map(String::from)
    .collect::<Vec<_>>();
    for q in ["slip_ratio", "slip_angle_deg", "fz_n"] {
        for w in wheels {
            header.push(format!("{q}_{w}"));
        }
    }
    let mut out = header.join(",");
    out.push('\n');
    for r in trace {
        let mut fields = vec![
            r.t_s,
            r.x_m,
            r.y_m,
            r.s_m,
            r.n_m,
            r.speed_kmh,
            r.ax_ms2,
            r.ay_ms2,
            r.yaw_rate_degs,
            r.body_slip_deg,
            r.rear_slip_deg,
            r.steering_wheel_deg,
            r.road_wheel_deg,
            r.brake,
            r.throttle,
            r.clutch,
            f64::from(r.gear),
            r.engine_rpm,
            r.roll_deg,
            r.pitch_deg,
        ];
        fields.extend(r.slip_ratio);
        fields.extend(r.slip_angle_deg);
        fields.extend(r.fz_n);
        let line: Vec<String> = fields.iter().map(|v| format!("{v:.6}")).collect();
        out.push_str(&line.join(","));
        out.push('\n');
    }
    out
}

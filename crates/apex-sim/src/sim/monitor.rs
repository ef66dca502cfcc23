//! What a run watches between steps: where the car is on the track (its
//! projection, the tyres against the edges, the timing lines, B and C), the
//! running statistics of the summary, and the rules that stop a run early.
//!
//! The stop rules are definitions of the paper's constraints (c3 locked
//! wheels, c5 spin) and of "the run has failed", not physics: their
//! thresholds are data, the vehicle file's `[stop_rules]`
//! ([`crate::params::StopRuleParams`], each a judgement), read here as plain
//! fields of the vehicle's parameters.

use nalgebra::{Isometry2, Point2, Vector2};

use super::{Split, Violation, ViolationKind};
use crate::model::{ground_speed, ix, Inputs, Outputs, StateVector, Vehicle};
use crate::params::StopRuleParams;
use crate::track::Track;

/// Running maxima and minima over A→C.
pub(super) struct Stats {
    pub min_speed: f64,
    pub peak_decel: f64,
    pub peak_lat: f64,
    pub peak_yaw: f64,
    pub peak_rear_slip: f64,
    pub peak_steer: f64,
}

impl Stats {
    pub fn new(u0: f64) -> Self {
        Stats {
            min_speed: u0,
            peak_decel: 0.0,
            peak_lat: 0.0,
            peak_yaw: 0.0,
            peak_rear_slip: 0.0,
            peak_steer: 0.0,
        }
    }

    pub fn observe(
        &mut self,
        s: &StateVector,
        o: &Outputs,
        d: &Inputs,
        v: &Vehicle,
        s_track: f64,
        point_c: f64,
    ) {
        if s_track > point_c {
            return;
        }
        self.min_speed = self.min_speed.min(o.speed_ms);
        self.peak_decel = self.peak_decel.max(-o.ax_ms2);
        self.peak_lat = self.peak_lat.max(o.ay_ms2.abs());
        self.peak_yaw = self.peak_yaw.max(s[ix::YAW_RATE].abs());
        let rear = v.body.rear_axle_slip_rad(s);
        self.peak_rear_slip = self.peak_rear_slip.max(rear.abs());
        self.peak_steer = self.peak_steer.max(d.steering_wheel_rad.abs());
    }
}

/// Where the car was on the track after the last step, and what it has passed.
pub(super) struct TrackMonitor<'a> {
    track: &'a Track,
    /// Table indices the projections start their local searches from.
    hint: usize,
    tyre_hints: [usize; 4],
    point_b: f64,
    pub point_c: f64,
    timing_lines: &'a [f64],
    /// The CG's arc length and offset, the track's heading there, the
    /// distance travelled and the speed after the previous step.
    pub prev_s: f64,
    pub prev_n: f64,
    pub last_heading: f64,
    pub prev_path: f64,
    pub prev_speed: f64,
    pub splits: Vec<Split>,
    /// (time, offset) at B.
    pub b_seen: Option<(f64, f64)>,
    /// (time, speed, path, offset) at C.
    pub crossed_c: Option<(f64, f64, f64, f64)>,
    pub off_track_worst: f64,
    pub off_track_at: f64,
    pub worst_edge_seen: f64,
    pub worst_edge_at: f64,
    pub max_dev: f64,
}

/// The car's place after a step, for the stop rules.
pub(super) struct Place {
    pub s_m: f64,
    pub heading_error_rad: f64,
    pub speed_ms: f64,
    /// How far the worst tyre's outer tread is beyond its edge [m] (negative: inside).
    pub worst_edge_m: f64,
}

impl<'a> TrackMonitor<'a> {
    pub fn new(track: &'a Track, s: &StateVector, u0: f64) -> TrackMonitor<'a> {
        let (pos0, hint) = track.project_global(s[ix::X], s[ix::Y]);
        TrackMonitor {
            track,
            hint,
            tyre_hints: [hint; 4],
            point_b: track.point_b_m(),
            point_c: track.point_c_m(),
            timing_lines: track.timing_lines_m(),
            prev_s: pos0.s_m,
            prev_n: pos0.n_m,
            last_heading: pos0.heading_rad,
            prev_path: 0.0,
            prev_speed: u0,
            splits: Vec::with_capacity(track.timing_lines_m().len()),
            b_seen: None,
            crossed_c: None,
            off_track_worst: 0.0,
            off_track_at: 0.0,
            worst_edge_seen: f64::NEG_INFINITY,
            worst_edge_at: 0.0,
            max_dev: 0.0,
        }
    }

    /// Projects the state after a step ending at `t` (of length `dt`, from a
    /// run that started at `t0`) onto the track; records the edges, the
    /// timing lines, B and C (times interpolated within the step).
    pub fn observe(
        &mut self,
        vehicle: &Vehicle,
        s: &StateVector,
        (t, dt, t0): (f64, f64, f64),
        enforce_track: bool,
    ) -> Place {
        let track = self.track;
        let pos = track.project(s[ix::X], s[ix::Y], &mut self.hint);
        let heading_err = wrap_angle(s[ix::YAW] - pos.heading_rad);
        let mut worst_edge = f64::NEG_INFINITY;
        let tyre_half_width_m = vehicle.params.geometry.tyre_half_width_m;
        let beyond_edge = |s_m: f64, n_m: f64| {
            let (width_left, width_right) = track.widths_at(s_m);
            if n_m >= 0.0 {
                n_m + tyre_half_width_m - width_left
            } else {
                -n_m + tyre_half_width_m - width_right
            }
        };
        let (x, y) = (&vehicle.body.wheel_x_m, &vehicle.body.wheel_y_m);
        if track.projects_tyres() {
            let body_to_world = Isometry2::new(Vector2::new(s[ix::X], s[ix::Y]), s[ix::YAW]);
            for i in 0..4 {
                let tyre = body_to_world * Point2::new(x[i], y[i]);
                let p = track.project(tyre.x, tyre.y, &mut self.tyre_hints[i]);
                worst_edge = worst_edge.max(beyond_edge(p.s_m, p.n_m));
            }
        } else {
            let (she, che) = heading_err.sin_cos();
            for i in 0..4 {
                let n_i = pos.n_m + x[i] * she + y[i] * che;
                worst_edge = worst_edge.max(beyond_edge(pos.s_m, n_i));
            }
        }
        if pos.s_m <= self.point_c && enforce_track {
            self.max_dev = self.max_dev.max(pos.n_m.abs());
            if worst_edge > self.worst_edge_seen {
                self.worst_edge_seen = worst_edge;
                self.worst_edge_at = pos.s_m;
            }
            if worst_edge > self.off_track_worst {
                self.off_track_worst = worst_edge;
                self.off_track_at = pos.s_m;
            }
        }
        let speed = ground_speed(s);
        let (prev_s, prev_n, prev_speed) = (self.prev_s, self.prev_n, self.prev_speed);
        while let Some(&line) = self.timing_lines.get(self.splits.len()) {
            if !(prev_s < line && pos.s_m >= line) {
                break;
            }
            let f = (line - prev_s) / (pos.s_m - prev_s);
            self.splits.push(Split {
                s_m: line,
                time_s: (t - dt + f * dt) - t0,
                speed_kmh: (prev_speed + f * (speed - prev_speed)) * 3.6,
            });
        }
        if self.b_seen.is_none() && prev_s < self.point_b && pos.s_m >= self.point_b {
            let f = (self.point_b - prev_s) / (pos.s_m - prev_s);
            self.b_seen = Some(((t - dt + f * dt) - t0, prev_n + f * (pos.n_m - prev_n)));
        }
        if prev_s < self.point_c && pos.s_m >= self.point_c {
            let f = (self.point_c - prev_s) / (pos.s_m - prev_s);
            self.crossed_c = Some((
                (t - dt + f * dt) - t0,
                prev_speed + f * (speed - prev_speed),
                self.prev_path + f * (s[ix::PATH] - self.prev_path),
                prev_n + f * (pos.n_m - prev_n),
            ));
        } else {
            self.prev_s = pos.s_m;
            self.prev_n = pos.n_m;
            self.last_heading = pos.heading_rad;
            self.prev_path = s[ix::PATH];
            self.prev_speed = speed;
        }
        Place {
            s_m: pos.s_m,
            heading_error_rad: heading_err,
            speed_ms: speed,
            worst_edge_m: worst_edge,
        }
    }
}

/// Whether a wheel counts as locked for constraint c3 at ground speed `speed_ms`.
pub(super) fn a_wheel_is_locked(vehicle: &Vehicle, s: &StateVector, speed_ms: f64) -> bool {
    let rules = &vehicle.params.stop_rules;
    speed_ms > rules.lock_check_min_speed_ms
        && (0..4).any(|i| {
            s[ix::WHEEL_SPEED + i].abs() * vehicle.tyres.unloaded_radius_m
                < rules.locked_rim_speed_share * speed_ms
        })
}

/// The spin violation (c5), if the car has spun: too much body slip or
/// heading error at speed.
pub(super) fn spin(
    rules: &StopRuleParams,
    s: &StateVector,
    place: &Place,
    t: f64,
) -> Option<Violation> {
    let heading_err = place.heading_error_rad;
    // A lateral speed at most a quarter of the forward one is a body slip of at
    // most atan(1/4) ≈ 14°, below the threshold whatever the rounding (the
    // validation keeps `spin_body_slip_deg` ≥ 15°): the answer without the
    // atan2 (NaN takes the full test). The 0.25 is that bound, not a rule.
    let heading_spins = heading_err.abs().to_degrees() > rules.spin_heading_error_deg;
    // `max(1e-3)`: numerical guard (a forward speed of zero or below), not physics.
    if s[ix::V].abs() <= 0.25 * s[ix::U].max(1e-3) && !heading_spins {
        return None;
    }
    let beta = s[ix::V].atan2(s[ix::U].max(1e-3));
    if place.speed_ms > rules.spin_check_min_speed_ms
        && (beta.abs().to_degrees() > rules.spin_body_slip_deg
            || heading_err.abs().to_degrees() > rules.spin_heading_error_deg)
    {
        Some(Violation {
            kind: ViolationKind::Spin,
            detail: format!(
                "body slip {:.1}° / heading error {:.1}° at t = {t:.2} s, s = {:.1} m",
                beta.to_degrees(),
                heading_err.to_degrees(),
                place.s_m
            ),
            amount: (beta.abs().to_degrees() - rules.spin_body_slip_deg)
                .max(heading_err.abs().to_degrees() - rules.spin_heading_error_deg)
                .max(0.0)
                + rules.spin_min_amount_deg,
        })
    } else {
        None
    }
}

/// A state no car on a flat road reaches: the sign of an integration that has
/// gone unstable (a stiff mode beyond the step), caught before it turns into
/// a plausible-looking result (a car that "flies" off the road).
/// The bounds (`stop_rules.diverged_*`) are far outside any real motion on a flat road.
pub(super) fn unphysical(rules: &StopRuleParams, s: &StateVector) -> Option<String> {
    for i in 0..4 {
        if s[ix::BOUNCE + i].abs() > rules.diverged_bounce_m {
            return Some(format!(
                "wheel {} moved {:.2} m from its rest position",
                ["FL", "FR", "RL", "RR"][i],
                s[ix::BOUNCE + i]
            ));
        }
    }
    if s[ix::Z].abs() > rules.diverged_heave_m {
        return Some(format!("the body heaved {:.2} m", s[ix::Z]));
    }
    for (name, k) in [("roll", ix::ROLL), ("pitch", ix::PITCH)] {
        if s[k].abs() > rules.diverged_body_angle_rad {
            return Some(format!("body {name} reached {:.0}°", s[k].to_degrees()));
        }
    }
    None
}

/// An angle wrapped into (−π, π].
#[inline]
pub(super) fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    // fmod(a, 2π) is a itself when |a| < 2π: no call to fmod then.
    let mut x = if a.abs() < two_pi { a } else { a % two_pi };
    if x > std::f64::consts::PI {
        x -= two_pi;
    } else if x < -std::f64::consts::PI {
        x += two_pi;
    }
    x
}

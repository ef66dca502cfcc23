//! The driver: steering-wheel angle, pedals and gear as functions of time.
//!
//! The paper's driver is open loop: piecewise-linear actions whose breakpoints
//! are parameters (paper §2.3, eq. 1). [`DriverPlan`] holds the 19 such
//! parameters that the optimiser varies, [`StartState`] the start conditions
//! (speed, gear and the lateral start position `Ay`, the 20th decision
//! variable). [`PlanDriver`] turns a plan into inputs.
//!
//! Closed-loop drivers (used by the validation tests: a launch for 0–100 km/h,
//! a steering ramp at constant speed) implement the same [`Driver`] trait:
//! they are sampled at the controller rate and hold their outputs in between.

use serde::{Deserialize, Serialize};

use crate::ParamError;

/// What the driver does at an instant (paper eq. 1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DriverInputs {
    /// Steering-wheel angle δh [rad], positive = left (ISO 8855).
    pub steering_wheel_rad: f64,
    /// Brake pedal δb, [0, 1].
    pub brake: f64,
    /// Accelerator pedal δa, [0, 1].
    pub throttle: f64,
    /// Clutch pedal δc, [0, 1] (1 = fully pressed, disengaged).
    pub clutch: f64,
    /// Requested gear δg: −1 reverse, 0 neutral, 1.. forward.
    pub gear: i8,
    /// Hand brake δe, [0, 1] (acts on the rear wheels, bypasses ABS).
    pub handbrake: f64,
}

/// What a closed-loop driver can see when it is sampled.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    pub time_s: f64,
    /// Speed of the centre of gravity [m/s].
    pub speed_ms: f64,
    /// Longitudinal and lateral acceleration of the CG [m/s²].
    pub ax_ms2: f64,
    pub ay_ms2: f64,
    /// Yaw rate [rad/s].
    pub yaw_rate_rads: f64,
    /// Engine speed [rpm].
    pub engine_rpm: f64,
    /// Gear engaged now.
    pub gear: i8,
    /// Position along the track and offset [m].
    pub s_m: f64,
    pub n_m: f64,
    /// Heading error relative to the centre line [rad].
    pub heading_error_rad: f64,
    /// Largest slip ratio of the driven (front) wheels [-]: what a driver feels as wheelspin.
    pub drive_slip: f64,
    /// Position of the CG in the world [m] and heading of the car [rad]
    /// (continuous: it counts whole turns).
    pub x_m: f64,
    pub y_m: f64,
    pub yaw_rad: f64,
    /// Lateral velocity of the CG in the car's frame [m/s].
    pub lateral_speed_ms: f64,
}

/// A driver model.
pub trait Driver {
    /// Sampled at the controller period; closed-loop drivers update here.
    fn sample(&mut self, _obs: &Observation) {}
    /// The inputs at time `t` (may be called at integrator sub-steps).
    fn inputs(&self, t_s: f64) -> DriverInputs;
}

/// Start conditions of a manoeuvre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StartState {
    /// Speed at A [km/h].
    pub speed_kmh: f64,
    /// Gear engaged at A.
    pub gear: i8,
    /// Lateral start position at A, positive to the left of the centre line [m] (the paper's Ay).
    pub lateral_offset_m: f64,
    /// Heading at A relative to the centre line, positive to the left [deg]
    /// (a flying start on a racing line that crosses the centre line at an angle).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub heading_offset_deg: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

/// The 19 driver-action parameters (times in s from A, steering in degrees
/// of steering-wheel angle, pedals in [0, 1]). Profiles, in order:
///
/// * δh: 0 until `steer_start_s`, ramp to `steer_turn_in_deg` at `steer_turn_in_s`,
///   to `steer_peak_deg` at `steer_peak_s`, hold until `steer_unwind_s`,
///   back to 0 at `steer_straight_s`.
/// * δb: 0 until `brake_on_s`, ramp to `brake_peak` at `brake_peak_s`,
///   trail off to `brake_trail` at `brake_trail_s`, release to 0 at `brake_off_s`.
/// * δa: 1 until `throttle_lift_s`, 0 after a lift of [`DriverTiming::lift_duration_s`],
///   ramp from `throttle_reapply_s` to `throttle_part` at `throttle_part_s`, to 1 at `throttle_full_s`.
/// * gear: `corner_gear` requested [`DriverTiming::downshift_after_brake_s`] after `brake_on_s`
///   (heel-and-toe: the shift controller blips the throttle to match revs).
///
/// Breakpoint times that come out of order are made non-decreasing (a later
/// breakpoint is moved up to the earlier one), never rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverPlan {
    pub steer_start_s: f64,
    pub steer_turn_in_s: f64,
    pub steer_turn_in_deg: f64,
    pub steer_peak_s: f64,
    pub steer_peak_deg: f64,
    pub steer_unwind_s: f64,
    pub steer_straight_s: f64,
    pub brake_on_s: f64,
    pub brake_peak_s: f64,
    pub brake_peak: f64,
    pub brake_trail_s: f64,
    pub brake_trail: f64,
    pub brake_off_s: f64,
    pub throttle_lift_s: f64,
    pub throttle_reapply_s: f64,
    pub throttle_part: f64,
    pub throttle_part_s: f64,
    pub throttle_full_s: f64,
    pub corner_gear: i8,
}

/// Fixed timing details of the plan (not decision variables).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverTiming {
    /// How long lifting off the throttle takes [s].
    pub lift_duration_s: f64,
    /// Delay from brake application to the downshift request [s].
    pub downshift_after_brake_s: f64,
}

/// The driver file's contents.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriverFile {
    pub name: String,
    #[serde(default)]
    pub notes: String,
    pub start: StartState,
    pub plan: DriverPlan,
    pub timing: DriverTiming,
}

/// Names of the decision vector's components, in order: the 19 plan
/// parameters, then `start_lateral_offset_m` (Ay).
pub const DECISION_NAMES: [&str; 20] = [
    "steer_start_s",
    "steer_turn_in_s",
    "steer_turn_in_deg",
    "steer_peak_s",
    "steer_peak_deg",
    "steer_unwind_s",
    "steer_straight_s",
    "brake_on_s",
    "brake_peak_s",
    "brake_peak",
    "brake_trail_s",
    "brake_trail",
    "brake_off_s",
    "throttle_lift_s",
    "throttle_reapply_s",
    "throttle_part",
    "throttle_part_s",
    "throttle_full_s",
    "corner_gear",
    "start_lateral_offset_m",
];

impl DriverFile {
    /// Parses and validates a driver file.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ParamError> {
        let d: DriverFile = toml::from_str(text).map_err(|e| ParamError::parse(file, e))?;
        d.validate(file)?;
        Ok(d)
    }

    /// Checks ranges; `n_gears` is the number of forward gears of the car.
    pub fn validate(&self, file: &str) -> Result<(), ParamError> {
        let s = &self.start;
        if !(s.speed_kmh.is_finite() && (0.0..=350.0).contains(&s.speed_kmh)) {
            return Err(ParamError::invalid(
                file,
                "start.speed_kmh",
                format!("must lie in [0, 350], got {}", s.speed_kmh),
            ));
        }
        if !(-1..=8).contains(&s.gear) {
            return Err(ParamError::invalid(
                file,
                "start.gear",
                format!("must lie in [-1, 8], got {}", s.gear),
            ));
        }
        if !(s.lateral_offset_m.is_finite() && s.lateral_offset_m.abs() <= 20.0) {
            return Err(ParamError::invalid(
                file,
                "start.lateral_offset_m",
                "must be finite and within ±20 m",
            ));
        }
        if !(s.heading_offset_deg.is_finite() && s.heading_offset_deg.abs() <= 45.0) {
            return Err(ParamError::invalid(
                file,
                "start.heading_offset_deg",
                "must be finite and within ±45°",
            ));
        }
        let t = &self.timing;
        if !(t.lift_duration_s.is_finite() && t.lift_duration_s > 0.0 && t.lift_duration_s <= 2.0) {
            return Err(ParamError::invalid(
                file,
                "timing.lift_duration_s",
                "must lie in (0, 2] s",
            ));
        }
        if !(t.downshift_after_brake_s.is_finite()
            && (0.0..=10.0).contains(&t.downshift_after_brake_s))
        {
            return Err(ParamError::invalid(
                file,
                "timing.downshift_after_brake_s",
                "must lie in [0, 10] s",
            ));
        }
        self.plan.validate(file)
    }

    /// The decision vector of this driver file (19 plan values, then Ay).
    pub fn decision(&self) -> Vec<f64> {
        let mut v = self.plan.to_vector();
        v.push(self.start.lateral_offset_m);
        v
    }

    /// A copy with the plan and Ay taken from a decision vector.
    pub fn with_decision(&self, file: &str, d: &[f64]) -> Result<DriverFile, ParamError> {
        if d.len() != DECISION_NAMES.len() {
            return Err(ParamError::invalid(
                file,
                "decision",
                format!(
                    "expected {} values ({}), got {}",
                    DECISION_NAMES.len(),
                    DECISION_NAMES.join(", "),
                    d.len()
                ),
            ));
        }
        for (i, v) in d.iter().enumerate() {
            if !v.is_finite() {
                return Err(ParamError::invalid(
                    file,
                    DECISION_NAMES[i],
                    "must be a finite number",
                ));
            }
        }
        let mut out = self.clone();
        out.plan = DriverPlan::from_vector(file, &d[..19])?;
        out.start.lateral_offset_m = d[19];
        out.validate(file)?;
        Ok(out)
    }

    /// The mirror image: steering (and the start offset) change sign.
    pub fn mirrored(&self) -> DriverFile {
        let mut m = self.clone();
        m.plan.steer_turn_in_deg = -m.plan.steer_turn_in_deg;
        m.plan.steer_peak_deg = -m.plan.steer_peak_deg;
        m.start.lateral_offset_m = -m.start.lateral_offset_m;
        m
    }
}

impl DriverPlan {
    fn validate(&self, file: &str) -> Result<(), ParamError> {
        let v = self.to_vector();
        for (i, x) in v.iter().enumerate() {
            if !x.is_finite() {
                return Err(ParamError::invalid(
                    file,
                    &format!("plan.{}", DECISION_NAMES[i]),
                    "must be finite",
                ));
            }
        }
        let times = [
            ("steer_start_s", self.steer_start_s),
            ("steer_turn_in_s", self.steer_turn_in_s),
            ("steer_peak_s", self.steer_peak_s),
            ("steer_unwind_s", self.steer_unwind_s),
            ("steer_straight_s", self.steer_straight_s),
            ("brake_on_s", self.brake_on_s),
            ("brake_peak_s", self.brake_peak_s),
            ("brake_trail_s", self.brake_trail_s),
            ("brake_off_s", self.brake_off_s),
            ("throttle_lift_s", self.throttle_lift_s),
            ("throttle_reapply_s", self.throttle_reapply_s),
            ("throttle_part_s", self.throttle_part_s),
            ("throttle_full_s", self.throttle_full_s),
        ];
        for (name, t) in times {
            if !(0.0..=600.0).contains(&t) {
                return Err(ParamError::invalid(
                    file,
                    &format!("plan.{name}"),
                    format!("time must lie in [0, 600] s, got {t}"),
                ));
            }
        }
        for (name, x) in [
            ("brake_peak", self.brake_peak),
            ("brake_trail", self.brake_trail),
            ("throttle_part", self.throttle_part),
        ] {
            if !(0.0..=1.0).contains(&x) {
                return Err(ParamError::invalid(
                    file,
                    &format!("plan.{name}"),
                    format!("pedal must lie in [0, 1], got {x}"),
                ));
            }
        }
        for (name, x) in [
            ("steer_turn_in_deg", self.steer_turn_in_deg),
            ("steer_peak_deg", self.steer_peak_deg),
        ] {
            if x.abs() > 900.0 {
                return Err(ParamError::invalid(
                    file,
                    &format!("plan.{name}"),
                    "steering-wheel angle must lie within ±900°",
                ));
            }
        }
        if !(1..=8).contains(&self.corner_gear) {
            return Err(ParamError::invalid(
                file,
                "plan.corner_gear",
                format!("must be a forward gear 1..8, got {}", self.corner_gear),
            ));
        }
        Ok(())
    }

    /// The 19 values in [`DECISION_NAMES`] order.
    pub fn to_vector(&self) -> Vec<f64> {
        vec![
            self.steer_start_s,
            self.steer_turn_in_s,
            self.steer_turn_in_deg,
            self.steer_peak_s,
            self.steer_peak_deg,
            self.steer_unwind_s,
            self.steer_straight_s,
            self.brake_on_s,
            self.brake_peak_s,
            self.brake_peak,
            self.brake_trail_s,
            self.brake_trail,
            self.brake_off_s,
            self.throttle_lift_s,
            self.throttle_reapply_s,
            self.throttle_part,
            self.throttle_part_s,
            self.throttle_full_s,
            f64::from(self.corner_gear),
        ]
    }

    /// From 19 values in [`DECISION_NAMES`] order. The gear must be a whole number.
    pub fn from_vector(file: &str, v: &[f64]) -> Result<Self, ParamError> {
        if v.len() != 19 {
            return Err(ParamError::invalid(
                file,
                "plan",
                format!("expected 19 values, got {}", v.len()),
            ));
        }
        let g = v[18];
        if g.fract() != 0.0 || !(1.0..=8.0).contains(&g) {
            return Err(ParamError::invalid(
                file,
                "corner_gear",
                format!("must be a whole forward gear 1..8, got {g}"),
            ));
        }
        let p = DriverPlan {
            steer_start_s: v[0],
            steer_turn_in_s: v[1],
            steer_turn_in_deg: v[2],
            steer_peak_s: v[3],
            steer_peak_deg: v[4],
            steer_unwind_s: v[5],
            steer_straight_s: v[6],
            brake_on_s: v[7],
            brake_peak_s: v[8],
            brake_peak: v[9],
            brake_trail_s: v[10],
            brake_trail: v[11],
            brake_off_s: v[12],
            throttle_lift_s: v[13],
            throttle_reapply_s: v[14],
            throttle_part: v[15],
            throttle_part_s: v[16],
            throttle_full_s: v[17],
            corner_gear: g as i8,
        };
        p.validate(file)?;
        Ok(p)
    }
}

/// A piecewise-linear function of time, constant outside its breakpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    points: Vec<(f64, f64)>,
}

impl Profile {
    /// Breakpoint times are made non-decreasing (each at least the previous).
    pub fn new(mut points: Vec<(f64, f64)>) -> Self {
        for i in 1..points.len() {
            if points[i].0 < points[i - 1].0 {
                points[i].0 = points[i - 1].0;
            }
        }
        Profile { points }
    }

    /// Value at `t`.
    #[inline]
    pub fn at(&self, t: f64) -> f64 {
        let p = &self.points;
        match p.len() {
            0 => 0.0,
            _ if t <= p[0].0 => p[0].1,
            _ => {
                for w in p.windows(2) {
                    let (t0, v0) = w[0];
                    let (t1, v1) = w[1];
                    if t <= t1 {
                        let span = t1 - t0;
                        return if span <= 0.0 {
                            v1
                        } else {
                            v0 + (v1 - v0) * (t - t0) / span
                        };
                    }
                }
                p[p.len() - 1].1
            }
        }
    }

    pub fn points(&self) -> &[(f64, f64)] {
        &self.points
    }
}

/// The open-loop driver of a [`DriverFile`].
#[derive(Debug, Clone)]
pub struct PlanDriver {
    pub steering_deg: Profile,
    pub brake: Profile,
    pub throttle: Profile,
    start_gear: i8,
    corner_gear: i8,
    downshift_s: f64,
}

impl PlanDriver {
    pub fn new(d: &DriverFile) -> Self {
        let p = &d.plan;
        let steering_deg = Profile::new(vec![
            (p.steer_start_s, 0.0),
            (p.steer_turn_in_s, p.steer_turn_in_deg),
            (p.steer_peak_s, p.steer_peak_deg),
            (p.steer_unwind_s, p.steer_peak_deg),
            (p.steer_straight_s, 0.0),
        ]);
        let brake = Profile::new(vec![
            (p.brake_on_s, 0.0),
            (p.brake_peak_s, p.brake_peak),
            (p.brake_trail_s, p.brake_trail),
            (p.brake_off_s, 0.0),
        ]);
        let throttle = Profile::new(vec![
            (p.throttle_lift_s, 1.0),
            (p.throttle_lift_s + d.timing.lift_duration_s, 0.0),
            (p.throttle_reapply_s, 0.0),
            (p.throttle_part_s, p.throttle_part),
            (p.throttle_full_s, 1.0),
        ]);
        PlanDriver {
            steering_deg,
            brake,
            throttle,
            start_gear: d.start.gear,
            corner_gear: p.corner_gear,
            downshift_s: p.brake_on_s + d.timing.downshift_after_brake_s,
        }
    }
}

impl Driver for PlanDriver {
    #[inline]
    fn inputs(&self, t: f64) -> DriverInputs {
        DriverInputs {
            steering_wheel_rad: self.steering_deg.at(t).to_radians(),
            brake: self.brake.at(t).clamp(0.0, 1.0),
            throttle: self.throttle.at(t).clamp(0.0, 1.0),
            clutch: 0.0,
            gear: if t < self.downshift_s {
                self.start_gear
            } else {
                self.corner_gear
            },
            handbrake: 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_interpolates_and_sorts() {
        let p = Profile::new(vec![(1.0, 0.0), (2.0, 10.0), (1.5, 20.0), (3.0, 0.0)]);
        assert_eq!(p.at(0.0), 0.0);
        assert_eq!(p.at(1.5), 5.0);
        // (1.5, 20) was moved to t = 2.0: a step from 10 to 20 at t = 2.
        assert_eq!(p.at(2.5), 10.0);
        assert_eq!(p.at(5.0), 0.0);
    }
}

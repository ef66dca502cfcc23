//! A closed-loop racing driver: it follows a reference line at a target
//! speed, on any section and with any car.
//!
//! - **Steering** — Kapania & Gerdes' feedback–feedforward law with a
//!   lookahead (Vehicle System Dynamics 53(12), 2015). The road-wheel angle
//!   is `δ = δ_ff − k_p (e + x_la sin Δψ)`: `e` is the car's lateral distance
//!   from the line (left positive), `Δψ` its heading error, `x_la` a
//!   speed-dependent lookahead. The feed-forward is the steady-state
//!   steering for the line's curvature a short preview ahead, from the car's
//!   own envelope runs: `δh_ff = (i L + K v²) κ`, `i L` the kinematic part and
//!   `K` the measured understeer gradient (steering-wheel angle per m/s²).
//! - **Pedals** — the target speed profile (QSS on the line with a share of
//!   the envelope) read `preview_s` ahead: its acceleration as feed-forward
//!   plus a PI loop on the speed error gives an acceleration command, turned
//!   into throttle against the envelope's traction and into brake against
//!   its braking, both measured from coasting (drag and rolling resistance).
//! - **Gears** — by engine speed ([`Vehicle::gear_choice`]); the shift
//!   controller of the simulator declutches, blips and re-engages.
//!
//! It is sampled at the controller rate and holds its outputs in between,
//! like the car's ECU. It sees the line and the target only within its
//! preview (at most the larger of the lookahead and the speed preview).

use serde::{Deserialize, Serialize};

use crate::driver::{Driver, DriverInputs, Observation};
use crate::envelope::Envelope;
use crate::line::LineProfile;
use crate::model::{Vehicle, G};
use crate::qss::{EnvelopeUse, QssProfile};
use crate::track::wrap_to_pi;
use crate::ParamError;

/// The closed-loop driver file (`data/drivers/closed_loop.toml`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopFile {
    pub name: String,
    #[serde(default)]
    pub notes: String,
    pub steering: SteeringParams,
    pub speed: SpeedParams,
    pub gears: GearParams,
    pub line: LineParams,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteeringParams {
    /// Feedback gain `k_p`: road-wheel angle per metre of lookahead error [rad/m].
    pub lateral_gain_rad_per_m: f64,
    /// Lookahead `x_la = max(lookahead_min_m, lookahead_time_s × v)`.
    pub lookahead_min_m: f64,
    pub lookahead_time_s: f64,
    /// The feed-forward reads the line's curvature this far ahead in time [s].
    pub feedforward_preview_s: f64,
    /// Fastest steering-wheel rate [deg/s].
    pub max_rate_degs: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedParams {
    /// The target is read this far ahead in time [s].
    pub preview_s: f64,
    /// Proportional gain of the speed loop [1/s].
    pub gain_per_s: f64,
    /// Integral gain of the speed loop [1/s²].
    pub integral_per_s2: f64,
    /// Shares of the envelope the target speed asks for, (0, 1].
    pub lateral_use: f64,
    pub longitudinal_use: f64,
    /// Outside the line by more than this in a corner, the throttle is eased
    /// off, down to nothing at `wide_error_full_lift_m` [m].
    pub wide_error_start_m: f64,
    pub wide_error_full_lift_m: f64,
    /// Body slip towards the inside of the corner beyond this eases the brake,
    /// released completely at `oversteer_slip_full_release_deg` [deg].
    pub oversteer_slip_start_deg: f64,
    pub oversteer_slip_full_release_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GearParams {
    /// Upshift once the engine passes this speed [rpm].
    pub upshift_rpm: f64,
    /// A downshift must leave the engine this far below `upshift_rpm` [rpm].
    pub hysteresis_rpm: f64,
    /// No new gear request within this time of the last [s].
    pub min_hold_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineParams {
    /// The reference line keeps the tyres this far inside the road edges [m].
    pub edge_margin_m: f64,
}

impl ClosedLoopFile {
    /// The built-in driver (`data/drivers/closed_loop.toml`).
    pub fn builtin() -> ClosedLoopFile {
        // Compiled in and covered by tests; failing here is a build defect.
        Self::from_toml("closed_loop.toml", crate::defaults::CLOSED_LOOP_DRIVER_TOML)
            .expect("built-in closed-loop driver is valid")
    }

    pub fn from_toml(file: &str, text: &str) -> Result<ClosedLoopFile, ParamError> {
        let d: ClosedLoopFile = toml::from_str(text).map_err(|e| ParamError::parse(file, e))?;
        d.validate(file)?;
        Ok(d)
    }

    pub fn validate(&self, file: &str) -> Result<(), ParamError> {
        let check = |field: &str, x: f64, lo: f64, hi: f64| {
            if x.is_finite() && x >= lo && x <= hi {
                Ok(())
            } else {
                Err(ParamError::invalid(
                    file,
                    field,
                    format!("must lie in [{lo}, {hi}], got {x}"),
                ))
            }
        };
        let s = &self.steering;
        check(
            "steering.lateral_gain_rad_per_m",
            s.lateral_gain_rad_per_m,
            0.0,
            1.0,
        )?;
        check("steering.lookahead_min_m", s.lookahead_min_m, 0.0, 100.0)?;
        check("steering.lookahead_time_s", s.lookahead_time_s, 0.0, 3.0)?;
        check(
            "steering.feedforward_preview_s",
            s.feedforward_preview_s,
            0.0,
            1.0,
        )?;
        check("steering.max_rate_degs", s.max_rate_degs, 10.0, 3000.0)?;
        let v = &self.speed;
        check("speed.preview_s", v.preview_s, 0.0, 3.0)?;
        check("speed.gain_per_s", v.gain_per_s, 0.0, 20.0)?;
        check("speed.integral_per_s2", v.integral_per_s2, 0.0, 20.0)?;
        check("speed.lateral_use", v.lateral_use, 0.3, 1.0)?;
        check("speed.longitudinal_use", v.longitudinal_use, 0.3, 1.0)?;
        check("speed.wide_error_start_m", v.wide_error_start_m, 0.0, 10.0)?;
        check(
            "speed.wide_error_full_lift_m",
            v.wide_error_full_lift_m,
            v.wide_error_start_m,
            20.0,
        )?;
        check(
            "speed.oversteer_slip_start_deg",
            v.oversteer_slip_start_deg,
            0.0,
            20.0,
        )?;
        check(
            "speed.oversteer_slip_full_release_deg",
            v.oversteer_slip_full_release_deg,
            v.oversteer_slip_start_deg,
            30.0,
        )?;
        let g = &self.gears;
        check("gears.upshift_rpm", g.upshift_rpm, 1000.0, 20_000.0)?;
        check("gears.hysteresis_rpm", g.hysteresis_rpm, 0.0, 5000.0)?;
        check("gears.min_hold_s", g.min_hold_s, 0.0, 5.0)?;
        check("line.edge_margin_m", self.line.edge_margin_m, 0.0, 5.0)
    }

    /// The share of the envelope its target speed asks for.
    pub fn envelope_use(&self) -> EnvelopeUse {
        EnvelopeUse {
            lateral: self.speed.lateral_use,
            traction: self.speed.longitudinal_use,
            braking: self.speed.longitudinal_use,
        }
    }
}

/// What the driver carries from one instant to the next: where a chained
/// section's driver takes over (times on the chain's clock).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FollowerState {
    pub steering_wheel_rad: f64,
    pub throttle: f64,
    pub brake: f64,
    pub gear: i8,
    pub last_shift_s: Option<f64>,
    pub integral: f64,
    pub last_sample_s: Option<f64>,
}

/// The driver while it drives.
pub struct LineFollower<'a> {
    file: &'a ClosedLoopFile,
    vehicle: &'a Vehicle,
    envelope: &'a Envelope,
    line: &'a LineProfile,
    target: &'a QssProfile,
    /// Drag and rolling resistance at speed v: `a_coast = −(drag_per_v2 v² + rolling)`.
    drag_per_v2: f64,
    rolling_ms2: f64,
    steering_wheel_rad: f64,
    throttle: f64,
    brake: f64,
    gear: i8,
    last_shift_s: f64,
    integral: f64,
    last_sample_s: Option<f64>,
}

impl<'a> LineFollower<'a> {
    /// A driver on `line` at `target`, starting in `gear`; `air_density_kgm3`
    /// sets the drag it expects when coasting.
    pub fn new(
        file: &'a ClosedLoopFile,
        vehicle: &'a Vehicle,
        envelope: &'a Envelope,
        line: &'a LineProfile,
        target: &'a QssProfile,
        gear: i8,
        air_density_kgm3: f64,
    ) -> Self {
        let p = &vehicle.params;
        let drag_per_v2 = 0.5 * air_density_kgm3 * p.aero.drag_area_m2 / p.mass.total_kg;
        let mut d = LineFollower {
            file,
            vehicle,
            envelope,
            line,
            target,
            drag_per_v2,
            rolling_ms2: p.aero.rolling_resistance * G,
            steering_wheel_rad: 0.0,
            throttle: 0.0,
            brake: 0.0,
            gear,
            last_shift_s: f64::NEG_INFINITY,
            integral: 0.0,
            last_sample_s: None,
        };
        // Start on the feed-forward for the line at A, with the target's pedal.
        let (v0, a0) = target.at(0.0);
        d.steering_wheel_rad = d.feedforward(0.0, v0);
        d.set_pedals(a0, v0);
        d
    }

    /// Its state now.
    pub fn state(&self) -> FollowerState {
        FollowerState {
            steering_wheel_rad: self.steering_wheel_rad,
            throttle: self.throttle,
            brake: self.brake,
            gear: self.gear,
            last_shift_s: self.last_shift_s.is_finite().then_some(self.last_shift_s),
            integral: self.integral,
            last_sample_s: self.last_sample_s,
        }
    }

    /// Takes over from another driver's state (a chained section).
    pub fn resume(&mut self, s: &FollowerState) {
        self.steering_wheel_rad = s.steering_wheel_rad;
        self.throttle = s.throttle;
        self.brake = s.brake;
        self.gear = s.gear;
        self.last_shift_s = s.last_shift_s.unwrap_or(f64::NEG_INFINITY);
        self.integral = s.integral;
        self.last_sample_s = s.last_sample_s;
    }

    /// Steady-state steering-wheel angle for the line's curvature ahead of `s`.
    fn feedforward(&self, s_m: f64, speed_ms: f64) -> f64 {
        let ahead = s_m + speed_ms * self.file.steering.feedforward_preview_s;
        let kappa = self.line.at(ahead).curvature_per_m;
        (self.envelope.kinematic_steer_rad_m
            + self.envelope.understeer_rad_s2_per_m * speed_ms * speed_ms)
            * kappa
    }

    /// Pedals for an acceleration command at a speed.
    fn set_pedals(&mut self, a_cmd: f64, speed_ms: f64) {
        let coast = -(self.drag_per_v2 * speed_ms * speed_ms + self.rolling_ms2);
        if a_cmd >= coast {
            let span = (self.envelope.traction_at(speed_ms) - coast).max(0.3);
            self.throttle = ((a_cmd - coast) / span).clamp(0.0, 1.0);
            self.brake = 0.0;
        } else {
            let span = self.envelope.braking_at(speed_ms).max(1.0);
            self.brake = ((coast - a_cmd) / span).clamp(0.0, 1.0);
            self.throttle = 0.0;
        }
    }
}

impl Driver for LineFollower<'_> {
    fn sample(&mut self, obs: &Observation) {
        let dt = self
            .last_sample_s
            .map_or(0.0, |t| (obs.time_s - t).max(0.0));
        self.last_sample_s = Some(obs.time_s);
        let st = &self.file.steering;
        let v = obs.speed_ms.max(0.5);
        let s = obs.s_m;

        // ---- steering: lookahead feedback on the line, feed-forward on its curvature
        let lp = self.line.at(s);
        let lateral_error = lp.lateral_offset_of(obs.x_m, obs.y_m);
        let heading_error = wrap_to_pi(obs.yaw_rad - lp.heading_rad);
        let lookahead = st.lookahead_min_m.max(st.lookahead_time_s * v);
        let e_la = lateral_error + lookahead * heading_error.sin();
        let ratio = self.vehicle.params.steering.ratio;
        let command = self.feedforward(s, v) - ratio * st.lateral_gain_rad_per_m * e_la;
        let max_step = st.max_rate_degs.to_radians() * dt.max(1e-3);
        self.steering_wheel_rad += (command - self.steering_wheel_rad).clamp(-max_step, max_step);

        // ---- pedals: where the car will be in `preview_s` against the target there,
        // the target's acceleration plus a PI loop on that difference
        let sp = &self.file.speed;
        let (v_target, a_target) = self.target.at(s + v * sp.preview_s);
        let v_predicted = obs.speed_ms + obs.ax_ms2 * sp.preview_s;
        let err = v_target - v_predicted;
        // Anti-windup: the integral only moves while the command is not saturated.
        let saturated = (self.throttle >= 1.0 && err > 0.0) || (self.brake >= 1.0 && err < 0.0);
        if !saturated {
            self.integral = (self.integral + err * dt).clamp(-3.0, 3.0);
        }
        let a_cmd = a_target + sp.gain_per_s * err + sp.integral_per_s2 * self.integral;
        self.set_pedals(a_cmd, obs.speed_ms);
        // Running wide of the line in a corner: lift, as a driver feathers the throttle
        // of a front-wheel-drive car whose front tyres cannot both corner and drive.
        let outward = -lp.curvature_per_m.signum() * lateral_error;
        let lift = ((outward - sp.wide_error_start_m)
            / (sp.wide_error_full_lift_m - sp.wide_error_start_m).max(1e-3))
        .clamp(0.0, 1.0);
        self.throttle *= 1.0 - lift;
        // The tail stepping out under trail braking (body slip towards the inside of
        // the corner): ease the brake, as a driver does to let the rear grip again.
        // |atan2(v, u)| ≤ |v| / u (u > 0): a lateral speed that bounds the body
        // slip below the start of the release, with a margin far above the
        // rounding, leaves the brake as it is (a release of 0 or −0), without
        // the atan2.
        let slip_bound_deg =
            obs.lateral_speed_ms.abs() / obs.speed_ms.max(1.0) * (180.0 / std::f64::consts::PI);
        let certainly_below = slip_bound_deg * (1.0 + 1e-9) < sp.oversteer_slip_start_deg
            && !lp.curvature_per_m.is_nan();
        if !certainly_below {
            let body_slip_deg = obs
                .lateral_speed_ms
                .atan2(obs.speed_ms.max(1.0))
                .to_degrees();
            let oversteer = -lp.curvature_per_m.signum() * body_slip_deg;
            let release = ((oversteer - sp.oversteer_slip_start_deg)
                / (sp.oversteer_slip_full_release_deg - sp.oversteer_slip_start_deg).max(1e-3))
            .clamp(0.0, 1.0);
            self.brake *= 1.0 - release;
        }

        // ---- gears
        let g = &self.file.gears;
        if obs.gear == self.gear && obs.time_s - self.last_shift_s >= g.min_hold_s {
            let next = self.vehicle.gear_choice(
                obs.gear,
                obs.speed_ms,
                obs.engine_rpm,
                g.upshift_rpm,
                g.hysteresis_rpm,
            );
            if next != self.gear {
                self.gear = next;
                self.last_shift_s = obs.time_s;
            }
        }
    }

    fn inputs(&self, _t: f64) -> DriverInputs {
        DriverInputs {
            steering_wheel_rad: self.steering_wheel_rad,
            brake: self.brake,
            throttle: self.throttle,
            clutch: 0.0,
            gear: self.gear,
            handbrake: 0.0,
        }
    }
}

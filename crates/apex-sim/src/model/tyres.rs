//! The four tyres: vertical load from the tyre's radial spring and damper,
//! slip at the contact patch, the tyre model's steady-state forces, and the
//! first-order relaxation of the forces towards them.
//!
//! Slip ratio `κ = (ω R_e − v_x)/max(|v_x|, 1 m/s)`, slip angle
//! `α = atan(v_y / max(|v_x|, 1 m/s))` in the wheel frame (ISO 8855),
//! `R_e = R0 − δ/3` (Pacejka 2012, §8.3, radial tyres). The lagged forces follow
//! the steady state: `dF/dt = λ (F_ss − F)` with `λ = (v_r + floor)/σ`
//! (Pacejka 2012, §7.2, the single-contact-point transient model), `v_r` the
//! rolling speed, raised to the slip speed × K/D once the tyre slips hard.

use nalgebra::{UnitComplex, Vector2};

use super::body::{wheel_rotation, BodyAngles, YawFrameForces};
use super::{ix, Body, StateVector};
use crate::lanes;
use crate::params::VehicleParams;
use crate::tyre::{TyreModel, TyreParams, WheelCoefficients, WheelForces, WheelInputs};

/// States the tyres own: the lagged longitudinal and lateral forces.
pub const STATES: std::ops::Range<usize> = ix::FX..ix::FY + 4;

/// The tyre model with the tyres' mounting on the car.
#[derive(Debug, Clone)]
pub struct Tyres {
    pub model: TyreParams,
    pub unloaded_radius_m: f64,
    pub vertical_stiffness_n_per_m: f64,
    pub vertical_damping_ns_per_m: f64,
    /// Relaxation lengths `σ_x`, `σ_y` [m].
    pub relaxation_length_x_m: f64,
    pub relaxation_length_y_m: f64,
    /// Static deflection of each tyre [m].
    pub static_deflection_m: [f64; 4],
    /// Each wheel's inclination to the road at rest, leaning towards +y [rad].
    pub static_lean_rad: [f64; 4],
    /// Share of the body's roll that reaches each wheel's inclination [-].
    pub roll_camber: [f64; 4],
    /// Slip is measured against at least this speed [m/s]
    /// (`tyre_contact.slip_speed_floor_ms`).
    pub slip_speed_floor_ms: f64,
    /// Extra speed in the relaxation rate [m/s] (`tyre_contact.relaxation_speed_floor_ms`).
    pub relaxation_speed_floor_ms: f64,
    /// Upper bound of the force lag rate [1/s] (`tyre_contact.max_relaxation_rate_per_s`).
    pub max_relaxation_rate_per_s: f64,
    /// The tyre model's coefficients in SIMD lanes (from `model`, made once).
    coefficients: WheelCoefficients,
}

impl Tyres {
    pub fn new(p: &VehicleParams, static_wheel_load_n: &[f64; 4]) -> Tyres {
        let model = p.tyre.clone();
        let k = model.vertical_stiffness_n_per_m();
        let (sigma_x, sigma_y) = model.relaxation_lengths_m();
        let s = &p.suspension;
        // Lean towards +y: negative camber leans a left wheel's top to −y.
        let cf = s.static_camber_front_deg.to_radians();
        let cr = s.static_camber_rear_deg.to_radians();
        Tyres {
            unloaded_radius_m: model.unloaded_radius_m(),
            vertical_stiffness_n_per_m: k,
            vertical_damping_ns_per_m: model.vertical_damping_ns_per_m(),
            relaxation_length_x_m: sigma_x,
            relaxation_length_y_m: sigma_y,
            static_deflection_m: static_wheel_load_n.map(|f| f / k),
            static_lean_rad: [cf, -cf, cr, -cr],
            roll_camber: super::suspension::per_corner(s.roll_camber_front, s.roll_camber_rear),
            coefficients: model.wheel_coefficients(),
            model,
            slip_speed_floor_ms: p.tyre_contact.slip_speed_floor_ms,
            relaxation_speed_floor_ms: p.tyre_contact.relaxation_speed_floor_ms,
            max_relaxation_rate_per_s: p.tyre_contact.max_relaxation_rate_per_s,
        }
    }

    /// Loaded radius of wheel `i` [m] for a bounce `dz` from equilibrium.
    #[inline]
    pub fn loaded_radius(&self, i: usize, dz: f64) -> f64 {
        self.unloaded_radius_m - self.static_deflection_m[i] + dz
    }

    /// Effective rolling radius: `R_e ≈ R0 − δ/3` (Pacejka 2012, §8.3 approximation for radial tyres).
    #[inline]
    pub fn rolling_radius(&self, i: usize, dz: f64) -> f64 {
        let deflection = (self.unloaded_radius_m - self.loaded_radius(i, dz)).max(0.0);
        self.unloaded_radius_m - deflection / 3.0
    }

    /// The lagged tyre forces of the state turned from the wheel frames into
    /// the yaw frame.
    #[inline]
    pub fn yaw_frame_forces(&self, s: &StateVector, steer: &UnitComplex<f64>) -> YawFrameForces {
        let mut forces = YawFrameForces {
            fx_n: [0.0; 4],
            fy_n: [0.0; 4],
        };
        for i in 0..4 {
            let force = Vector2::new(s[ix::FX + i], s[ix::FY + i]);
            let f = wheel_rotation(i, steer).transform_vector(&force);
            (forces.fx_n[i], forces.fy_n[i]) = (f.x, f.y);
        }
        forces
    }

    /// Each wheel's slip ratio from the state alone (what the ECU senses).
    #[inline]
    pub fn slip_ratios(&self, body: &Body, s: &StateVector, steer: &UnitComplex<f64>) -> [f64; 4] {
        let velocity_cg = Vector2::new(s[ix::U], s[ix::V]);
        std::array::from_fn(|i| {
            let contact = body.contact_velocity(i, &velocity_cg, s[ix::YAW_RATE], steer);
            let re = self.rolling_radius(i, s[ix::BOUNCE + i]);
            slip_ratio(
                s[ix::WHEEL_SPEED + i],
                re,
                contact.x,
                self.slip_speed_floor_ms,
            )
        })
    }

    /// Loads, slips and the tyre model's steady-state forces at each contact patch.
    #[inline]
    pub fn contact(
        &self,
        body: &Body,
        s: &StateVector,
        angles: &BodyAngles,
        road_friction: f64,
    ) -> Contact {
        let velocity_cg = Vector2::new(s[ix::U], s[ix::V]);
        let mut fz = [0.0; 4];
        let mut kappa = [0.0; 4];
        let mut alpha = [0.0; 4];
        let mut contact_speed_ms = [0.0; 4];
        let mut rolling_speed_ms = [0.0; 4];
        for i in 0..4 {
            let dz = s[ix::BOUNCE + i];
            let deflection = self.static_deflection_m[i] - dz;
            fz[i] = (self.vertical_stiffness_n_per_m * deflection
                - self.vertical_damping_ns_per_m * s[ix::BOUNCE_RATE + i])
                .max(0.0);
            if deflection <= 0.0 {
                fz[i] = 0.0;
            }
            let contact_v = body.contact_velocity(i, &velocity_cg, s[ix::YAW_RATE], &angles.steer);
            let (vxw, vyw) = (contact_v.x, contact_v.y);
            let re = self.rolling_radius(i, dz);
            let omega = s[ix::WHEEL_SPEED + i];
            let denom = vxw.abs().max(self.slip_speed_floor_ms);
            kappa[i] = slip_ratio(omega, re, vxw, self.slip_speed_floor_ms);
            alpha[i] = vyw / denom; // its atan below, four wheels at once
            contact_speed_ms[i] = vxw;
            rolling_speed_ms[i] = omega * re;
        }
        alpha = lanes::atan4(alpha);
        let (sin_roll, _) = angles.roll;
        let inputs = WheelInputs {
            fz_n: fz,
            slip_ratio: kappa,
            slip_angle_rad: alpha,
            lean_rad: std::array::from_fn(|i| {
                self.static_lean_rad[i] - self.roll_camber[i] * sin_roll
            }),
            road_friction: [road_friction; 4],
        };
        Contact {
            load_n: fz,
            slip_ratio: kappa,
            slip_angle_rad: alpha,
            contact_speed_ms,
            rolling_speed_ms,
            steady: self
                .model
                .steady_state_wheels_with(&self.coefficients, &inputs),
        }
    }

    /// The lagged forces' rates towards the steady state, and the aligning
    /// moment of the lagged lateral force (pneumatic trail of the steady state).
    ///
    /// Relaxation: dF/dt = (v_r / σ)(F_ss − F) with the rolling speed v_r. Once the
    /// tyre slips hard (wheelspin at a standing start, lock-up) the carcass deflects
    /// at the slip speed times K/D rather than at the rolling speed: the force then
    /// builds at the rate of a deflecting carcass (k σ v_slip = K v_slip), not frozen.
    #[inline]
    pub fn relaxation(&self, s: &StateVector, contact: &Contact) -> (TyreRates, [f64; 4]) {
        let mut rates = TyreRates {
            fx: [0.0; 4],
            fy: [0.0; 4],
        };
        let mut aligning_moment_nm = [0.0; 4];
        for i in 0..4 {
            let ss = &contact.steady;
            let (vxw, rolling_i) = (contact.contact_speed_ms[i], contact.rolling_speed_ms[i]);
            let rolling = vxw.abs().max(rolling_i.abs());
            let slipping_x = (rolling_i - vxw).abs() * ss.slip_stiffness_over_peak[i];
            let rate_x = rolling.max(slipping_x) + self.relaxation_speed_floor_ms;
            let rate_y = rolling + self.relaxation_speed_floor_ms;
            let fx = s[ix::FX + i];
            let fy = s[ix::FY + i];
            let lambda_x =
                (rate_x / self.relaxation_length_x_m).min(self.max_relaxation_rate_per_s);
            let lambda_y =
                (rate_y / self.relaxation_length_y_m).min(self.max_relaxation_rate_per_s);
            rates.fx[i] = lambda_x * (ss.fx_n[i] - fx);
            rates.fy[i] = lambda_y * (ss.fy_n[i] - fy);
            aligning_moment_nm[i] = -ss.pneumatic_trail_m[i] * fy;
        }
        (rates, aligning_moment_nm)
    }
}

/// What each contact patch sees and the tyre model makes of it.
#[derive(Debug, Clone, Copy)]
pub struct Contact {
    pub load_n: [f64; 4],
    pub slip_ratio: [f64; 4],
    pub slip_angle_rad: [f64; 4],
    /// Contact-point speed along the wheel [m/s].
    pub contact_speed_ms: [f64; 4],
    /// Wheel spin × rolling radius [m/s].
    pub rolling_speed_ms: [f64; 4],
    /// The tyre model's steady-state forces.
    pub steady: WheelForces,
}

/// Rates of the lagged forces [N/s].
#[derive(Debug, Clone, Copy)]
pub struct TyreRates {
    pub fx: [f64; 4],
    pub fy: [f64; 4],
}

impl TyreRates {
    #[inline]
    pub fn write(&self, ds: &mut StateVector) {
        ds[ix::FX..ix::FX + 4].copy_from_slice(&self.fx);
        ds[ix::FY..ix::FY + 4].copy_from_slice(&self.fy);
    }
}

/// Longitudinal slip ratio `κ = (ω R_e − v_x) / max(|v_x|, floor)` of a wheel
/// turning at `omega` [rad/s] with rolling radius `re` [m] whose contact point
/// moves at `vxw` [m/s] along the wheel (ISO 8855; see [`crate::tyre`]).
#[inline]
fn slip_ratio(omega: f64, re: f64, vxw: f64, floor_ms: f64) -> f64 {
    (omega * re - vxw) / vxw.abs().max(floor_ms)
}

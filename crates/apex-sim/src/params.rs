//! Vehicle parameters: the static data of the model (`*Params`), read from TOML.
//!
//! Every field carries its unit in its name (`_m`, `_kg`, `_n_per_m`, `_deg`, …).
//! The data file (`data/vehicles/focus_st170.toml`) gives, next to each value,
//! its source or the reason for the choice. The structs here only describe the
//! shape and check that the values make physical sense ([`VehicleParams::validate`]).
//! They hold no defaults of their own, so a data file must be complete — except
//! for the fields added after the first vehicle files were written (the
//! controllers' and the model's finer constants, the `[tyre_contact]` and
//! `[stop_rules]` sections, marked "Absent: …" below), which take the shipped
//! car's value when a file leaves them out, so that older car files still load
//! and drive as before. The stop rules are not the car's but the run's; they
//! live here because the vehicle file is the one data file every run reads
//! (as it holds the controllers' sample period), next to the car it judges.

use serde::{Deserialize, Serialize};

use crate::tyre::TyreParams;
use crate::ParamError;

/// Everything that describes the car.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleParams {
    /// Human-readable name, e.g. "Ford Focus ST170 (track prepared)".
    pub name: String,
    pub mass: MassParams,
    pub geometry: GeometryParams,
    pub suspension: SuspensionParams,
    pub steering: SteeringParams,
    pub powertrain: PowertrainParams,
    pub brakes: BrakeParams,
    pub aero: AeroParams,
    pub tyre: TyreParams,
    /// How the model feeds the tyre model, whichever it is: the low-speed
    /// floors of slip and relaxation. Absent: the shipped values.
    #[serde(default)]
    pub tyre_contact: TyreContactParams,
    /// The rules that stop a run and size its violations. Absent: the
    /// shipped values (every field below).
    #[serde(default)]
    pub stop_rules: StopRuleParams,
}

/// Masses and inertias.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MassParams {
    /// Whole car including unsprung masses and driver [kg].
    pub total_kg: f64,
    /// Share of the static weight on the front axle, (0, 1).
    pub front_axle_share: f64,
    /// Unsprung mass of one front corner [kg].
    pub unsprung_front_kg: f64,
    /// Unsprung mass of one rear corner [kg].
    pub unsprung_rear_kg: f64,
    /// Centre-of-gravity height of the whole car above the road [m].
    pub cg_height_m: f64,
    /// Roll inertia of the sprung mass about its CG [kg m²].
    pub roll_inertia_kgm2: f64,
    /// Pitch inertia of the sprung mass about its CG [kg m²].
    pub pitch_inertia_kgm2: f64,
    /// Yaw inertia of the whole car about its CG [kg m²].
    pub yaw_inertia_kgm2: f64,
    /// Spin inertia of one wheel with tyre, brake disc and hub [kg m²].
    pub wheel_inertia_kgm2: f64,
}

/// Main dimensions and suspension geometry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GeometryParams {
    /// Distance between the axles [m].
    pub wheelbase_m: f64,
    /// Track width, front [m].
    pub track_front_m: f64,
    /// Track width, rear [m].
    pub track_rear_m: f64,
    /// Roll-centre height of the front suspension above the road [m].
    pub roll_centre_front_m: f64,
    /// Roll-centre height of the rear suspension above the road [m].
    pub roll_centre_rear_m: f64,
    /// Height of the side-view instant centre line at the axles [m]:
    /// sets the anti-dive (front) and anti-lift/anti-squat (rear) share.
    pub pitch_centre_m: f64,
    /// Overall width of the body, for the track-limit check [m].
    pub body_width_m: f64,
    /// Half width of a tyre's tread: the track-limit check places each
    /// tyre's outer edge this far outside its centre [m]. Absent: 0.1 m.
    #[serde(default = "defaults::tyre_half_width_m")]
    pub tyre_half_width_m: f64,
}

/// Springs, dampers, anti-roll bars, bump stops and camber behaviour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SuspensionParams {
    /// Vertical wheel rate of the spring at one front wheel [N/m].
    pub wheel_rate_front_n_per_m: f64,
    /// Vertical wheel rate of the spring at one rear wheel [N/m].
    pub wheel_rate_rear_n_per_m: f64,
    /// Anti-roll bar as the linear wheel rate it adds to each front wheel in pure roll [N/m].
    pub anti_roll_front_n_per_m: f64,
    /// Anti-roll bar, rear, as above [N/m].
    pub anti_roll_rear_n_per_m: f64,
    /// Damper rate at one front wheel [N s/m].
    pub damping_front_ns_per_m: f64,
    /// Damper rate at one rear wheel [N s/m].
    pub damping_rear_ns_per_m: f64,
    /// Free travel in bump before the bump stop touches [m].
    pub bump_stop_clearance_m: f64,
    /// Rate of the bump stop once touched [N/m].
    pub bump_stop_rate_n_per_m: f64,
    /// Static camber, front (negative: top of the wheel inboard) [deg].
    pub static_camber_front_deg: f64,
    /// Static camber, rear [deg].
    pub static_camber_rear_deg: f64,
    /// Share of body roll that reaches the wheel's inclination to the road, front, [0, 1]
    /// (1 = the wheel leans with the body, 0 = full camber recovery).
    pub roll_camber_front: f64,
    /// Same for the rear, [0, 1].
    pub roll_camber_rear: f64,
}

/// Steering system.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SteeringParams {
    /// Steering-wheel angle per road-wheel angle [-].
    pub ratio: f64,
    /// Torsional stiffness of the column and rack, referred to the road wheels [N m/rad].
    pub compliance_stiffness_nm_per_rad: f64,
    /// Damping of the same, referred to the road wheels [N m s/rad].
    pub compliance_damping_nms_per_rad: f64,
    /// Mechanical (caster) trail [m].
    pub caster_trail_m: f64,
}

/// Engine, clutch, gearbox, drive shafts, differential.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PowertrainParams {
    /// Full-load torque curve: `[engine speed rpm, torque N m]` pairs, rising rpm.
    pub full_load_torque: Vec<[f64; 2]>,
    /// Drag (engine-braking) torque at closed throttle: `[rpm, N m]` pairs (negative torque).
    pub drag_torque: Vec<[f64; 2]>,
    /// Idle speed held by the idle controller [rpm].
    pub idle_rpm: f64,
    /// Rev limiter cuts fuel above this speed [rpm].
    pub redline_rpm: f64,
    /// Time constant of the engine torque response [s].
    pub torque_lag_s: f64,
    /// Inertia of crankshaft, flywheel and clutch [kg m²].
    pub engine_inertia_kgm2: f64,
    /// Overall ratio (gear × final drive) of each forward gear, 1st first.
    pub overall_ratios: Vec<f64>,
    /// Overall ratio in reverse (positive number; reverse flips the sign).
    pub reverse_ratio: f64,
    /// Mechanical efficiency of gearbox and final drive, (0, 1].
    pub driveline_efficiency: f64,
    /// Torque the fully engaged clutch can transmit [N m].
    pub clutch_capacity_nm: f64,
    /// Torsional stiffness of both drive shafts together, at the wheels [N m/rad].
    pub shaft_stiffness_nm_per_rad: f64,
    /// Torsional damping of both drive shafts together [N m s/rad].
    pub shaft_damping_nms_per_rad: f64,
    /// Time the shift controller takes to open the clutch and change gear [s].
    pub shift_time_s: f64,
    /// Time to close the clutch after a gear change [s].
    pub clutch_engage_time_s: f64,
    /// The idle governor opens the throttle linearly over this many rpm below
    /// idle [rpm]. Absent: 300 rpm.
    #[serde(default = "defaults::idle_governor_band_rpm")]
    pub idle_governor_band_rpm: f64,
    /// The most throttle the idle governor opens, [0, 1]. Absent: 0.35.
    #[serde(default = "defaults::idle_governor_max_throttle")]
    pub idle_governor_max_throttle: f64,
    /// The rev limiter fades the fuel out over this many rpm above the redline [rpm].
    /// Absent: 100 rpm.
    #[serde(default = "defaults::rev_limiter_band_rpm")]
    pub rev_limiter_band_rpm: f64,
    /// Share of `shift_time_s` over which the shift controller opens the clutch
    /// (the lever moves through neutral after it), (0, 1]. Absent: 0.4.
    #[serde(default = "defaults::clutch_open_share_of_shift")]
    pub clutch_open_share_of_shift: f64,
    /// While the clutch closes after a downshift, the controller blips the
    /// throttle if the engine is this far below the new gear's speed [rpm].
    /// Absent: 200 rpm.
    #[serde(default = "defaults::blip_threshold_rpm")]
    pub blip_threshold_rpm: f64,
    /// Throttle of a rev-matching blip per 1000 rpm the engine is below the
    /// new gear's speed [1/1000 rpm]. Absent: 1.5.
    #[serde(default = "defaults::rev_match_throttle_per_1000_rpm")]
    pub rev_match_throttle_per_1000_rpm: f64,
}

/// Brakes, ABS and EBD.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BrakeParams {
    /// Sum of the brake torques of all four wheels at full pedal [N m].
    pub max_total_torque_nm: f64,
    /// Front share of the total brake torque, (0, 1).
    pub front_bias: f64,
    /// Time constant of pressure build-up and release in the calipers [s].
    pub pressure_lag_s: f64,
    /// ABS on (the paper's car: on).
    pub abs_enabled: bool,
    /// Slip ratio below which ABS releases pressure (negative).
    pub abs_release_slip: f64,
    /// Slip ratio above which ABS re-applies pressure (negative, > release).
    pub abs_reapply_slip: f64,
    /// Electronic brake-force distribution on.
    pub ebd_enabled: bool,
    /// EBD holds rear pressure when the rear slip is this much below the front slip.
    pub ebd_slip_margin: f64,
    /// Sample period of the ABS/EBD and shift controllers [s].
    pub controller_period_s: f64,
    /// The ABS's release time constant as a share of `pressure_lag_s` (the
    /// dump valve empties the caliper faster than the pedal fills it), (0, 1].
    /// Absent: 0.5.
    #[serde(default = "defaults::abs_release_lag_ratio")]
    pub abs_release_lag_ratio: f64,
    /// ABS/EBD work only with at least this much pedal, [0, 1). Absent: 0.01.
    #[serde(default = "defaults::abs_min_pedal")]
    pub abs_min_pedal: f64,
    /// ABS/EBD work only above this speed [m/s] (wheel slip is undefined at rest).
    /// Absent: 2 m/s.
    #[serde(default = "defaults::abs_min_speed_ms")]
    pub abs_min_speed_ms: f64,
    /// Full handbrake torque at one rear wheel as a multiple of that wheel's
    /// full service-brake torque [-]. Absent: 1.5.
    #[serde(default = "defaults::handbrake_torque_ratio")]
    pub handbrake_torque_ratio: f64,
}

/// Aerodynamics and rolling resistance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AeroParams {
    /// Drag coefficient × frontal area [m²].
    pub drag_area_m2: f64,
    /// Rolling-resistance coefficient of one tyre [-].
    pub rolling_resistance: f64,
    /// Wheel spin speed over which the rolling resistance fades in from
    /// standstill, `ω/(|ω| + ω_fade)`, so that it never pushes a wheel
    /// backwards [rad/s]. Absent: 0.5 rad/s.
    #[serde(default = "defaults::rolling_resistance_fade_rad_per_s")]
    pub rolling_resistance_fade_rad_per_s: f64,
}

/// The model's handling of the contact patch at low speed and of the tyre
/// force lag (`model::tyres`), the same for any tyre model. Judgements; a file
/// may leave out any of them (or the whole `[tyre_contact]` section).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TyreContactParams {
    /// Slip ratio and slip angle are measured against at least this speed,
    /// `κ = (ω R_e − v_x)/max(|v_x|, floor)`, so that they stay finite at
    /// standstill (far below the manoeuvres' speeds) [m/s], [0.1, 5].
    /// Absent: 1 m/s.
    #[serde(default = "defaults::slip_speed_floor_ms")]
    pub slip_speed_floor_ms: f64,
    /// Extra speed in the relaxation rate `λ = (v_r + floor)/σ`, so that the
    /// forces still build at standstill [m/s], [0.01, 5]. Absent: 0.3 m/s.
    #[serde(default = "defaults::relaxation_speed_floor_ms")]
    pub relaxation_speed_floor_ms: f64,
    /// Upper bound of the tyre-force lag rate [1/s], [10, 250]: 200/s is a
    /// 5-ms lag, below the model's 20-Hz validity band and inside RK4's
    /// stability region up to the largest step (λ·dt ≤ 2.78 at 10 ms).
    /// Absent: 200/s.
    #[serde(default = "defaults::max_relaxation_rate_per_s")]
    pub max_relaxation_rate_per_s: f64,
}

impl Default for TyreContactParams {
    fn default() -> Self {
        TyreContactParams {
            slip_speed_floor_ms: defaults::slip_speed_floor_ms(),
            relaxation_speed_floor_ms: defaults::relaxation_speed_floor_ms(),
            max_relaxation_rate_per_s: defaults::max_relaxation_rate_per_s(),
        }
    }
}

/// The stop rules and monitor thresholds of a run: definitions of the paper's
/// constraints (c3 locked wheels, c5 spin) and of "the run has failed", not
/// physics. Every field is a judgement; a file may leave out any of them (or
/// the whole `[stop_rules]` section) and get the value given.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StopRuleParams {
    /// A run has spun (c5) when the body slip at the CG exceeds this [deg],
    /// [15, 90]. (At least 15°: the spin check skips its `atan2` while the
    /// lateral speed is at most a quarter of the forward one, a body slip of at
    /// most atan(1/4) ≈ 14°.) Absent: 20°.
    #[serde(default = "defaults::spin_body_slip_deg")]
    pub spin_body_slip_deg: f64,
    /// ... or when the heading's error against the track's direction exceeds
    /// this [deg], [10, 180]. Absent: 60°.
    #[serde(default = "defaults::spin_heading_error_deg")]
    pub spin_heading_error_deg: f64,
    /// The spin check applies above this speed (body slip is undefined near
    /// rest) [m/s], [0, 30]. Absent: 3 m/s.
    #[serde(default = "defaults::spin_check_min_speed_ms")]
    pub spin_check_min_speed_ms: f64,
    /// A spin's violation is its excess over the thresholds plus this, so that
    /// a spin just at a threshold still counts [deg], [0, 10]. Absent: 1°.
    #[serde(default = "defaults::spin_min_amount_deg")]
    pub spin_min_amount_deg: f64,
    /// On a track, a car moving backwards faster than this has spun [m/s],
    /// [0, 10]. Absent: 0.5 m/s.
    #[serde(default = "defaults::rolling_back_speed_ms")]
    pub rolling_back_speed_ms: f64,
    /// A run stops early when a tyre is this far beyond the road edge: the car
    /// is in the wall [m], [0, 20]. Absent: 2 m.
    #[serde(default = "defaults::off_track_abort_m")]
    pub off_track_abort_m: f64,
    /// A wheel counts as locked (c3) only above this ground speed [m/s],
    /// [0, 30]. Absent: 5 m/s.
    #[serde(default = "defaults::lock_check_min_speed_ms")]
    pub lock_check_min_speed_ms: f64,
    /// ... when its rim turns slower than this share of the ground speed [-],
    /// [0, 0.5]. Absent: 0.05.
    #[serde(default = "defaults::locked_rim_speed_share")]
    pub locked_rim_speed_share: f64,
    /// The size of an unfinished run's violation is its shortfall as a share
    /// of A→C plus this, so that one that stops just short of C still counts
    /// as infeasible in the constraint handling [-], [0, 1]. Absent: 0.01.
    #[serde(default = "defaults::unfinished_min_amount")]
    pub unfinished_min_amount: f64,
    /// The integration has diverged when a wheel moves this far from its rest
    /// position (no car on a flat road does) [m], [0.05, 1]. Absent: 0.25 m.
    #[serde(default = "defaults::diverged_bounce_m")]
    pub diverged_bounce_m: f64,
    /// ... or the body heaves this far [m], [0.05, 2]. Absent: 0.5 m.
    #[serde(default = "defaults::diverged_heave_m")]
    pub diverged_heave_m: f64,
    /// ... or the body rolls or pitches this far [rad], [0.1, 1.5]. Absent: 0.6 rad.
    #[serde(default = "defaults::diverged_body_angle_rad")]
    pub diverged_body_angle_rad: f64,
}

impl Default for StopRuleParams {
    fn default() -> Self {
        StopRuleParams {
            spin_body_slip_deg: defaults::spin_body_slip_deg(),
            spin_heading_error_deg: defaults::spin_heading_error_deg(),
            spin_check_min_speed_ms: defaults::spin_check_min_speed_ms(),
            spin_min_amount_deg: defaults::spin_min_amount_deg(),
            rolling_back_speed_ms: defaults::rolling_back_speed_ms(),
            off_track_abort_m: defaults::off_track_abort_m(),
            lock_check_min_speed_ms: defaults::lock_check_min_speed_ms(),
            locked_rim_speed_share: defaults::locked_rim_speed_share(),
            unfinished_min_amount: defaults::unfinished_min_amount(),
            diverged_bounce_m: defaults::diverged_bounce_m(),
            diverged_heave_m: defaults::diverged_heave_m(),
            diverged_body_angle_rad: defaults::diverged_body_angle_rad(),
        }
    }
}

/// The values of the fields a vehicle file may leave out: the shipped car's
/// (`data/vehicles/focus_st170.toml` states their sources; all are judgements).
mod defaults {
    pub fn idle_governor_band_rpm() -> f64 {
        300.0
    }
    pub fn idle_governor_max_throttle() -> f64 {
        0.35
    }
    pub fn rev_limiter_band_rpm() -> f64 {
        100.0
    }
    pub fn clutch_open_share_of_shift() -> f64 {
        0.4
    }
    pub fn blip_threshold_rpm() -> f64 {
        200.0
    }
    pub fn rev_match_throttle_per_1000_rpm() -> f64 {
        1.5
    }
    pub fn abs_release_lag_ratio() -> f64 {
        0.5
    }
    pub fn abs_min_pedal() -> f64 {
        0.01
    }
    pub fn abs_min_speed_ms() -> f64 {
        2.0
    }
    pub fn handbrake_torque_ratio() -> f64 {
        1.5
    }
    pub fn rolling_resistance_fade_rad_per_s() -> f64 {
        0.5
    }
    pub fn slip_speed_floor_ms() -> f64 {
        1.0
    }
    pub fn relaxation_speed_floor_ms() -> f64 {
        0.3
    }
    pub fn max_relaxation_rate_per_s() -> f64 {
        200.0
    }
    pub fn tyre_half_width_m() -> f64 {
        0.1
    }
    pub fn spin_body_slip_deg() -> f64 {
        20.0
    }
    pub fn spin_heading_error_deg() -> f64 {
        60.0
    }
    pub fn spin_check_min_speed_ms() -> f64 {
        3.0
    }
    pub fn spin_min_amount_deg() -> f64 {
        1.0
    }
    pub fn rolling_back_speed_ms() -> f64 {
        0.5
    }
    pub fn off_track_abort_m() -> f64 {
        2.0
    }
    pub fn lock_check_min_speed_ms() -> f64 {
        5.0
    }
    pub fn locked_rim_speed_share() -> f64 {
        0.05
    }
    pub fn unfinished_min_amount() -> f64 {
        0.01
    }
    pub fn diverged_bounce_m() -> f64 {
        0.25
    }
    pub fn diverged_heave_m() -> f64 {
        0.5
    }
    pub fn diverged_body_angle_rad() -> f64 {
        0.6
    }
}

fn positive(file: &str, field: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ParamError::invalid(
            file,
            field,
            format!("must be a positive number, got {v}"),
        ))
    }
}

fn non_negative(file: &str, field: &str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::invalid(
            file,
            field,
            format!("must be zero or positive, got {v}"),
        ))
    }
}

fn within(file: &str, field: &str, v: f64, lo: f64, hi: f64) -> Result<(), ParamError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(ParamError::invalid(
            file,
            field,
            format!("must lie in [{lo}, {hi}], got {v}"),
        ))
    }
}

/// Checks a `[x, y]` table: at least two rows, strictly rising x, finite values.
pub(crate) fn check_table(file: &str, field: &str, t: &[[f64; 2]]) -> Result<(), ParamError> {
    if t.len() < 2 {
        return Err(ParamError::invalid(
            file,
            field,
            "needs at least two [x, y] rows",
        ));
    }
    for (i, row) in t.iter().enumerate() {
        if !row[0].is_finite() || !row[1].is_finite() {
            return Err(ParamError::invalid(
                file,
                field,
                format!("row {i} is not finite"),
            ));
        }
        if i > 0 && row[0] <= t[i - 1][0] {
            return Err(ParamError::invalid(
                file,
                field,
                format!("rows must have strictly rising first column (row {i})"),
            ));
        }
    }
    Ok(())
}

impl VehicleParams {
    /// Parses and validates a vehicle file. `file` names it in error messages.
    pub fn from_toml(file: &str, text: &str) -> Result<Self, ParamError> {
        let p: Self = toml::from_str(text).map_err(|e| ParamError::parse(file, e))?;
        p.validate(file)?;
        Ok(p)
    }

    /// Checks every value for physical sense. `file` names the source in errors.
    pub fn validate(&self, file: &str) -> Result<(), ParamError> {
        let m = &self.mass;
        positive(file, "mass.total_kg", m.total_kg)?;
        within(
            file,
            "mass.front_axle_share",
            m.front_axle_share,
            0.05,
            0.95,
        )?;
        positive(file, "mass.unsprung_front_kg", m.unsprung_front_kg)?;
        positive(file, "mass.unsprung_rear_kg", m.unsprung_rear_kg)?;
        if 2.0 * (m.unsprung_front_kg + m.unsprung_rear_kg) >= 0.5 * m.total_kg {
            return Err(ParamError::invalid(
                file,
                "mass.unsprung_front_kg",
                "unsprung masses must be well below the total mass",
            ));
        }
        within(file, "mass.cg_height_m", m.cg_height_m, 0.1, 2.0)?;
        positive(file, "mass.roll_inertia_kgm2", m.roll_inertia_kgm2)?;
        positive(file, "mass.pitch_inertia_kgm2", m.pitch_inertia_kgm2)?;
        positive(file, "mass.yaw_inertia_kgm2", m.yaw_inertia_kgm2)?;
        positive(file, "mass.wheel_inertia_kgm2", m.wheel_inertia_kgm2)?;

        let g = &self.geometry;
        within(file, "geometry.wheelbase_m", g.wheelbase_m, 1.0, 6.0)?;
        within(file, "geometry.track_front_m", g.track_front_m, 0.5, 3.0)?;
        within(file, "geometry.track_rear_m", g.track_rear_m, 0.5, 3.0)?;
        within(
            file,
            "geometry.roll_centre_front_m",
            g.roll_centre_front_m,
            -0.3,
            m.cg_height_m,
        )?;
        within(
            file,
            "geometry.roll_centre_rear_m",
            g.roll_centre_rear_m,
            -0.3,
            m.cg_height_m,
        )?;
        within(
            file,
            "geometry.pitch_centre_m",
            g.pitch_centre_m,
            -0.3,
            m.cg_height_m,
        )?;
        within(file, "geometry.body_width_m", g.body_width_m, 0.5, 3.0)?;
        within(
            file,
            "geometry.tyre_half_width_m",
            g.tyre_half_width_m,
            0.02,
            0.3,
        )?;

        let s = &self.suspension;
        positive(
            file,
            "suspension.wheel_rate_front_n_per_m",
            s.wheel_rate_front_n_per_m,
        )?;
        positive(
            file,
            "suspension.wheel_rate_rear_n_per_m",
            s.wheel_rate_rear_n_per_m,
        )?;
        non_negative(
            file,
            "suspension.anti_roll_front_n_per_m",
            s.anti_roll_front_n_per_m,
        )?;
        non_negative(
            file,
            "suspension.anti_roll_rear_n_per_m",
            s.anti_roll_rear_n_per_m,
        )?;
        positive(
            file,
            "suspension.damping_front_ns_per_m",
            s.damping_front_ns_per_m,
        )?;
        positive(
            file,
            "suspension.damping_rear_ns_per_m",
            s.damping_rear_ns_per_m,
        )?;
        non_negative(
            file,
            "suspension.bump_stop_clearance_m",
            s.bump_stop_clearance_m,
        )?;
        non_negative(
            file,
            "suspension.bump_stop_rate_n_per_m",
            s.bump_stop_rate_n_per_m,
        )?;
        within(
            file,
            "suspension.static_camber_front_deg",
            s.static_camber_front_deg,
            -10.0,
            10.0,
        )?;
        within(
            file,
            "suspension.static_camber_rear_deg",
            s.static_camber_rear_deg,
            -10.0,
            10.0,
        )?;
        within(
            file,
            "suspension.roll_camber_front",
            s.roll_camber_front,
            0.0,
            1.0,
        )?;
        within(
            file,
            "suspension.roll_camber_rear",
            s.roll_camber_rear,
            0.0,
            1.0,
        )?;

        let st = &self.steering;
        within(file, "steering.ratio", st.ratio, 5.0, 40.0)?;
        positive(
            file,
            "steering.compliance_stiffness_nm_per_rad",
            st.compliance_stiffness_nm_per_rad,
        )?;
        positive(
            file,
            "steering.compliance_damping_nms_per_rad",
            st.compliance_damping_nms_per_rad,
        )?;
        within(
            file,
            "steering.caster_trail_m",
            st.caster_trail_m,
            -0.1,
            0.2,
        )?;

        let p = &self.powertrain;
        check_table(file, "powertrain.full_load_torque", &p.full_load_torque)?;
        check_table(file, "powertrain.drag_torque", &p.drag_torque)?;
        if p.full_load_torque.iter().any(|r| r[0] < 0.0 || r[1] < 0.0) {
            return Err(ParamError::invalid(
                file,
                "powertrain.full_load_torque",
                "rpm and torque must be ≥ 0",
            ));
        }
        if p.drag_torque.iter().any(|r| r[1] > 0.0) {
            return Err(ParamError::invalid(
                file,
                "powertrain.drag_torque",
                "drag torque must be ≤ 0",
            ));
        }
        positive(file, "powertrain.idle_rpm", p.idle_rpm)?;
        if p.redline_rpm <= p.idle_rpm || !p.redline_rpm.is_finite() {
            return Err(ParamError::invalid(
                file,
                "powertrain.redline_rpm",
                "must exceed idle_rpm",
            ));
        }
        within(file, "powertrain.torque_lag_s", p.torque_lag_s, 0.005, 1.0)?;
        positive(
            file,
            "powertrain.engine_inertia_kgm2",
            p.engine_inertia_kgm2,
        )?;
        if p.overall_ratios.is_empty() || p.overall_ratios.len() > 8 {
            return Err(ParamError::invalid(
                file,
                "powertrain.overall_ratios",
                "needs 1 to 8 forward gears",
            ));
        }
        for (i, r) in p.overall_ratios.iter().enumerate() {
            positive(file, &format!("powertrain.overall_ratios[{i}]"), *r)?;
        }
        positive(file, "powertrain.reverse_ratio", p.reverse_ratio)?;
        within(
            file,
            "powertrain.driveline_efficiency",
            p.driveline_efficiency,
            0.5,
            1.0,
        )?;
        positive(file, "powertrain.clutch_capacity_nm", p.clutch_capacity_nm)?;
        positive(
            file,
            "powertrain.shaft_stiffness_nm_per_rad",
            p.shaft_stiffness_nm_per_rad,
        )?;
        positive(
            file,
            "powertrain.shaft_damping_nms_per_rad",
            p.shaft_damping_nms_per_rad,
        )?;
        within(file, "powertrain.shift_time_s", p.shift_time_s, 0.01, 2.0)?;
        within(
            file,
            "powertrain.clutch_engage_time_s",
            p.clutch_engage_time_s,
            0.01,
            2.0,
        )?;
        within(
            file,
            "powertrain.idle_governor_band_rpm",
            p.idle_governor_band_rpm,
            10.0,
            2000.0,
        )?;
        within(
            file,
            "powertrain.idle_governor_max_throttle",
            p.idle_governor_max_throttle,
            0.0,
            1.0,
        )?;
        within(
            file,
            "powertrain.rev_limiter_band_rpm",
            p.rev_limiter_band_rpm,
            10.0,
            2000.0,
        )?;
        within(
            file,
            "powertrain.clutch_open_share_of_shift",
            p.clutch_open_share_of_shift,
            0.01,
            1.0,
        )?;
        within(
            file,
            "powertrain.blip_threshold_rpm",
            p.blip_threshold_rpm,
            0.0,
            5000.0,
        )?;
        within(
            file,
            "powertrain.rev_match_throttle_per_1000_rpm",
            p.rev_match_throttle_per_1000_rpm,
            0.0,
            100.0,
        )?;

        let b = &self.brakes;
        positive(file, "brakes.max_total_torque_nm", b.max_total_torque_nm)?;
        within(file, "brakes.front_bias", b.front_bias, 0.05, 0.95)?;
        within(file, "brakes.pressure_lag_s", b.pressure_lag_s, 0.002, 1.0)?;
        within(
            file,
            "brakes.abs_release_slip",
            b.abs_release_slip,
            -0.9,
            -0.01,
        )?;
        within(
            file,
            "brakes.abs_reapply_slip",
            b.abs_reapply_slip,
            b.abs_release_slip,
            -0.001,
        )?;
        within(file, "brakes.ebd_slip_margin", b.ebd_slip_margin, 0.0, 0.5)?;
        within(
            file,
            "brakes.controller_period_s",
            b.controller_period_s,
            0.0005,
            0.05,
        )?;
        within(
            file,
            "brakes.abs_release_lag_ratio",
            b.abs_release_lag_ratio,
            0.05,
            1.0,
        )?;
        within(file, "brakes.abs_min_pedal", b.abs_min_pedal, 0.0, 0.5)?;
        within(
            file,
            "brakes.abs_min_speed_ms",
            b.abs_min_speed_ms,
            0.0,
            20.0,
        )?;
        within(
            file,
            "brakes.handbrake_torque_ratio",
            b.handbrake_torque_ratio,
            0.0,
            10.0,
        )?;

        non_negative(file, "aero.drag_area_m2", self.aero.drag_area_m2)?;
        within(
            file,
            "aero.rolling_resistance",
            self.aero.rolling_resistance,
            0.0,
            0.1,
        )?;
        within(
            file,
            "aero.rolling_resistance_fade_rad_per_s",
            self.aero.rolling_resistance_fade_rad_per_s,
            0.01,
            10.0,
        )?;

        let c = &self.tyre_contact;
        within(
            file,
            "tyre_contact.slip_speed_floor_ms",
            c.slip_speed_floor_ms,
            0.1,
            5.0,
        )?;
        within(
            file,
            "tyre_contact.relaxation_speed_floor_ms",
            c.relaxation_speed_floor_ms,
            0.01,
            5.0,
        )?;
        within(
            file,
            "tyre_contact.max_relaxation_rate_per_s",
            c.max_relaxation_rate_per_s,
            10.0,
            250.0,
        )?;

        let r = &self.stop_rules;
        for (field, v, lo, hi) in [
            (
                "stop_rules.spin_body_slip_deg",
                r.spin_body_slip_deg,
                15.0,
                90.0,
            ),
            (
                "stop_rules.spin_heading_error_deg",
                r.spin_heading_error_deg,
                10.0,
                180.0,
            ),
            (
                "stop_rules.spin_check_min_speed_ms",
                r.spin_check_min_speed_ms,
                0.0,
                30.0,
            ),
            (
                "stop_rules.spin_min_amount_deg",
                r.spin_min_amount_deg,
                0.0,
                10.0,
            ),
            (
                "stop_rules.rolling_back_speed_ms",
                r.rolling_back_speed_ms,
                0.0,
                10.0,
            ),
            (
                "stop_rules.off_track_abort_m",
                r.off_track_abort_m,
                0.0,
                20.0,
            ),
            (
                "stop_rules.lock_check_min_speed_ms",
                r.lock_check_min_speed_ms,
                0.0,
                30.0,
            ),
            (
                "stop_rules.locked_rim_speed_share",
                r.locked_rim_speed_share,
                0.0,
                0.5,
            ),
            (
                "stop_rules.unfinished_min_amount",
                r.unfinished_min_amount,
                0.0,
                1.0,
            ),
            (
                "stop_rules.diverged_bounce_m",
                r.diverged_bounce_m,
                0.05,
                1.0,
            ),
            ("stop_rules.diverged_heave_m", r.diverged_heave_m, 0.05, 2.0),
            (
                "stop_rules.diverged_body_angle_rad",
                r.diverged_body_angle_rad,
                0.1,
                1.5,
            ),
        ] {
            within(file, field, v, lo, hi)?;
        }

        self.tyre.validate(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fields added after the first car files (those with defaults): a
    /// file written before them leaves them out. The section headers of
    /// [`SECTIONS_ADDED`] go too: a file may leave a whole new section out.
    const ADDED_FIELDS: [&str; 29] = [
        "idle_governor_band_rpm",
        "idle_governor_max_throttle",
        "rev_limiter_band_rpm",
        "clutch_open_share_of_shift",
        "blip_threshold_rpm",
        "rev_match_throttle_per_1000_rpm",
        "abs_release_lag_ratio",
        "abs_min_pedal",
        "abs_min_speed_ms",
        "handbrake_torque_ratio",
        "rolling_resistance_fade_rad_per_s",
        "tyre_half_width_m",
        "slip_speed_floor_ms",
        "relaxation_speed_floor_ms",
        "max_relaxation_rate_per_s",
        "camber_sign_smoothing_rad",
        "min_camber_friction_factor",
        "spin_body_slip_deg",
        "spin_heading_error_deg",
        "spin_check_min_speed_ms",
        "spin_min_amount_deg",
        "rolling_back_speed_ms",
        "off_track_abort_m",
        "lock_check_min_speed_ms",
        "locked_rim_speed_share",
        "unfinished_min_amount",
        "diverged_bounce_m",
        "diverged_heave_m",
        "diverged_body_angle_rad",
    ];

    /// Sections added after the first car files, all of whose fields have defaults.
    const SECTIONS_ADDED: [&str; 2] = ["[tyre_contact]", "[stop_rules]"];

    /// The shipped file without the added fields and sections.
    fn older_file() -> String {
        crate::defaults::VEHICLE_TOML
            .lines()
            .filter(|line| {
                let key = line.split('=').next().unwrap_or("").trim();
                !ADDED_FIELDS.contains(&key) && !SECTIONS_ADDED.contains(&line.trim())
            })
            .map(|line| format!("{line}\n"))
            .collect()
    }

    /// A car file without the added fields loads as the same car: the
    /// defaults are the shipped car's values, so older files drive as before.
    #[test]
    fn a_file_without_the_added_fields_is_the_same_car() {
        let shipped = crate::defaults::VEHICLE_TOML;
        let older = older_file();
        assert_eq!(
            shipped.lines().count() - older.lines().count(),
            ADDED_FIELDS.len() + SECTIONS_ADDED.len(),
            "each added field is one line of the shipped file"
        );
        for section in SECTIONS_ADDED {
            assert!(!older.contains(section), "{section}");
        }
        let a = VehicleParams::from_toml("shipped", shipped).unwrap();
        let b = VehicleParams::from_toml("older", &older).unwrap();
        assert_eq!(a, b);
        assert_eq!(b.stop_rules, StopRuleParams::default());
        assert_eq!(b.tyre_contact, TyreContactParams::default());
    }

    /// The values the code had before they were data (`sim::monitor`,
    /// `model::tyres`, `tyre`): the shipped file and the defaults keep them.
    #[test]
    fn the_moved_constants_keep_their_values() {
        let p = VehicleParams::from_toml("shipped", crate::defaults::VEHICLE_TOML).unwrap();
        let r = &p.stop_rules;
        let got = [
            r.spin_body_slip_deg,
            r.spin_heading_error_deg,
            r.spin_check_min_speed_ms,
            r.spin_min_amount_deg,
            r.rolling_back_speed_ms,
            r.off_track_abort_m,
            r.lock_check_min_speed_ms,
            r.locked_rim_speed_share,
            r.unfinished_min_amount,
            r.diverged_bounce_m,
            r.diverged_heave_m,
            r.diverged_body_angle_rad,
            p.geometry.tyre_half_width_m,
            p.tyre_contact.slip_speed_floor_ms,
            p.tyre_contact.relaxation_speed_floor_ms,
            p.tyre_contact.max_relaxation_rate_per_s,
        ];
        let want = [
            20.0, 60.0, 3.0, 1.0, 0.5, 2.0, 5.0, 0.05, 0.01, 0.25, 0.5, 0.6, 0.1, 1.0, 0.3, 200.0,
        ];
        assert_eq!(got.map(f64::to_bits), want.map(f64::to_bits));
        let TyreParams::MagicFormula52(mf) = &p.tyre;
        assert_eq!(mf.camber_sign_smoothing_rad.to_bits(), 0.01f64.to_bits());
        assert_eq!(mf.min_camber_friction_factor.to_bits(), 0.1f64.to_bits());
    }

    /// Each added field is range-checked like the others, naming itself:
    /// accepted at both ends of its range, refused just outside them and as NaN.
    #[test]
    fn an_added_field_out_of_range_is_refused_by_name() {
        let shipped = crate::defaults::VEHICLE_TOML;
        let with = |field: &str, value: f64| -> String {
            shipped
                .lines()
                .map(|line| {
                    if line.split('=').next().unwrap_or("").trim() == field {
                        format!("{field} = {value:?}\n")
                    } else {
                        format!("{line}\n")
                    }
                })
                .collect()
        };
        let ranges = [
            ("idle_governor_band_rpm", 10.0, 2000.0),
            ("idle_governor_max_throttle", 0.0, 1.0),
            ("rev_limiter_band_rpm", 10.0, 2000.0),
            ("clutch_open_share_of_shift", 0.01, 1.0),
            ("blip_threshold_rpm", 0.0, 5000.0),
            ("rev_match_throttle_per_1000_rpm", 0.0, 100.0),
            ("abs_release_lag_ratio", 0.05, 1.0),
            ("abs_min_pedal", 0.0, 0.5),
            ("abs_min_speed_ms", 0.0, 20.0),
            ("handbrake_torque_ratio", 0.0, 10.0),
            ("rolling_resistance_fade_rad_per_s", 0.01, 10.0),
            ("tyre_half_width_m", 0.02, 0.3),
            ("slip_speed_floor_ms", 0.1, 5.0),
            ("relaxation_speed_floor_ms", 0.01, 5.0),
            ("max_relaxation_rate_per_s", 10.0, 250.0),
            ("camber_sign_smoothing_rad", 1e-4, 0.1),
            ("min_camber_friction_factor", 0.0, 1.0),
            ("spin_body_slip_deg", 15.0, 90.0),
            ("spin_heading_error_deg", 10.0, 180.0),
            ("spin_check_min_speed_ms", 0.0, 30.0),
            ("spin_min_amount_deg", 0.0, 10.0),
            ("rolling_back_speed_ms", 0.0, 10.0),
            ("off_track_abort_m", 0.0, 20.0),
            ("lock_check_min_speed_ms", 0.0, 30.0),
            ("locked_rim_speed_share", 0.0, 0.5),
            ("unfinished_min_amount", 0.0, 1.0),
            ("diverged_bounce_m", 0.05, 1.0),
            ("diverged_heave_m", 0.05, 2.0),
            ("diverged_body_angle_rad", 0.1, 1.5),
        ];
        assert_eq!(ranges.len(), ADDED_FIELDS.len());
        for (field, lo, hi) in ranges {
            assert!(ADDED_FIELDS.contains(&field), "{field}");
            for ok in [lo, hi] {
                VehicleParams::from_toml("car.toml", &with(field, ok))
                    .unwrap_or_else(|e| panic!("{field} = {ok}: {e}"));
            }
            let step = (hi - lo) * 1e-3;
            for bad in [lo - step, hi + step, f64::NAN] {
                let text = if bad.is_nan() {
                    with(field, 0.0).replace(&format!("{field} = 0.0"), &format!("{field} = nan"))
                } else {
                    with(field, bad)
                };
                assert!(text.contains(&format!("{field} = ")), "{field}");
                let err = VehicleParams::from_toml("car.toml", &text).unwrap_err();
                assert!(err.to_string().contains(field), "{field} = {bad}: {err}");
            }
        }
        // The original spot checks.
        for (field, bad) in [
            ("idle_governor_band_rpm", 0.0),
            ("abs_release_lag_ratio", 2.0),
            ("rolling_resistance_fade_rad_per_s", -1.0),
        ] {
            let err = VehicleParams::from_toml("car.toml", &with(field, bad)).unwrap_err();
            assert!(err.to_string().contains(field), "{field}: {err}");
        }
    }
}

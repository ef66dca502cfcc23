//! The car's own g-g-v envelope, measured on the 26-DOF model.
//!
//! A quasi-steady-state lap-time calculation (Milliken & Milliken, *Race Car
//! Vehicle Dynamics*, ch. 2) needs, at each speed, how hard the car can
//! corner, accelerate and brake. Apex does not estimate these from a point
//! mass: it drives the full model through the standard tests on an open,
//! flat road in the track's environment and reads the answers off the runs.
//!
//! - **Traction**: full throttle from walking pace to top speed, the gear
//!   chosen by [`Vehicle::gear_for_speed`], the throttle trimmed to hold the
//!   driven wheels below the tyre's peak slip (a launch as a test driver does
//!   it). Samples within half a second of a gear change are left out: the
//!   limit is what the engine and tyres give, shifts are the lap's business.
//! - **Braking**: full pedal from the traction run's top speed with the clutch
//!   pressed (no engine braking), ABS working; the deceleration averaged over
//!   the ABS cycles once the calipers have built pressure.
//! - **Cornering**: at each of a ladder of speeds, the speed held by a PI
//!   throttle loop while the steering wheel winds on slowly (about 1 m/s² of
//!   lateral acceleration per second, at least 2 °/s), the peak steady
//!   lateral acceleration before the body slip passes 10°. The same runs give
//!   the steering the car needs: the kinematic part `i·L·κ` and an
//!   understeer gradient fitted over the linear range (|ay| below half the
//!   peak), which the closed-loop driver uses as its feed-forward.
//!
//! Traction and braking are net of drag and rolling resistance; all three
//! are combined by a friction ellipse in [`crate::qss`].

use serde::{Deserialize, Serialize};

use crate::driver::{Driver, DriverInputs, Observation, StartState};
use crate::model::Vehicle;
use crate::sim::{simulate, SimConfig, TraceRow};
use crate::track::{Environment, Segment, Track, TrackParams};

/// Version of the measuring method: a cached envelope of another version is measured again.
pub const METHOD_VERSION: u32 = 1;
/// Speed grid spacing of the tables [m/s].
const GRID_STEP_MS: f64 = 1.0;
/// Speeds at which the cornering limit is measured [m/s].
const LATERAL_SPEEDS_MS: [f64; 11] = [
    8.0, 12.0, 16.0, 20.0, 25.0, 30.0, 35.0, 40.0, 45.0, 50.0, 55.0,
];
/// Body slip at which a cornering run is over [deg].
const MAX_BODY_SLIP_DEG: f64 = 10.0;
/// Engine-speed hysteresis of the test drivers' downshifts [rpm].
const SHIFT_HYSTERESIS_RPM: f64 = 400.0;
/// Driven-wheel slip the traction run holds at most (near the tyre's longitudinal peak) [-].
const TRACTION_SLIP: f64 = 0.10;

/// One cornering run's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LateralPoint {
    /// Speed at the peak [m/s].
    pub speed_ms: f64,
    /// Peak steady lateral acceleration [m/s²].
    pub lateral_ms2: f64,
    /// Steering-wheel angle at the peak [rad].
    pub steering_wheel_rad: f64,
    /// Understeer gradient of the run: steering-wheel angle per m/s² beyond `i·L·κ` [rad s²/m].
    pub understeer_rad_s2_per_m: f64,
}

/// The g-g-v envelope of a car in an environment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    pub method_version: u32,
    /// Identifies the car and environment it was measured for ([`fingerprint`]).
    pub fingerprint: String,
    /// Speed grid [m/s], from 0 every [`GRID_STEP_MS`].
    pub speeds_ms: Vec<f64>,
    /// Steady lateral-acceleration limit at each speed [m/s²].
    pub lateral_ms2: Vec<f64>,
    /// Straight-line acceleration at full throttle, net of drag [m/s²].
    pub traction_ms2: Vec<f64>,
    /// Straight-line deceleration at full brake, net of drag, positive [m/s²].
    pub braking_ms2: Vec<f64>,
    /// Top speed, where the traction reaches zero [m/s].
    pub top_speed_ms: f64,
    /// Steering-wheel angle per unit path curvature at low speed, `i·L` [rad m].
    pub kinematic_steer_rad_m: f64,
    /// Steering-wheel angle per m/s² of lateral acceleration beyond the kinematic part [rad s²/m].
    pub understeer_rad_s2_per_m: f64,
    /// The cornering runs behind `lateral_ms2`.
    pub lateral_runs: Vec<LateralPoint>,
}

/// A stable identity of a car and environment (FNV-1a of their canonical
/// JSON and the method version), for caching envelopes.
pub fn fingerprint(vehicle: &Vehicle, environment: &Environment) -> String {
    let text = format!(
        "{}|{}|{METHOD_VERSION}",
        serde_json::to_string(&vehicle.params).unwrap_or_default(),
        serde_json::to_string(environment).unwrap_or_default()
    );
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("{h:016x}")
}

/// Why an envelope could not be measured.
#[derive(Debug, thiserror::Error)]
pub enum EnvelopeError {
    #[error("the car cannot be measured: {0}")]
    Run(String),
    #[error("the car does not get going: {0}")]
    NoTraction(String),
}

/// Linear interpolation in a table on the uniform speed grid.
#[inline]
fn on_grid(table: &[f64], speed_ms: f64) -> f64 {
    let last = table.len() - 1;
    let f = (speed_ms / GRID_STEP_MS).clamp(0.0, last as f64);
    // `as usize` truncates, which for f ≥ 0 (and NaN: 0) is the floor,
    // without a call to `floor` (the baseline x86-64 target has no SSE4.1).
    let i = (f as usize).min(last.saturating_sub(1));
    let t = f - i as f64;
    table[i] + t * (table[(i + 1).min(last)] - table[i])
}

impl Envelope {
    /// Lateral limit at a speed [m/s²].
    #[inline]
    pub fn lateral_at(&self, speed_ms: f64) -> f64 {
        on_grid(&self.lateral_ms2, speed_ms)
    }
    /// Full-throttle acceleration at a speed [m/s²] (0 at and beyond top speed).
    #[inline]
    pub fn traction_at(&self, speed_ms: f64) -> f64 {
        on_grid(&self.traction_ms2, speed_ms)
    }
    /// Full-brake deceleration at a speed, positive [m/s²].
    #[inline]
    pub fn braking_at(&self, speed_ms: f64) -> f64 {
        on_grid(&self.braking_ms2, speed_ms)
    }

    /// Whether the tables are whole: equal lengths on the grid, finite, the
    /// limits positive where the car can go (a check for envelopes read back
    /// from a cache file).
    pub fn is_usable(&self) -> bool {
        let n = self.speeds_ms.len();
        n >= 2
            && [&self.lateral_ms2, &self.traction_ms2, &self.braking_ms2]
                .iter()
                .all(|t| t.len() == n && t.iter().all(|v| v.is_finite() && *v >= 0.0))
            && self
                .speeds_ms
                .iter()
                .enumerate()
                .all(|(i, v)| (*v - i as f64 * GRID_STEP_MS).abs() < 1e-9)
            && self.lateral_ms2.iter().all(|v| *v > 0.0)
            && self.braking_ms2.iter().all(|v| *v > 0.0)
            && self.top_speed_ms.is_finite()
            && self.top_speed_ms > 0.0
            && self.kinematic_steer_rad_m.is_finite()
            && self.understeer_rad_s2_per_m.is_finite()
    }

    /// Distance to stop from `speed_ms` at the envelope's braking limit [m]:
    /// ∫ v dv / a_b(v).
    pub fn stopping_distance_m(&self, speed_ms: f64) -> f64 {
        let steps = 2000;
        let dv = speed_ms / steps as f64;
        (0..steps)
            .map(|i| {
                let v = (i as f64 + 0.5) * dv;
                v * dv / self.braking_at(v).max(0.1)
            })
            .sum()
    }

    /// Measures the envelope of `vehicle` on a flat road in `environment`.
    pub fn measure(
        vehicle: &Vehicle,
        environment: &Environment,
    ) -> Result<Envelope, EnvelopeError> {
        let plane = open_plane(environment).map_err(EnvelopeError::Run)?;
        let pt = &vehicle.params.powertrain;
        let shift_rpm = pt.redline_rpm - 100.0;

        // ---- traction: full throttle from walking pace
        let mut launch = TractionDriver::new(vehicle, shift_rpm);
        let start = StartState {
            speed_kmh: 3.0 * 3.6,
            gear: 1,
            lateral_offset_m: 0.0,
            heading_offset_deg: 0.0,
        };
        let traction_run = run(vehicle, &plane, &start, &mut launch, 120.0)?;
        let traction_samples = clean_samples(&traction_run, 0.5, |r| r.clutch == 0.0 && r.gear > 0);
        let (traction_ms2, top_speed_ms) = traction_table(&traction_samples)?;

        // ---- braking: full pedal from the top of the traction run, clutch pressed
        let v_brake = traction_run
            .iter()
            .map(|r| r.speed_kmh / 3.6)
            .fold(0.0, f64::max);
        let top_gear = pt.overall_ratios.len() as i8;
        let mut stop = BrakeDriver { gear: top_gear };
        let start = StartState {
            speed_kmh: v_brake * 3.6,
            gear: top_gear,
            lateral_offset_m: 0.0,
            heading_offset_deg: 0.0,
        };
        let braking_run = run(vehicle, &plane, &start, &mut stop, 30.0)?;
        let settle = 3.0 * vehicle.params.brakes.pressure_lag_s + 0.1;
        let braking_samples: Vec<(f64, f64)> = smoothed(&braking_run, 0.1)
            .into_iter()
            .filter(|(t, v, _)| *t > settle && *v > 1.0)
            .map(|(_, v, ax)| (v, -ax))
            .collect();
        let braking_ms2 = table_from(&braking_samples, traction_ms2.len(), false);

        // ---- cornering: a slow steering ramp at each speed of the ladder
        let mut lateral_runs = Vec::new();
        for &v in LATERAL_SPEEDS_MS
            .iter()
            .filter(|&&v| v < 0.95 * top_speed_ms)
        {
            if let Some(p) = lateral_run(vehicle, &plane, v, shift_rpm)? {
                lateral_runs.push(p);
            }
        }
        if lateral_runs.is_empty() {
            return Err(EnvelopeError::Run(
                "no cornering run reached a steady limit".into(),
            ));
        }
        let lateral_ms2: Vec<f64> = (0..traction_ms2.len())
            .map(|i| interpolate_runs(&lateral_runs, i as f64 * GRID_STEP_MS))
            .collect();
        let weights: f64 = lateral_runs.iter().map(|p| p.speed_ms).sum();
        let understeer = lateral_runs
            .iter()
            .map(|p| p.understeer_rad_s2_per_m * p.speed_ms)
            .sum::<f64>()
            / weights;
        Ok(Envelope {
            method_version: METHOD_VERSION,
            fingerprint: fingerprint(vehicle, environment),
            speeds_ms: (0..traction_ms2.len())
                .map(|i| i as f64 * GRID_STEP_MS)
                .collect(),
            lateral_ms2,
            traction_ms2,
            braking_ms2,
            top_speed_ms,
            kinematic_steer_rad_m: vehicle.params.steering.ratio
                * vehicle.params.geometry.wheelbase_m,
            understeer_rad_s2_per_m: understeer,
            lateral_runs,
        })
    }
}

/// A 21 km straight, 49 m wide, with no track limits enforced: a test area
/// long enough to reach top speed.
fn open_plane(environment: &Environment) -> Result<Track, String> {
    let p = TrackParams {
        name: "open test area".into(),
        notes: String::new(),
        width_m: 49.0,
        curb_width_m: 0.0,
        point_b_m: 100.0,
        point_c_m: 20_990.0,
        time_cap_s: 600.0,
        gate_limit_m: None,
        environment: environment.clone(),
        segments: vec![Segment::Straight { length_m: 7000.0 }; 3],
        curbs: vec![],
    };
    Track::new("open test area", p).map_err(|e| e.to_string())
}

fn run(
    vehicle: &Vehicle,
    plane: &Track,
    start: &StartState,
    driver: &mut dyn Driver,
    duration_s: f64,
) -> Result<Vec<TraceRow>, EnvelopeError> {
    let mut track = plane.clone();
    track = track
        .with_time_cap(duration_s)
        .map_err(|e| EnvelopeError::Run(e.to_string()))?;
    let r = simulate(
        vehicle,
        &track,
        start,
        driver,
        &SimConfig {
            dt_s: crate::sim::DEFAULT_DT_S,
            record_interval_s: Some(0.01),
            enforce_track: false,
        },
    )
    .map_err(|e| EnvelopeError::Run(e.to_string()))?;
    if let Some(v) = r
        .summary
        .violations
        .iter()
        .find(|v| v.kind == crate::sim::ViolationKind::Diverged)
    {
        return Err(EnvelopeError::Run(v.detail.clone()));
    }
    Ok(r.trace)
}

/// (time, speed, ax) with ax averaged over `window_s` (ABS and driveline ripple).
fn smoothed(trace: &[TraceRow], window_s: f64) -> Vec<(f64, f64, f64)> {
    let half = ((0.5 * window_s / 0.01).round() as usize).max(1);
    (0..trace.len())
        .map(|i| {
            let (a, b) = (i.saturating_sub(half), (i + half).min(trace.len() - 1));
            let ax = trace[a..=b].iter().map(|r| r.ax_ms2).sum::<f64>() / (b - a + 1) as f64;
            (trace[i].t_s, trace[i].speed_kmh / 3.6, ax)
        })
        .collect()
}

/// (speed, ax) of the samples that satisfy `keep` and lie at least `after_s`
/// past the last sample that did not (a gear change, a clutch slip).
fn clean_samples(
    trace: &[TraceRow],
    after_s: f64,
    keep: impl Fn(&TraceRow) -> bool,
) -> Vec<(f64, f64)> {
    let sm = smoothed(trace, 0.1);
    let mut last_bad = f64::NEG_INFINITY;
    let mut last_gear = trace.first().map_or(0, |r| r.gear);
    let mut out = Vec::new();
    for (r, &(t, v, ax)) in trace.iter().zip(&sm) {
        if !keep(r) || r.gear != last_gear {
            last_bad = t;
            last_gear = r.gear;
            continue;
        }
        if t - last_bad >= after_s {
            out.push((v, ax));
        }
    }
    out
}

/// A table on the speed grid from (speed, value) samples: the mean of each
/// grid cell, empty cells filled linearly between neighbours and held flat
/// beyond the ends (`extend_to_zero`: beyond the last sample continue the
/// slope of the last five cells down to 0, or fall to 0 over three cells if
/// that slope does not fall).
fn table_from(samples: &[(f64, f64)], len: usize, extend_to_zero: bool) -> Vec<f64> {
    let mut sum = vec![0.0; len];
    let mut count = vec![0usize; len];
    for &(v, a) in samples {
        let i = (v / GRID_STEP_MS).round() as usize;
        if i < len {
            sum[i] += a;
            count[i] += 1;
        }
    }
    let known: Vec<(usize, f64)> = (0..len)
        .filter(|&i| count[i] > 0)
        .map(|i| (i, sum[i] / count[i] as f64))
        .collect();
    let mut out = vec![0.0; len];
    if known.is_empty() {
        return out;
    }
    for (i, slot) in out.iter_mut().enumerate() {
        let after = known.iter().position(|&(k, _)| k >= i);
        *slot = match after {
            Some(0) => known[0].1,
            Some(j) => {
                let (k0, a0) = known[j - 1];
                let (k1, a1) = known[j];
                a0 + (a1 - a0) * (i - k0) as f64 / (k1 - k0) as f64
            }
            None => {
                let (k, a) = known[known.len() - 1];
                if extend_to_zero {
                    let (k0, a0) = known[known.len().saturating_sub(6)];
                    let slope = if k > k0 {
                        (a - a0) / (k - k0) as f64
                    } else {
                        0.0
                    };
                    let d = (i - k) as f64;
                    if slope < 0.0 {
                        (a + slope * d).max(0.0)
                    } else {
                        (a * (1.0 - d / 3.0)).max(0.0)
                    }
                } else {
                    a
                }
            }
        };
    }
    out
}

/// The traction table and the top speed (where the net acceleration ends).
fn traction_table(samples: &[(f64, f64)]) -> Result<(Vec<f64>, f64), EnvelopeError> {
    let v_max = samples.iter().map(|s| s.0).fold(0.0, f64::max);
    if v_max < 10.0 {
        return Err(EnvelopeError::NoTraction(format!(
            "full throttle reached only {:.1} km/h",
            v_max * 3.6
        )));
    }
    let len = (v_max / GRID_STEP_MS).ceil() as usize + 6;
    let table = table_from(samples, len, true);
    let top = table
        .iter()
        .enumerate()
        .skip(5)
        .find(|(_, a)| **a <= 0.0)
        .map_or(len as f64 * GRID_STEP_MS, |(i, _)| i as f64 * GRID_STEP_MS);
    Ok((table, top))
}

fn interpolate_runs(runs: &[LateralPoint], v: f64) -> f64 {
    let first = &runs[0];
    let last = &runs[runs.len() - 1];
    if v <= first.speed_ms {
        return first.lateral_ms2;
    }
    if v >= last.speed_ms {
        return last.lateral_ms2;
    }
    let j = runs
        .iter()
        .position(|p| p.speed_ms >= v)
        .unwrap_or(runs.len() - 1);
    let (a, b) = (&runs[j - 1], &runs[j]);
    let t = (v - a.speed_ms) / (b.speed_ms - a.speed_ms).max(1e-9);
    a.lateral_ms2 + t * (b.lateral_ms2 - a.lateral_ms2)
}

/// One cornering run at `speed_ms`: the peak steady lateral acceleration.
fn lateral_run(
    vehicle: &Vehicle,
    plane: &Track,
    speed_ms: f64,
    shift_rpm: f64,
) -> Result<Option<LateralPoint>, EnvelopeError> {
    let p = &vehicle.params;
    let kinematic = p.steering.ratio * p.geometry.wheelbase_m;
    // About 1 m/s² per second of kinematic lateral acceleration, at least 2 °/s,
    // on to half as much again as the steering 1.2 g would take with a typical
    // understeer (0.06 rad s²/m of steering wheel).
    let rate = (kinematic / (speed_ms * speed_ms)).max(2f64.to_radians());
    let ay_max_guess = 1.2 * crate::model::G;
    let end = 1.5 * (kinematic * ay_max_guess / (speed_ms * speed_ms) + 0.06 * ay_max_guess);
    let duration = (end / rate).min(60.0);
    let gear = vehicle.gear_for_speed(speed_ms, shift_rpm);
    let mut d = RampDriver {
        target_ms: speed_ms,
        rate_rads: rate,
        gear,
        shift_rpm,
        integral: 0.0,
        throttle: 0.3,
        vehicle,
    };
    let start = StartState {
        speed_kmh: speed_ms * 3.6,
        gear,
        lateral_offset_m: 0.0,
        heading_offset_deg: 0.0,
    };
    let trace = run(vehicle, plane, &start, &mut d, duration)?;
    let mut best: Option<usize> = None;
    for (i, r) in trace.iter().enumerate() {
        if r.body_slip_deg.abs() > MAX_BODY_SLIP_DEG || r.speed_kmh / 3.6 < 0.8 * speed_ms {
            break;
        }
        let ay = trace[i].ay_ms2.abs();
        if best.is_none_or(|b| ay > trace[b].ay_ms2.abs()) {
            best = Some(i);
        }
    }
    let Some(b) = best else { return Ok(None) };
    // Average the lateral acceleration around the peak over ±0.1 s (tyre and roll ripple).
    let (lo, hi) = (b.saturating_sub(10), (b + 10).min(trace.len() - 1));
    let peak = trace[lo..=hi].iter().map(|r| r.ay_ms2.abs()).sum::<f64>() / (hi - lo + 1) as f64;
    // Understeer gradient over the linear range.
    let mut num = 0.0;
    let mut den = 0.0;
    for r in &trace[..b] {
        let ay = r.ay_ms2.abs();
        if ay > 1.0 && ay < 0.5 * peak {
            let v = r.speed_kmh / 3.6;
            let kappa = r.yaw_rate_degs.to_radians().abs() / v.max(1.0);
            let excess = r.steering_wheel_deg.to_radians().abs() - kinematic * kappa;
            num += excess * ay;
            den += ay * ay;
        }
    }
    Ok(Some(LateralPoint {
        speed_ms: trace[b].speed_kmh / 3.6,
        lateral_ms2: peak,
        steering_wheel_rad: trace[b].steering_wheel_deg.to_radians().abs(),
        understeer_rad_s2_per_m: if den > 0.0 { num / den } else { 0.0 },
    }))
}

/// Full throttle, trimmed to hold the driven wheels below the peak slip; gears by
/// [`Vehicle::gear_for_speed`].
struct TractionDriver<'a> {
    vehicle: &'a Vehicle,
    shift_rpm: f64,
    gear: i8,
    throttle: f64,
}

impl<'a> TractionDriver<'a> {
    fn new(vehicle: &'a Vehicle, shift_rpm: f64) -> Self {
        TractionDriver {
            vehicle,
            shift_rpm,
            gear: 1,
            throttle: 0.5,
        }
    }
}

impl Driver for TractionDriver<'_> {
    fn sample(&mut self, obs: &Observation) {
        if obs.gear == self.gear {
            self.gear = self.vehicle.gear_choice(
                obs.gear,
                obs.speed_ms,
                obs.engine_rpm,
                self.shift_rpm,
                SHIFT_HYSTERESIS_RPM,
            );
        }
        let step = if obs.drive_slip > TRACTION_SLIP {
            -0.08
        } else {
            0.04
        };
        self.throttle = (self.throttle + step).clamp(0.2, 1.0);
    }
    fn inputs(&self, _t: f64) -> DriverInputs {
        DriverInputs {
            throttle: self.throttle,
            gear: self.gear,
            ..Default::default()
        }
    }
}

/// Full brake with the clutch pressed.
struct BrakeDriver {
    gear: i8,
}

impl Driver for BrakeDriver {
    fn inputs(&self, _t: f64) -> DriverInputs {
        DriverInputs {
            brake: 1.0,
            clutch: 1.0,
            gear: self.gear,
            ..Default::default()
        }
    }
}

/// Holds a speed with a PI throttle loop while the steering wheel winds on.
struct RampDriver<'a> {
    target_ms: f64,
    rate_rads: f64,
    gear: i8,
    shift_rpm: f64,
    integral: f64,
    throttle: f64,
    vehicle: &'a Vehicle,
}

impl Driver for RampDriver<'_> {
    fn sample(&mut self, obs: &Observation) {
        let err = self.target_ms - obs.speed_ms;
        self.integral = (self.integral + err * 0.01).clamp(-5.0, 5.0);
        self.throttle = (0.3 + 0.5 * err + 0.5 * self.integral).clamp(0.0, 1.0);
        if obs.gear == self.gear {
            self.gear = self.vehicle.gear_choice(
                obs.gear,
                obs.speed_ms,
                obs.engine_rpm,
                self.shift_rpm,
                SHIFT_HYSTERESIS_RPM,
            );
        }
    }
    fn inputs(&self, t: f64) -> DriverInputs {
        DriverInputs {
            steering_wheel_rad: self.rate_rads * t,
            throttle: self.throttle,
            gear: self.gear,
            ..Default::default()
        }
    }
}

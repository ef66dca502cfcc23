//! Running a manoeuvre: fixed-step RK4 integration, the controllers sampled
//! every `brakes.controller_period_s` (100 Hz in the shipped car: ABS/EBD,
//! shift control, closed-loop drivers), track events, and the summary.
//!
//! Determinism: the run is a pure function of its inputs. No clock, no
//! randomness, no hash maps; every sum over wheels is grouped by axle
//! (left + right) so that the mirror image of a run is bit-for-bit its mirror.

mod ecu;
mod monitor;
mod trace;

use serde::{Deserialize, Serialize};

use crate::driver::{Driver, DriverInputs, Observation, StartState};
use crate::model::{
    ground_speed, initial_state, ix, Held, Inputs, Outputs, StateVector, Surroundings, Vehicle,
    N_STATES,
};
use crate::params::StopRuleParams;
use crate::track::Track;
use crate::SimError;

pub use ecu::Shift;
use monitor::{Stats, TrackMonitor};
pub use trace::{timeseries_csv, TraceRow};

/// Largest step the integrator accepts [s] (stability of the stiffest loop, the wheel/tyre spin mode).
pub const MAX_DT_S: f64 = 0.01;

/// Integration options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Integrator step [s], (0, [`MAX_DT_S`]].
    pub dt_s: f64,
    /// Record a time-series row every this many seconds (`None`: no trace).
    pub record_interval_s: Option<f64>,
    /// Stop on spin and on leaving the road (`true` for track sections). `false`
    /// turns the road into an open plane for vehicle tests (skid-pad, acceleration).
    pub enforce_track: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            dt_s: DEFAULT_DT_S,
            record_interval_s: None,
            enforce_track: true,
        }
    }
}

/// The default step: the accuracy of the numerics test (halving it moves the
/// section time by < 2 ms) at the cost budget of the benchmark.
pub const DEFAULT_DT_S: f64 = 0.01;

/// Why a run is not feasible.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ViolationKind {
    /// A tyre left the road (curbs count as walls).
    OffTrack,
    /// Body slip or heading error beyond the spin threshold.
    Spin,
    /// A wheel locked under braking.
    WheelLock,
    /// The line at C was not reached within the time cap.
    TimeCap,
    /// The state became non-finite or unphysical (numerical failure).
    Diverged,
    /// The run was stopped before C (in the wall): how far short.
    Unfinished,
    /// The CG crossed B or C farther from the centre line than the track's gate allows.
    GateMissed,
}

/// One reason a run is infeasible, with a size for constraint handling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct Violation {
    pub kind: ViolationKind,
    pub detail: String,
    /// How far past the limit, in the unit the detail names (m, deg, s).
    pub amount: f64,
}

/// Where and when a run that did not reach C ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopPoint {
    pub time_s: f64,
    /// Arc length from A and offset from the centre line of the CG [m].
    pub s_m: f64,
    pub n_m: f64,
    pub speed_kmh: f64,
}

/// The numbers a race engineer reads first (the keys of `summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Time from A to C [s]; `None` if C was not reached (see `stopped`, `violations`).
    pub section_time_s: Option<f64>,
    /// Speed at C [km/h]; `None` if C was not reached.
    pub exit_speed_kmh: Option<f64>,
    pub start_speed_kmh: f64,
    pub min_speed_kmh: f64,
    pub path_length_m: f64,
    pub peak_decel_ms2: f64,
    pub peak_lateral_acc_ms2: f64,
    pub peak_yaw_rate_degs: f64,
    pub peak_rear_slip_deg: f64,
    pub peak_steering_wheel_deg: f64,
    pub max_track_deviation_m: f64,
    /// Offset of the CG from the centre line where it passes B and C [m]
    /// (`None` where it did not get there).
    pub deviation_at_b_m: Option<f64>,
    pub deviation_at_c_m: Option<f64>,
    /// Time at which the CG passes B [s].
    pub time_at_b_s: Option<f64>,
    pub reached_c: bool,
    /// Where the run ended if it did not reach C.
    pub stopped: Option<StopPoint>,
    /// How far a tyre got beyond the road edge, worst case over A→C [m] (0 on the road).
    pub max_off_road_m: f64,
    /// Smallest distance of a tyre's outer tread from the road edge over A→C
    /// [m], negative where it went beyond, and where (arc length from A) [m].
    pub min_edge_clearance_m: f64,
    pub min_edge_clearance_at_m: f64,
    pub feasible: bool,
    pub violations: Vec<Violation>,
    pub steps: u64,
}

impl Summary {
    /// Section time, or the time at which the run stopped [s].
    pub fn time_or_stop_s(&self) -> f64 {
        self.section_time_s
            .or(self.stopped.as_ref().map(|p| p.time_s))
            .unwrap_or(0.0)
    }
    /// Exit speed, or the speed where the run stopped [km/h].
    pub fn speed_or_stop_kmh(&self) -> f64 {
        self.exit_speed_kmh
            .or(self.stopped.as_ref().map(|p| p.speed_kmh))
            .unwrap_or(0.0)
    }
}

/// The crossing of a timing line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Arc length of the line from A [m].
    pub s_m: f64,
    /// Time at which the CG crossed it [s].
    pub time_s: f64,
    pub speed_kmh: f64,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct SimResult {
    pub summary: Summary,
    pub trace: Vec<TraceRow>,
    /// Crossings of the track's timing lines, in order (those reached).
    pub splits: Vec<Split>,
    /// The state after the last step (just past C when C was reached): where a
    /// following section starts.
    pub end: RunState,
}

/// The whole state of a run between two steps: what a chained section starts
/// from where the previous one ended (world coordinates; the step count keeps
/// the controllers' sampling grid and the clock `t = step × dt` continuous).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    #[serde(with = "state_vector")]
    pub state: StateVector,
    pub held: Held,
    pub shift: Shift,
    /// Steps since the start of the first run of the chain.
    pub step: u64,
    /// The step the state was integrated with [s]; a resumed run must use it.
    pub dt_s: f64,
}

/// The state vector as a JSON array of its 46 numbers.
mod state_vector {
    use super::{StateVector, N_STATES};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(v: &StateVector, s: S) -> Result<S::Ok, S::Error> {
        v.as_slice().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<StateVector, D::Error> {
        let v: Vec<f64> = Vec::deserialize(d)?;
        if v.len() != N_STATES || v.iter().any(|x| !x.is_finite()) {
            return Err(serde::de::Error::custom(format!(
                "a state vector is {N_STATES} finite numbers, got {} values",
                v.len()
            )));
        }
        let mut out = [0.0; N_STATES];
        out.copy_from_slice(&v);
        Ok(out)
    }
}

/// Where a run starts.
#[derive(Debug, Clone, Copy)]
pub enum Start<'a> {
    /// Rolling straight at A in driving equilibrium (the paper's start).
    Steady(&'a StartState),
    /// Exactly where another run ended: a chained section.
    Resume(&'a RunState),
}

/// Runs one manoeuvre from A until the CG crosses C (or a stop condition).
pub fn simulate(
    vehicle: &Vehicle,
    track: &Track,
    start: &StartState,
    driver: &mut dyn Driver,
    config: &SimConfig,
) -> Result<SimResult, SimError> {
    simulate_from(vehicle, track, Start::Steady(start), driver, config)
}

/// Runs from `start` until the CG crosses C (or a stop condition). A resumed
/// run's section time is measured from its start; its clock goes on.
///
/// Each step: at a controller sample the driver and the ECU read the sensors
/// and set the inputs and the held states; the integrator advances the state
/// by one RK4 step; the track monitor places the car, records what it passed
/// and the stop rules decide whether the run goes on.
pub fn simulate_from(
    vehicle: &Vehicle,
    track: &Track,
    start: Start,
    driver: &mut dyn Driver,
    config: &SimConfig,
) -> Result<SimResult, SimError> {
    let dt = config.dt_s;
    if !(dt.is_finite() && dt > 0.0 && dt <= MAX_DT_S) {
        return Err(SimError::InvalidStep {
            dt_s: dt,
            max_s: MAX_DT_S,
        });
    }
    if let Some(r) = config.record_interval_s {
        if !(r.is_finite() && r > 0.0) {
            return Err(SimError::InvalidRecordInterval(r));
        }
    }
    let surroundings = Surroundings::of(track.environment());
    let (mut s, mut held, mut shift, step0) = start_of_run(vehicle, track, start, driver, dt)?;
    let u0 = match start {
        Start::Steady(start) => start.speed_kmh / 3.6,
        Start::Resume(_) => ground_speed(&s),
    };
    let t0 = step0 as f64 * dt;
    let mut monitor = TrackMonitor::new(track, &s, u0);
    let time_cap = track.time_cap_s();

    // ---- controller timing: sampled on the step grid every `period` seconds
    let period = vehicle.params.brakes.controller_period_s;
    let steps_per_tick = ((period / dt).round() as u64).max(1);

    let mut trace = Vec::new();
    let record_every = config
        .record_interval_s
        .map(|r| ((r / dt).round() as u64).max(1));

    let rules = &vehicle.params.stop_rules;
    let mut stats = Stats::new(u0);
    let mut lock_time_s = 0.0;
    let mut t = t0;
    let mut step: u64 = step0;
    let mut stop_reason: Option<Violation> = None;
    let mut stopped_in_wall = false;
    let max_steps = step0 + (time_cap / dt).ceil() as u64 + 1;
    let mut rk4 = Rk4::new();
    let mut out = Outputs::default();

    loop {
        // ---- controller sample: the driver and the ECU read the sensors (state
        // only) and set the inputs of this step before its first RK stage
        if step.is_multiple_of(steps_per_tick) {
            let sensed = vehicle.sensors(&s, &surroundings);
            let heading_error = monitor::wrap_angle(s[ix::YAW] - monitor.last_heading);
            let obs = Observation {
                time_s: t,
                speed_ms: sensed.speed_ms,
                ax_ms2: sensed.ax_ms2,
                ay_ms2: sensed.ay_ms2,
                yaw_rate_rads: s[ix::YAW_RATE],
                engine_rpm: sensed.engine_rpm,
                gear: held.gear,
                s_m: monitor.prev_s,
                n_m: monitor.prev_n,
                heading_error_rad: heading_error,
                drive_slip: sensed.slip_ratio[0].max(sensed.slip_ratio[1]),
                x_m: s[ix::X],
                y_m: s[ix::Y],
                yaw_rad: s[ix::YAW],
                lateral_speed_ms: s[ix::V],
            };
            driver.sample(&obs);
            let d = driver.inputs(t);
            shift = ecu::shift_controller(vehicle, &mut held, shift, &d, &s, t, &sensed);
            ecu::abs_ebd(vehicle, &mut held, &d, &sensed);
        }
        // ---- first RK stage; its outputs also feed the recorder and the statistics
        let d1 = to_inputs(&driver.inputs(t));
        rk4.first_stage(vehicle, &s, &d1, &held, &surroundings, &mut out);

        // ---- record
        if let Some(every) = record_every {
            if step.is_multiple_of(every) {
                let d = driver.inputs(t);
                trace.push(trace::trace_row(
                    vehicle,
                    &s,
                    &out,
                    &d,
                    &held,
                    t,
                    (monitor.prev_s, monitor.prev_n),
                ));
            }
        }

        if step >= max_steps {
            break;
        }

        // ---- the remaining RK4 stages
        let dm = to_inputs(&driver.inputs(t + 0.5 * dt));
        let d4 = to_inputs(&driver.inputs(t + dt));
        stats.observe(&s, &out, &d1, vehicle, monitor.prev_s, monitor.point_c);
        let old_omega = [
            s[ix::WHEEL_SPEED],
            s[ix::WHEEL_SPEED + 1],
            s[ix::WHEEL_SPEED + 2],
            s[ix::WHEEL_SPEED + 3],
        ];
        rk4.finish(vehicle, &mut s, (&dm, &d4), &held, &surroundings, dt);
        step += 1;
        t = step as f64 * dt;
        lock_reversed_wheels(&mut s, &mut held, &old_omega, d1.handbrake);

        // every state checked without an early exit: vectorised, the same answer
        if !s.iter().fold(true, |finite, v| finite & v.is_finite()) {
            stop_reason = Some(Violation {
                kind: ViolationKind::Diverged,
                detail: format!("state became non-finite at t = {t:.3} s"),
                amount: 1.0,
            });
            break;
        }

        // ---- track events
        let place = monitor.observe(vehicle, &s, (t, dt, t0), config.enforce_track);
        if monitor.crossed_c.is_some() {
            break;
        }

        // ---- stop rules
        if monitor::a_wheel_is_locked(vehicle, &s, place.speed_ms) {
            lock_time_s += dt;
        }
        if config.enforce_track {
            if let Some(spin) = monitor::spin(rules, &s, &place, t) {
                stop_reason = Some(spin);
                break;
            }
        }
        if config.enforce_track && place.worst_edge_m > rules.off_track_abort_m {
            stopped_in_wall = true;
            break;
        }
        if let Some(what) = monitor::unphysical(rules, &s) {
            stop_reason = Some(Violation {
                kind: ViolationKind::Diverged,
                detail: format!(
                    "{what} at t = {t:.3} s: the integration became unstable \
                     (a stiffer car needs a smaller step than dt = {} ms)",
                    dt * 1e3
                ),
                amount: 1.0,
            });
            break;
        }
        if config.enforce_track && s[ix::U] < -rules.rolling_back_speed_ms {
            stop_reason = Some(Violation {
                kind: ViolationKind::Spin,
                detail: format!("car rolling backwards at t = {t:.2} s"),
                amount: 1.0,
            });
            break;
        }
    }

    let ending = Ending {
        t_s: t - t0,
        time_cap_s: time_cap,
        lock_time_s,
        stop_reason,
        stopped_in_wall,
    };
    let summary = summarise(track, rules, &monitor, &stats, u0, ending, step - step0);
    Ok(SimResult {
        summary,
        trace,
        splits: monitor.splits,
        end: RunState {
            state: s,
            held,
            shift,
            step,
            dt_s: dt,
        },
    })
}

/// The state, held states, shift phase and step count a run starts from.
fn start_of_run(
    vehicle: &Vehicle,
    track: &Track,
    start: Start,
    driver: &mut dyn Driver,
    dt: f64,
) -> Result<(StateVector, Held, Shift, u64), SimError> {
    let n_gears = vehicle.params.powertrain.overall_ratios.len() as i8;
    match start {
        Start::Steady(start) => {
            if start.gear > n_gears {
                return Err(SimError::InvalidStart(format!(
                    "start gear {} but the car has {} gears",
                    start.gear, n_gears
                )));
            }
            // On the line at A, offset Ay, heading along the track.
            let (x0, y0) = track.world_at(0.0, start.lateral_offset_m);
            let heading0 = track.point_at(0.0).heading_rad + start.heading_offset_deg.to_radians();
            let first = driver.inputs(0.0);
            let (s, held) = initial_state(vehicle, (x0, y0, heading0), start, &first);
            Ok((s, held, Shift::Idle, 0))
        }
        Start::Resume(r) => {
            if r.dt_s != dt {
                return Err(SimError::InvalidStart(format!(
                    "the state to resume was integrated with dt = {} s, not {dt} s",
                    r.dt_s
                )));
            }
            if r.held.gear > n_gears {
                return Err(SimError::InvalidStart(format!(
                    "gear {} but the car has {} gears",
                    r.held.gear, n_gears
                )));
            }
            Ok((r.state, r.held, r.shift, r.step))
        }
    }
}

/// The classic fourth-order Runge–Kutta step with its stage buffers. The
/// inputs are held within a stage and taken at the stage's time (the driver
/// plan is a function of time); the held states are constant over the step.
struct Rk4 {
    k1: StateVector,
    k2: StateVector,
    k3: StateVector,
    k4: StateVector,
    tmp: StateVector,
}

impl Rk4 {
    fn new() -> Rk4 {
        let zero = [0.0; N_STATES];
        Rk4 {
            k1: zero,
            k2: zero,
            k3: zero,
            k4: zero,
            tmp: zero,
        }
    }

    /// The first stage, `k1 = f(s, inputs at t)`, with the outputs of the
    /// equations there (what the recorder and the statistics read).
    #[inline]
    fn first_stage(
        &mut self,
        vehicle: &Vehicle,
        s: &StateVector,
        inputs: &Inputs,
        held: &Held,
        surroundings: &Surroundings,
        out: &mut Outputs,
    ) {
        vehicle.derivatives(s, inputs, held, surroundings, &mut self.k1, Some(out));
    }

    /// The other three stages (inputs at the middle and the end of the step)
    /// and the update `s += dt/6 (k1 + 2 k2 + 2 k3 + k4)`.
    #[inline]
    fn finish(
        &mut self,
        vehicle: &Vehicle,
        s: &mut StateVector,
        (middle, end): (&Inputs, &Inputs),
        held: &Held,
        surroundings: &Surroundings,
        dt: f64,
    ) {
        let (k1, k2, k3, k4, tmp) = (
            &self.k1,
            &mut self.k2,
            &mut self.k3,
            &mut self.k4,
            &mut self.tmp,
        );
        for j in 0..N_STATES {
            tmp[j] = s[j] + 0.5 * dt * k1[j];
        }
        vehicle.derivatives(tmp, middle, held, surroundings, k2, None);
        for j in 0..N_STATES {
            tmp[j] = s[j] + 0.5 * dt * k2[j];
        }
        vehicle.derivatives(tmp, middle, held, surroundings, k3, None);
        for j in 0..N_STATES {
            tmp[j] = s[j] + dt * k3[j];
        }
        vehicle.derivatives(tmp, end, held, surroundings, k4, None);
        for j in 0..N_STATES {
            s[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
    }
}

/// Brake friction can stop a wheel but not reverse it: a wheel whose spin
/// changed sign over a step under braking is stopped and locked (the stick
/// phase, see [`crate::model::wheels`]); a turning wheel is not locked.
fn lock_reversed_wheels(
    s: &mut StateVector,
    held: &mut Held,
    old_omega: &[f64; 4],
    handbrake: f64,
) {
    for i in 0..4 {
        // `1e-6`: numerical guard (a pressure that has decayed to rounding
        // noise is no brake), not physics.
        let braking = s[ix::BRAKE_PRESSURE + i] > 1e-6 || (i >= 2 && handbrake > 0.0);
        let w = &mut s[ix::WHEEL_SPEED + i];
        if braking && old_omega[i] != 0.0 && (*w * old_omega[i] < 0.0) {
            *w = 0.0;
            held.locked[i] = true;
        } else if *w != 0.0 {
            held.locked[i] = false;
        }
    }
}

/// How a run ended, for its summary.
struct Ending {
    /// Time since the run's start at its end [s].
    t_s: f64,
    time_cap_s: f64,
    lock_time_s: f64,
    stop_reason: Option<Violation>,
    stopped_in_wall: bool,
}

/// The run's summary and its violations from what the monitor saw.
fn summarise(
    track: &Track,
    rules: &StopRuleParams,
    monitor: &TrackMonitor,
    stats: &Stats,
    u0: f64,
    ending: Ending,
    steps: u64,
) -> Summary {
    let mut violations: Vec<Violation> = Vec::new();
    let point_c = monitor.point_c;
    let crossed_c = monitor.crossed_c;
    let (off_track_worst, off_track_at) = (monitor.off_track_worst, monitor.off_track_at);
    if off_track_worst > 0.0 {
        violations.push(Violation {
            kind: ViolationKind::OffTrack,
            detail: format!(
                "a tyre was {off_track_worst:.2} m beyond the road edge at s = {off_track_at:.1} m"
            ),
            amount: off_track_worst,
        });
    }
    let lock_time_s = ending.lock_time_s;
    if lock_time_s > 0.0 {
        violations.push(Violation {
            kind: ViolationKind::WheelLock,
            detail: format!("a wheel was locked for {lock_time_s:.3} s"),
            amount: lock_time_s,
        });
    }
    if let Some(v) = ending.stop_reason {
        violations.push(v);
    }
    let last_s = monitor.prev_s;
    let time_cap = ending.time_cap_s;
    let (reached, stopped) = match crossed_c {
        Some(_) => (true, None),
        None => {
            let short_m = (point_c - last_s).max(0.0);
            // The size of "how far short" is the same whether time ran out or the car hit
            // the wall, so that constraint handling sees one continuous measure.
            // `point_c.max(1.0)`: numerical guard (a C at or near A), not a rule.
            let amount = short_m / point_c.max(1.0) + rules.unfinished_min_amount;
            let only_off_track = violations.iter().all(|v| v.kind == ViolationKind::OffTrack);
            if ending.stopped_in_wall {
                let detail =
                    format!("stopped in the wall at s = {last_s:.1} m, {short_m:.1} m short of C");
                if only_off_track {
                    violations.push(Violation {
                        kind: ViolationKind::Unfinished,
                        detail,
                        amount,
                    });
                } else if let Some(v) = violations
                    .iter_mut()
                    .find(|v| v.kind == ViolationKind::OffTrack)
                {
                    // Another violation (a lock) already sizes the failure; the shortfall is
                    // told, not added, as it has always been.
                    v.detail = format!("{}; {detail}", v.detail);
                }
            } else if only_off_track {
                violations.push(Violation {
                    kind: ViolationKind::TimeCap,
                    detail: format!(
                        "did not reach C within {time_cap:.1} s ({short_m:.1} m short)"
                    ),
                    amount,
                });
            }
            (
                false,
                Some(StopPoint {
                    time_s: ending.t_s,
                    s_m: last_s,
                    n_m: monitor.prev_n,
                    speed_kmh: monitor.prev_speed * 3.6,
                }),
            )
        }
    };
    if let Some(limit) = track.gate_limit_m() {
        let at_c = crossed_c.map(|c| c.3);
        for (point, n) in [("B", monitor.b_seen.map(|b| b.1)), ("C", at_c)] {
            if let Some(n) = n {
                if n.abs() > limit {
                    violations.push(Violation {
                        kind: ViolationKind::GateMissed,
                        detail: format!(
                            "the CG crossed {point} {:.2} m off the centre line (gate ±{limit} m)",
                            n.abs()
                        ),
                        amount: n.abs() - limit,
                    });
                }
            }
        }
    }
    let path = crossed_c.map_or(monitor.prev_path, |c| c.2);
    let worst_edge_seen = monitor.worst_edge_seen;
    Summary {
        section_time_s: crossed_c.map(|c| c.0),
        exit_speed_kmh: crossed_c.map(|c| c.1 * 3.6),
        start_speed_kmh: u0 * 3.6,
        min_speed_kmh: stats.min_speed * 3.6,
        path_length_m: path,
        peak_decel_ms2: stats.peak_decel,
        peak_lateral_acc_ms2: stats.peak_lat,
        peak_yaw_rate_degs: stats.peak_yaw.to_degrees(),
        peak_rear_slip_deg: stats.peak_rear_slip.to_degrees(),
        peak_steering_wheel_deg: stats.peak_steer.to_degrees(),
        max_track_deviation_m: monitor.max_dev,
        deviation_at_b_m: monitor.b_seen.map(|b| b.1),
        deviation_at_c_m: crossed_c.map(|c| c.3),
        time_at_b_s: monitor.b_seen.map(|b| b.0),
        reached_c: reached,
        stopped,
        max_off_road_m: off_track_worst.max(0.0),
        min_edge_clearance_m: if worst_edge_seen.is_finite() {
            -worst_edge_seen
        } else {
            0.0
        },
        min_edge_clearance_at_m: monitor.worst_edge_at,
        feasible: violations.is_empty(),
        violations,
        steps,
    }
}

#[inline]
fn to_inputs(d: &DriverInputs) -> Inputs {
    Inputs {
        steering_wheel_rad: d.steering_wheel_rad,
        brake: d.brake,
        throttle: d.throttle,
        handbrake: d.handbrake,
    }
}

//! Driving a circuit: the reference line, its QSS bound and the driver's
//! target on it, and one run of the full model with the closed-loop driver —
//! a whole flying lap or a section of it.
//!
//! Everything per lap is computed once ([`LapPlan`]): the line along the lap,
//! the QSS profile with the whole envelope (the bound a user compares with)
//! and with the driver's share of it (the driver's target speeds). A section
//! takes both as they are on its window of the lap, so a section's baseline
//! is the lap's baseline driven over that stretch, entered at the speed the
//! driver's lap has there.
//!
//! A flying lap starts on the line at A with the driver's target speed there,
//! in the gear the driver would choose, heading along the line; it ends when
//! the car crosses the start line again.

use crate::circuit::{Circuit, ReferenceLine, SectionSpec};
use crate::closed_loop::{ClosedLoopFile, LineFollower};
use crate::driver::StartState;
use crate::envelope::Envelope;
use crate::line::LineProfile;
use crate::model::Vehicle;
use crate::qss::{self, Ends, EnvelopeUse, QssPoint, QssProfile};
use crate::sim::{simulate, SimConfig, SimResult, TYRE_HALF_WIDTH_M};
use crate::track::Track;
use crate::{ParamError, SimError};

/// Spacing of reference lines and speed profiles along the centre line [m].
pub const PROFILE_SPACING_M: f64 = 0.5;

/// A lap made ready to drive: line, bound and target, computed once.
#[derive(Debug, Clone)]
pub struct LapPlan {
    pub circuit: Circuit,
    /// The reference line, kept inside the edges.
    pub reference: ReferenceLine,
    /// The lap as a track (s from the start line, C one lap on).
    pub track: Track,
    pub line: LineProfile,
    /// QSS with the whole envelope: the lap-time bound.
    pub bound: QssProfile,
    /// QSS with the driver's share of the envelope: its target speeds.
    pub target: QssProfile,
}

/// How far the centre of a tyre's tread may come to the edge: half the wider
/// track plus the tread's half width [m].
pub fn car_half_width_m(vehicle: &Vehicle) -> f64 {
    let g = &vehicle.params.geometry;
    0.5 * g.track_front_m.max(g.track_rear_m) + TYRE_HALF_WIDTH_M
}

impl LapPlan {
    /// Prepares `circuit` driven on `reference` (kept `car half width + the
    /// driver's edge margin` inside the edges) by `vehicle` with `envelope`.
    pub fn new(
        circuit: &Circuit,
        reference: &ReferenceLine,
        vehicle: &Vehicle,
        envelope: &Envelope,
        driver: &ClosedLoopFile,
    ) -> Result<LapPlan, ParamError> {
        let keep = car_half_width_m(vehicle) + driver.line.edge_margin_m;
        let reference = reference.kept_inside(circuit, keep);
        let track = circuit.lap(circuit.name())?;
        let l = circuit.length_m();
        let spacing = l / (l / PROFILE_SPACING_M).round();
        let line = LineProfile::on_lap(circuit, &reference, spacing, track.length_m());
        let bound = qss::profile(envelope, &line, l, Ends::Lap, EnvelopeUse::FULL);
        let target = qss::profile(envelope, &line, l, Ends::Lap, driver.envelope_use());
        Ok(LapPlan {
            circuit: circuit.clone(),
            reference,
            track,
            line,
            bound,
            target,
        })
    }

    /// The QSS lap time of the bound [s].
    pub fn qss_lap_time_s(&self) -> f64 {
        self.bound.time_s
    }
}

/// A run of the full model with the closed-loop driver, with what it drove to.
#[derive(Debug, Clone)]
pub struct DrivenRun {
    pub track: Track,
    pub line: LineProfile,
    /// The bound and the driver's target over this run's window.
    pub bound: QssProfile,
    pub target: QssProfile,
    pub start: StartState,
    pub result: SimResult,
}

impl DrivenRun {
    /// The QSS time over the run's window [s].
    pub fn qss_time_s(&self) -> f64 {
        self.bound.time_s
    }
}

/// A profile of a closed lap resampled over the window `[from, from + length]`
/// of the lap, on `spacing_m` from the window's start; times from its start.
fn window(
    lap: &QssProfile,
    lap_length_m: f64,
    from_m: f64,
    length_m: f64,
    spacing_m: f64,
) -> QssProfile {
    let count = (length_m / spacing_m).floor() as usize + 1;
    let t0 = lap.time_at(from_m);
    let mut points = Vec::with_capacity(count);
    for i in 0..count {
        let s = i as f64 * spacing_m;
        let raw = from_m + s;
        let laps = (raw / lap_length_m).floor();
        let sc = raw - laps * lap_length_m;
        let p = lap.point_at(sc);
        points.push(QssPoint {
            s_m: s,
            time_s: p.time_s + laps * lap.time_s - t0,
            ..p
        });
    }
    let time_s = points.last().map_or(0.0, |p| p.time_s);
    QssProfile {
        points,
        time_s,
        spacing_m,
    }
}

/// Drives a track with the closed-loop driver along `line` at `target`.
#[allow(clippy::too_many_arguments)]
fn drive(
    track: Track,
    line: LineProfile,
    bound: QssProfile,
    target: QssProfile,
    vehicle: &Vehicle,
    envelope: &Envelope,
    driver: &ClosedLoopFile,
    config: &SimConfig,
) -> Result<DrivenRun, SimError> {
    let (v0, _) = target.at(0.0);
    let a = line.at(0.0);
    let centre_heading = track.point_at(0.0).heading_rad;
    let gear = vehicle.gear_for_speed(v0, driver.gears.upshift_rpm - driver.gears.hysteresis_rpm);
    let start = StartState {
        speed_kmh: v0 * 3.6,
        gear,
        lateral_offset_m: a.n_m,
        heading_offset_deg: (a.heading_rad - centre_heading)
            .to_degrees()
            .clamp(-45.0, 45.0),
    };
    let air = track.environment().air_density_kgm3();
    let mut follower = LineFollower::new(driver, vehicle, envelope, &line, &target, gear, air);
    let result = simulate(vehicle, &track, &start, &mut follower, config)?;
    Ok(DrivenRun {
        track,
        line,
        bound,
        target,
        start,
        result,
    })
}

/// One flying lap.
pub fn drive_lap(
    plan: &LapPlan,
    vehicle: &Vehicle,
    envelope: &Envelope,
    driver: &ClosedLoopFile,
    config: &SimConfig,
) -> Result<DrivenRun, SimError> {
    drive(
        plan.track.clone(),
        plan.line.clone(),
        plan.bound.clone(),
        plan.target.clone(),
        vehicle,
        envelope,
        driver,
        config,
    )
}

/// A section of the lap, entered at the driver's lap speed there.
pub fn drive_section(
    plan: &LapPlan,
    spec: &SectionSpec,
    vehicle: &Vehicle,
    envelope: &Envelope,
    driver: &ClosedLoopFile,
    config: &SimConfig,
) -> Result<Result<DrivenRun, SimError>, ParamError> {
    let track = plan.circuit.section(plan.circuit.name(), spec)?;
    let window_of = track
        .circuit()
        .cloned()
        .expect("a circuit section knows its window");
    let l = window_of.lap_length_m;
    let from = window_of.from_m;
    let line = plan
        .line
        .window(l, from, track.length_m(), PROFILE_SPACING_M);
    let length = track.point_c_m();
    let bound = window(&plan.bound, l, from, length, PROFILE_SPACING_M);
    // The driver reads its target a little past C.
    let target = window(&plan.target, l, from, length + 50.0, PROFILE_SPACING_M);
    Ok(drive(
        track, line, bound, target, vehicle, envelope, driver, config,
    ))
}

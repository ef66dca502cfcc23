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
use crate::sim::{simulate, simulate_from, SimConfig, SimResult, Start};
use crate::track::Track;
use crate::{ParamError, SimError};

/// Spacing of reference lines and speed profiles along the centre line [m].
pub const PROFILE_SPACING_M: f64 = 0.5;

/// A lap's reference line and its QSS bound: what `apex lap qss` reports,
/// and the first half of a [`LapPlan`].
#[derive(Debug, Clone)]
pub struct LapBound {
    /// The reference line, kept inside the edges.
    pub reference: ReferenceLine,
    /// The line along the lap, every [`PROFILE_SPACING_M`] of the centre line.
    pub line: LineProfile,
    /// QSS with the whole envelope: the lap-time bound.
    pub bound: QssProfile,
}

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
    0.5 * g.track_front_m.max(g.track_rear_m) + g.tyre_half_width_m
}

impl LapBound {
    /// `circuit` driven on `reference` (kept `car half width + the driver's
    /// edge margin` inside the edges) by `vehicle` with `envelope`: the line
    /// over one lap and its QSS bound.
    pub fn new(
        circuit: &Circuit,
        reference: &ReferenceLine,
        vehicle: &Vehicle,
        envelope: &Envelope,
        driver: &ClosedLoopFile,
    ) -> LapBound {
        Self::with_line_until(
            circuit,
            reference,
            vehicle,
            envelope,
            driver,
            circuit.length_m(),
        )
    }

    /// [`LapBound::new`] with the line sampled on to `until_s` (at least one lap).
    fn with_line_until(
        circuit: &Circuit,
        reference: &ReferenceLine,
        vehicle: &Vehicle,
        envelope: &Envelope,
        driver: &ClosedLoopFile,
        until_s: f64,
    ) -> LapBound {
        let keep = car_half_width_m(vehicle) + driver.line.edge_margin_m;
        let (reference, placed) = reference.kept_inside_placed(circuit, keep);
        let l = circuit.length_m();
        let spacing = l / (l / PROFILE_SPACING_M).round();
        let line =
            LineProfile::on_lap_placed(circuit, reference.name(), &placed, spacing, until_s.max(l));
        let bound = qss::profile(envelope, &line, l, Ends::Lap, EnvelopeUse::FULL);
        LapBound {
            reference,
            line,
            bound,
        }
    }

    /// The QSS lap time of the bound [s].
    pub fn qss_lap_time_s(&self) -> f64 {
        self.bound.time_s
    }
}

impl LapPlan {
    /// Prepares `circuit` driven on `reference` (kept `car half width + the
    /// driver's edge margin` inside the edges) by `vehicle` with `envelope`:
    /// the [`LapBound`], the lap as a track, the line over it and the
    /// driver's target speeds.
    pub fn new(
        circuit: &Circuit,
        reference: &ReferenceLine,
        vehicle: &Vehicle,
        envelope: &Envelope,
        driver: &ClosedLoopFile,
    ) -> Result<LapPlan, ParamError> {
        let track = circuit.lap(circuit.name())?;
        // The line goes on past C with the track's table.
        let LapBound {
            reference,
            line,
            bound,
        } = LapBound::with_line_until(
            circuit,
            reference,
            vehicle,
            envelope,
            driver,
            track.length_m(),
        );
        let l = circuit.length_m();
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

/// How far past C a section's target speed is computed, so that braking for
/// what follows C is in it [m].
pub const AHEAD_PAST_C_M: f64 = 400.0;
/// Over this distance past C a candidate line returns to the lap's line [m].
pub const BLEND_PAST_C_M: f64 = 40.0;

/// The car's and the driver's state where a section ended: where the next
/// one starts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ChainState {
    pub run: crate::sim::RunState,
    pub driver: crate::closed_loop::FollowerState,
    /// When the car crossed the line where this state's section starts, on the
    /// chain's clock [s] (it lies within the last step before `run`).
    pub crossed_at_s: f64,
}

/// Who drives and how the run is integrated: the car, what the driver knows
/// of it (its envelope), the driver, the integration options.
#[derive(Debug, Clone, Copy)]
pub struct Crew<'a> {
    pub vehicle: &'a Vehicle,
    pub envelope: &'a Envelope,
    pub driver: &'a ClosedLoopFile,
    pub config: &'a SimConfig,
}

/// What a candidate asks the driver to do on a section: move the line
/// sideways at knots along it, and use more or less of the envelope.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SectionChoice {
    /// Sideways offset of the line at each knot, positive to the left [m].
    pub offsets_m: Vec<f64>,
    /// Shares of the envelope the target speed asks for.
    pub lateral_use: f64,
    pub traction_use: f64,
    pub braking_use: f64,
}

/// A section of a lap made ready to drive many times: the optimiser's
/// candidates differ only in their [`SectionChoice`].
#[derive(Debug, Clone)]
pub struct SectionSetup {
    pub spec: SectionSpec,
    pub track: Track,
    /// The lap's line over the section and [`AHEAD_PAST_C_M`] beyond.
    pub line: LineProfile,
    /// The lap's bound over the section.
    pub bound: QssProfile,
    /// Where the knots lie along the line (its own arc length from A) [m];
    /// the last one is at C.
    pub knots_m: Vec<f64>,
}

/// A run of a section with a choice.
#[derive(Debug, Clone)]
pub struct SectionRun {
    pub result: SimResult,
    /// Section time from crossing A to crossing C [s] (`None` if C was not reached).
    pub time_s: Option<f64>,
    /// Where the next section starts (`None` if C was not reached).
    pub end: Option<ChainState>,
    pub line: LineProfile,
    pub target: QssProfile,
}

impl SectionSetup {
    /// The section `spec` of `plan`'s lap, with knots every about `knot_spacing_m`
    /// of the line between A and C (at least one, at C).
    pub fn new(
        plan: &LapPlan,
        spec: &SectionSpec,
        knot_spacing_m: f64,
    ) -> Result<SectionSetup, ParamError> {
        let name = plan.circuit.name().to_string();
        let track = plan.circuit.section(&name, spec)?;
        let window_of = track
            .circuit()
            .cloned()
            .expect("a circuit section knows its window");
        let l = window_of.lap_length_m;
        let length = track.point_c_m();
        let line = plan.line.window(
            l,
            window_of.from_m,
            length + AHEAD_PAST_C_M,
            PROFILE_SPACING_M,
        );
        let bound = window(&plan.bound, l, window_of.from_m, length, PROFILE_SPACING_M);
        let at_c = line.at(length).distance_m;
        let count = ((at_c / knot_spacing_m.max(1.0)).round() as usize).max(1);
        let knots_m = (1..=count)
            .map(|k| at_c * k as f64 / count as f64)
            .collect();
        Ok(SectionSetup {
            spec: spec.clone(),
            track,
            line,
            bound,
            knots_m,
        })
    }

    /// The lap driver's own choice: no offsets, its shares of the envelope.
    pub fn baseline_choice(&self, driver: &ClosedLoopFile) -> SectionChoice {
        SectionChoice {
            offsets_m: vec![0.0; self.knots_m.len()],
            lateral_use: driver.speed.lateral_use,
            traction_use: driver.speed.longitudinal_use,
            braking_use: driver.speed.longitudinal_use,
        }
    }

    /// The candidate's line (the lap's line moved by a natural cubic spline
    /// through the offset `start_offset_m` at A, the knots' offsets and 0 from
    /// [`BLEND_PAST_C_M`] past C on) and its target speed (QSS on that line with
    /// the choice's shares, entered at `entry_speed_ms`).
    pub fn candidate(
        &self,
        choice: &SectionChoice,
        start_offset_m: f64,
        entry_speed_ms: f64,
        envelope: &Envelope,
    ) -> Result<(LineProfile, QssProfile), String> {
        if choice.offsets_m.len() != self.knots_m.len() {
            return Err(format!(
                "{} offsets for {} knots",
                choice.offsets_m.len(),
                self.knots_m.len()
            ));
        }
        let at_c = self.knots_m[self.knots_m.len() - 1];
        let mut points = vec![(0.0, start_offset_m)];
        points.extend(
            self.knots_m
                .iter()
                .copied()
                .zip(choice.offsets_m.iter().copied()),
        );
        points.push((at_c + BLEND_PAST_C_M, 0.0));
        points.push((at_c + BLEND_PAST_C_M + 10.0, 0.0));
        let spline = crate::spline::NaturalSpline::through(&points)
            .ok_or_else(|| "the knots do not make a line".to_string())?;
        let line = self
            .line
            .displaced(&self.track, &|sigma| spline.eval(sigma));
        let use_ = EnvelopeUse {
            lateral: choice.lateral_use,
            traction: choice.traction_use,
            braking: choice.braking_use,
        };
        let end = line.points[line.points.len() - 1].s_m;
        let target = qss::profile(
            envelope,
            &line,
            end,
            Ends::Section {
                entry_speed_ms: Some(entry_speed_ms),
            },
            use_,
        );
        Ok((line, target))
    }

    /// Drives the section with `choice`, from `start` (a chained state) or,
    /// without one, steady on the line at A at the lap driver's target speed
    /// there (`lap_target`: the lap's target profile).
    pub fn drive(
        &self,
        choice: &SectionChoice,
        start: Option<&ChainState>,
        lap_target: &QssProfile,
        crew: &Crew,
    ) -> Result<SectionRun, String> {
        let Crew {
            vehicle,
            envelope,
            driver,
            config,
        } = *crew;
        let a = self.line.at(0.0);
        let window_of = self.track.circuit().expect("a circuit section");
        let (entry, offset) = match start {
            Some(c) => {
                let s = &c.run.state;
                let v = (s[crate::model::ix::U].powi(2) + s[crate::model::ix::V].powi(2)).sqrt();
                let e = a.lateral_offset_of(s[crate::model::ix::X], s[crate::model::ix::Y]);
                (v, e)
            }
            None => (lap_target.at(window_of.from_m).0, 0.0),
        };
        let (line, target) = self.candidate(choice, offset, entry, envelope)?;
        let air = self.track.environment().air_density_kgm3();
        let steady;
        let (gear, from) = match start {
            Some(c) => (c.run.held.gear, Start::Resume(&c.run)),
            None => {
                let gear = vehicle.gear_for_speed(
                    entry,
                    driver.gears.upshift_rpm - driver.gears.hysteresis_rpm,
                );
                let centre = self.track.point_at(0.0).heading_rad;
                steady = StartState {
                    speed_kmh: entry * 3.6,
                    gear,
                    lateral_offset_m: a.n_m,
                    heading_offset_deg: (a.heading_rad - centre).to_degrees().clamp(-45.0, 45.0),
                };
                (gear, Start::Steady(&steady))
            }
        };
        let mut follower = LineFollower::new(driver, vehicle, envelope, &line, &target, gear, air);
        if let Some(c) = start {
            follower.resume(&c.driver);
        }
        let result = simulate_from(vehicle, &self.track, from, &mut follower, config)
            .map_err(|e| e.to_string())?;
        // The run's clock started at its first step, as the simulator counts it.
        let t0 = (result.end.step - result.summary.steps) as f64 * config.dt_s;
        let crossed_a = start.map_or(t0, |c| c.crossed_at_s);
        let time_s = result.summary.section_time_s.map(|t| t0 + t - crossed_a);
        let end = result.summary.section_time_s.map(|t| ChainState {
            run: result.end.clone(),
            driver: follower.state(),
            crossed_at_s: t0 + t,
        });
        Ok(SectionRun {
            result,
            time_s,
            end,
            line,
            target,
        })
    }
}

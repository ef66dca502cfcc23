//! The whole lap: its sections optimised one after another and chained into
//! one continuous lap (the paper's closing claim: "Optimized passing of each
//! section gives the best total lap").
//!
//! **Sections.** By default one per detected corner with half the straights
//! either side ([`apex_sim::circuit::Circuit::sector_lines_m`]), the start
//! line splitting the sector it falls in; a piece shorter than
//! `min_section_m` is merged into its neighbour.
//!
//! **The chaining rule.** Sections are optimised in driving order. Section
//! k starts from the whole vehicle and driver state in which the chosen
//! solution of section k − 1 crossed its end (the first section starts on
//! the line at the lap driver's target speed, as a flying lap does). From
//! section k's final front the chosen solution is the feasible point with
//! the least `t_k + T_{k+1}(v_k)`: its section time plus the time the next
//! section's QSS target (the lap driver's shares of the envelope on the lap's
//! line) takes from the exit speed `v_k` — a faster exit is worth what it
//! saves downstream, not more. The last section takes the fastest point. A
//! point is passed over when the lap driver's own run of the next section
//! from its end state (the next section's baseline, seeded into its search)
//! is not feasible: a fast exit that leaves the car where the next corner
//! cannot be driven would leave the next search without a feasible point to
//! start from. The best [`MAX_TRIED`] points are tried, then the section's
//! own baseline; when none qualifies the best point is taken anyway. The
//! chained lap time is the sum of the section times, each from crossing its
//! A to crossing its C; one run of the whole lap with the chosen solutions,
//! switching at the section boundaries, reproduces it.
//!
//! The progress of a lap is a serialisable [`LapState`], so the same steps
//! run locally (`apex lap optimize`) and as a service job.

use apex_opt::{Individual, Problem};
use apex_sim::circuit::SectionSpec;
use apex_sim::closed_loop::{ClosedLoopFile, FollowerState, LineFollower};
use apex_sim::driver::{Driver, DriverInputs, Observation, StartState};
use apex_sim::lap::{ChainState, SectionSetup};
use apex_sim::line::LineProfile;
use apex_sim::qss::QssProfile;
use apex_sim::{simulate, SimConfig, SimResult};
use serde::{Deserialize, Serialize};

use crate::section::{LapBasis, SectionOptions, SectionProblem};

/// How a lap is split and searched.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LapSettings {
    /// The sections as `[from_m, to_m]` windows in driving order, covering the
    /// lap from the start line; `None`: one per corner.
    pub sections: Option<Vec<[f64; 2]>>,
    /// A detected piece shorter than this is merged into its neighbour [m].
    pub min_section_m: f64,
}

impl Default for LapSettings {
    fn default() -> Self {
        LapSettings {
            sections: None,
            min_section_m: 100.0,
        }
    }
}

/// The sections of a lap: given, checked to cover the lap in order from the
/// start line, or one per corner.
pub fn lap_sections(basis: &LapBasis, settings: &LapSettings) -> Result<Vec<SectionSpec>, String> {
    let l = basis.circuit.length_m();
    let bounds: Vec<f64> = match &settings.sections {
        Some(given) => {
            if given.is_empty() {
                return Err("sections: give at least one".into());
            }
            let mut b = vec![0.0];
            for (i, w) in given.iter().enumerate() {
                let expect = b[b.len() - 1];
                if (w[0] - expect).abs() > 0.5 {
                    return Err(format!(
                        "sections[{i}]: starts at {} m, the previous one ends at {expect:.1} m (sections cover the lap from the start line, in order)",
                        w[0]
                    ));
                }
                if w[1] <= w[0] + 10.0 || !w[1].is_finite() {
                    return Err(format!("sections[{i}]: at least 10 m long"));
                }
                b.push(w[1]);
            }
            let end = b[b.len() - 1];
            if (end - l).abs() > 0.5 {
                return Err(format!(
                    "sections: the last ends at {end} m, the lap at {l:.1} m"
                ));
            }
            *b.last_mut().expect("nonempty") = l;
            b
        }
        None => {
            let mut b = vec![0.0];
            b.extend(basis.circuit.sector_lines_m());
            b.push(l);
            // Merge the shortest piece into its shorter neighbour until none is short.
            while b.len() > 2 {
                let (i, len) = (0..b.len() - 1)
                    .map(|i| (i, b[i + 1] - b[i]))
                    .min_by(|x, y| x.1.total_cmp(&y.1))
                    .expect("at least one piece");
                if len >= settings.min_section_m {
                    break;
                }
                // The first piece joins the next, the last the previous, any other the
                // shorter of its neighbours.
                let into_previous =
                    i + 2 == b.len() || (i > 0 && b[i] - b[i - 1] <= b[i + 2] - b[i + 1]);
                let remove = if i == 0 {
                    1
                } else if into_previous {
                    i
                } else {
                    i + 1
                };
                b.remove(remove);
            }
            b
        }
    };
    Ok(bounds
        .windows(2)
        .map(|w| SectionSpec {
            from_m: w[0],
            to_m: w[1],
            point_b_m: None,
        })
        .collect())
}

/// A finished section of a lap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChosenSection {
    pub from_m: f64,
    pub to_m: f64,
    /// The chosen decision vector and its variables' names.
    pub x: Vec<f64>,
    pub names: Vec<String>,
    pub time_s: f64,
    pub exit_speed_kmh: f64,
    /// The lap driver's own run of the section from the same start.
    pub baseline_time_s: f64,
    pub baseline_exit_speed_kmh: f64,
    /// The QSS bound over the section (the lap's bound) and its exit speed.
    pub qss_time_s: f64,
    pub qss_exit_speed_kmh: f64,
    /// The front the choice was made from: (w1, w2, time, exit speed).
    pub front: Vec<[f64; 4]>,
    /// Where the next section starts.
    pub end: ChainState,
}

/// A lap's progress: its sections and those finished.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LapState {
    pub sections: Vec<SectionSpec>,
    pub done: Vec<ChosenSection>,
}

impl LapState {
    pub fn new(sections: Vec<SectionSpec>) -> LapState {
        LapState {
            sections,
            done: Vec::new(),
        }
    }

    pub fn finished(&self) -> bool {
        self.done.len() == self.sections.len()
    }

    /// The options of the next section's problem: the template's circuit,
    /// car and search, this section's window and its start.
    pub fn next_options(&self, template: &SectionOptions) -> Option<SectionOptions> {
        let spec = self.sections.get(self.done.len())?;
        Some(SectionOptions {
            from_m: spec.from_m,
            to_m: spec.to_m,
            start: self.done.last().map(|c| c.end.clone()),
            ..template.clone()
        })
    }

    /// The chained lap time so far [s].
    pub fn time_s(&self) -> f64 {
        self.done.iter().map(|c| c.time_s).sum()
    }

    /// Records the section just optimised: chooses from its final front by the
    /// chaining rule and re-runs the choice for its end state. `Err` if no
    /// point of the front is feasible.
    pub fn record(&mut self, problem: &SectionProblem, front: &[Individual]) -> Result<(), String> {
        let next = self
            .sections
            .get(self.done.len() + 1)
            .map(|spec| {
                SectionSetup::new(
                    &problem.basis().plan,
                    spec,
                    problem.options().knot_spacing_m,
                )
            })
            .transpose()
            .map_err(|e| e.to_string())?;
        // The feasible front points best first, then the section's baseline
        // (the lap driver's own run) if it is feasible.
        let mut tried: Vec<&[f64]> = ranked(problem, front, next.as_ref())
            .into_iter()
            .take(MAX_TRIED)
            .map(|i| front[i].x.as_slice())
            .collect();
        let Some(&best) = tried.first() else {
            return Err(format!(
                "section {:.0}–{:.0} m: no feasible point on the front",
                problem.options().from_m,
                problem.options().to_m
            ));
        };
        if problem.baseline_evaluation().is_feasible() {
            tried.push(problem.baseline_x());
        }
        let mut pick = None;
        let mut best_run = None;
        for x in tried {
            let run = problem.run(x, None)?;
            let drivable = match (&run.end, &next) {
                (None, _) => false,
                (Some(_), None) => true,
                (Some(end), Some(setup)) => problem.baseline_is_feasible_on(setup, end)?,
            };
            if drivable {
                pick = Some((x, run));
                break;
            }
            best_run.get_or_insert(run);
        }
        let (x, run) = match pick {
            Some(p) => p,
            None => (best, best_run.expect("the best point is tried first")),
        };
        let (time_s, end) = match (run.time_s, run.end) {
            (Some(t), Some(e)) => (t, e),
            _ => return Err("the chosen solution does not reach C when re-run".into()),
        };
        let (bt, bv) = problem.baseline_time_and_speed();
        let bound = &problem.setup().bound;
        let qss_exit = bound.points.last().map_or(f64::NAN, |p| p.speed_ms * 3.6);
        self.done.push(ChosenSection {
            from_m: problem.options().from_m,
            to_m: problem.options().to_m,
            x: x.to_vec(),
            names: problem
                .spec()
                .variables
                .iter()
                .map(|v| v.name().to_string())
                .collect(),
            time_s,
            exit_speed_kmh: run.result.summary.exit_speed_kmh.unwrap_or(f64::NAN),
            baseline_time_s: bt,
            baseline_exit_speed_kmh: bv,
            qss_time_s: bound.time_s,
            qss_exit_speed_kmh: qss_exit,
            front: front
                .iter()
                .filter(|f| f.evaluation.is_feasible())
                .map(|f| {
                    let e = &f.evaluation;
                    [e.objectives[0], e.objectives[1], e.metrics[0], e.metrics[1]]
                })
                .collect(),
            end,
        });
        Ok(())
    }
}

/// Most front points whose end the chaining rule checks before it falls back
/// to the section's baseline: each check is a run of the section and one of
/// the next, done where the lap is recorded (the coordinator's setup pool),
/// so their number must not grow with the population. A judgement: 9 of 9
/// points were passed over on the one lap seen to need it.
pub const MAX_TRIED: usize = 8;

/// The chaining rule (module doc): the feasible front points' indices, best
/// first by section time plus the next section's QSS time from the exit speed.
pub fn ranked(
    problem: &SectionProblem,
    front: &[Individual],
    next: Option<&SectionSetup>,
) -> Vec<usize> {
    let basis = problem.basis();
    let downstream = |v_exit_kmh: f64| match next {
        None => 0.0,
        Some(setup) => {
            let choice = setup.baseline_choice(&basis.driver);
            match setup.candidate(&choice, 0.0, v_exit_kmh / 3.6, &basis.envelope) {
                Ok((_, target)) => target.time_at(setup.track.point_c_m()),
                Err(_) => f64::INFINITY,
            }
        }
    };
    let mut scored: Vec<(usize, f64)> = front
        .iter()
        .enumerate()
        .filter(|(_, f)| f.evaluation.is_feasible())
        .map(|(i, f)| {
            let e = &f.evaluation;
            (i, e.metrics[0] + downstream(e.metrics[1]))
        })
        .collect();
    scored.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    scored.into_iter().map(|(i, _)| i).collect()
}

/// One driver for the whole lap: the chosen sections' drivers one after the
/// other, each taking over the previous one's state at its boundary.
struct SwitchingDriver<'a> {
    sections: Vec<(f64, f64, LineFollower<'a>)>,
    current: usize,
}

impl Driver for SwitchingDriver<'_> {
    fn sample(&mut self, obs: &Observation) {
        while self.current + 1 < self.sections.len() && obs.s_m >= self.sections[self.current].1 {
            let state: FollowerState = self.sections[self.current].2.state();
            self.current += 1;
            self.sections[self.current].2.resume(&state);
        }
        let (from, _, d) = &mut self.sections[self.current];
        let local = Observation {
            s_m: obs.s_m - *from,
            ..*obs
        };
        d.sample(&local);
    }
    fn inputs(&self, t_s: f64) -> DriverInputs {
        self.sections[self.current].2.inputs(t_s)
    }
}

/// The lines, targets and drivers of the chosen sections, rebuilt as their
/// runs drove them.
struct Rebuilt {
    window: (f64, f64),
    line: LineProfile,
    target: QssProfile,
    driver: ClosedLoopFile,
    gear: i8,
    entry_speed_ms: f64,
}

/// One run of the whole lap with the chosen solutions (trace every `record_s`).
pub fn resimulate(
    template: &SectionOptions,
    basis: &LapBasis,
    state: &LapState,
    record_s: Option<f64>,
) -> Result<SimResult, String> {
    if !state.finished() {
        return Err("the lap is not finished".into());
    }
    let mut rebuilt = Vec::new();
    let mut start: Option<&ChainState> = None;
    for (spec, chosen) in state.sections.iter().zip(&state.done) {
        let options = SectionOptions {
            from_m: spec.from_m,
            to_m: spec.to_m,
            start: start.cloned(),
            envelope: Some(basis.envelope.clone()),
            ..template.clone()
        };
        let problem = SectionProblem::with_basis(options, basis.clone())?;
        let (choice, driver, _) = problem.decode(&chosen.x)?;
        let setup = problem.setup();
        let a = setup.line.at(0.0);
        let (entry, offset, gear) = match start {
            Some(c) => {
                let s = &c.run.state;
                use apex_sim::model::ix;
                let v = (s[ix::U].powi(2) + s[ix::V].powi(2)).sqrt();
                let (sh, ch) = a.heading_rad.sin_cos();
                let e = -(s[ix::X] - a.x_m) * sh + (s[ix::Y] - a.y_m) * ch;
                (v, e, c.run.held.gear)
            }
            None => {
                let v = basis.plan.target.at(spec.from_m).0;
                let g = basis
                    .vehicle
                    .gear_for_speed(v, driver.gears.upshift_rpm - driver.gears.hysteresis_rpm);
                (v, 0.0, g)
            }
        };
        let (line, target) = setup.candidate(&choice, offset, entry, &basis.envelope)?;
        let window_of = setup.track.circuit().expect("a circuit section").clone();
        rebuilt.push(Rebuilt {
            window: (window_of.from_m, window_of.from_m + setup.track.point_c_m()),
            line,
            target,
            driver,
            gear,
            entry_speed_ms: entry,
        });
        start = Some(&chosen.end);
    }
    let air = basis.plan.track.environment().air_density_kgm3();
    let sections: Vec<(f64, f64, LineFollower)> = rebuilt
        .iter()
        .map(|r| {
            (
                r.window.0,
                r.window.1,
                LineFollower::new(
                    &r.driver,
                    &basis.vehicle,
                    &basis.envelope,
                    &r.line,
                    &r.target,
                    r.gear,
                    air,
                ),
            )
        })
        .collect();
    let first = &rebuilt[0];
    let a = first.line.at(0.0);
    let centre = basis.plan.track.point_at(0.0).heading_rad;
    let start_state = StartState {
        speed_kmh: first.entry_speed_ms * 3.6,
        gear: first.gear,
        lateral_offset_m: a.n_m,
        heading_offset_deg: (a.heading_rad - centre).to_degrees().clamp(-45.0, 45.0),
    };
    let mut driver = SwitchingDriver {
        sections,
        current: 0,
    };
    let config = SimConfig {
        dt_s: template.dt_s,
        record_interval_s: record_s,
        enforce_track: true,
    };
    simulate(
        &basis.vehicle,
        &basis.plan.track,
        &start_state,
        &mut driver,
        &config,
    )
    .map_err(|e| e.to_string())
}

/// How each section is searched: NSGA-II settings and budget, the same for
/// every section; section k is searched with seed `seed + k`.
#[derive(Debug, Clone, PartialEq)]
pub struct LapSearch {
    pub settings: apex_opt::Settings,
    pub termination: apex_opt::Termination,
    pub seed: u64,
}

/// Optimises a lap here, section after section ([`LapState`]), each search
/// started from the lap driver's own choice and random points, evaluated in
/// parallel. `progress` hears of each finished section (index, count).
pub fn optimise_locally(
    template: &SectionOptions,
    basis: &LapBasis,
    sections: Vec<SectionSpec>,
    search: LapSearch,
    mut progress: impl FnMut(&ChosenSection, usize, usize),
) -> Result<(LapState, u64), String> {
    let template = SectionOptions {
        envelope: Some(basis.envelope.clone()),
        ..template.clone()
    };
    let mut state = LapState::new(sections);
    let mut evaluations = 0;
    while let Some(options) = state.next_options(&template) {
        let k = state.done.len();
        let problem = SectionProblem::with_basis(options, basis.clone())?;
        let optimiser = apex_opt::Nsga2::with_initial(
            problem.spec().clone(),
            search.settings.clone(),
            search.seed.wrapping_add(k as u64),
            vec![problem.baseline_x().to_vec()],
        )
        .map_err(|e| e.to_string())?;
        let result = apex_opt::continue_run(&problem, optimiser, search.termination, |_| {})
            .map_err(|e| e.to_string())?;
        evaluations += result.evaluations;
        state.record(&problem, &result.front)?;
        progress(&state.done[k], k, state.sections.len());
    }
    Ok((state, evaluations))
}

/// One section in a [`LapReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct SectionReport {
    pub from_m: f64,
    pub to_m: f64,
    pub time_s: f64,
    pub exit_speed_kmh: f64,
    pub baseline_time_s: f64,
    pub baseline_exit_speed_kmh: f64,
    pub qss_time_s: f64,
    pub qss_exit_speed_kmh: f64,
    /// Time gained against the baseline [s] (positive: faster).
    pub gain_s: f64,
    pub front_size: usize,
    /// The chosen decision vector by variable name.
    pub decision: serde_json::Map<String, serde_json::Value>,
}

/// The result of a lap optimisation (`lap.json`, `GET /laps/{id}/result`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "utoipa", derive(utoipa::ToSchema))]
pub struct LapReport {
    pub track: String,
    pub line: String,
    pub vehicle: String,
    pub lap_length_m: f64,
    /// The chained lap: the sum of the section times.
    pub lap_time_s: f64,
    /// The closed-loop driver's lap (`None` if it did not finish).
    #[cfg_attr(feature = "utoipa", schema(required))]
    pub baseline_lap_time_s: Option<f64>,
    /// The QSS bound on the driver's line (kept inside the edges).
    pub qss_lap_time_s: f64,
    /// One run of the whole lap with the chosen solutions.
    #[cfg_attr(feature = "utoipa", schema(required))]
    pub resimulated_lap_time_s: Option<f64>,
    #[cfg_attr(feature = "utoipa", schema(required))]
    pub resimulation_difference_s: Option<f64>,
    #[cfg_attr(feature = "utoipa", schema(required))]
    pub gap_closed_percent: Option<f64>,
    pub vs_qss_percent: f64,
    pub feasible: bool,
    pub violations: Vec<apex_sim::Violation>,
    pub evaluations: u64,
    pub seed: u64,
    pub chaining_rule: String,
    pub sections: Vec<SectionReport>,
}

/// The chaining rule in one sentence, for reports.
pub const CHAINING_RULE: &str = "sections in driving order, each from the whole state where the previous chosen solution crossed its end; chosen: the feasible front point with the least section time plus the next section's QSS target time from its exit speed (the last section: the fastest), passing over a point from whose end the next section's baseline is not feasible (the best 8 tried, then the section's baseline, then the best regardless)";

impl LapReport {
    /// The report of a finished lap, its baseline lap time and its one-run
    /// re-simulation.
    pub fn new(
        basis: &LapBasis,
        state: &LapState,
        baseline_lap_time_s: Option<f64>,
        resimulated: &SimResult,
        evaluations: u64,
        seed: u64,
    ) -> LapReport {
        let lap = state.time_s();
        let qss = basis.plan.qss_lap_time_s();
        let resim = resimulated.summary.section_time_s;
        LapReport {
            track: basis.circuit.name().to_string(),
            line: basis.reference.name().to_string(),
            vehicle: basis.vehicle.params.name.clone(),
            lap_length_m: basis.circuit.length_m(),
            lap_time_s: lap,
            baseline_lap_time_s,
            qss_lap_time_s: qss,
            resimulated_lap_time_s: resim,
            resimulation_difference_s: resim.map(|t| t - lap),
            gap_closed_percent: baseline_lap_time_s.map(|b| 100.0 * (b - lap) / (b - qss)),
            vs_qss_percent: 100.0 * (lap / qss - 1.0),
            feasible: resimulated.summary.feasible,
            violations: resimulated.summary.violations.clone(),
            evaluations,
            seed,
            chaining_rule: CHAINING_RULE.into(),
            sections: state
                .done
                .iter()
                .map(|c| SectionReport {
                    from_m: c.from_m,
                    to_m: c.to_m,
                    time_s: c.time_s,
                    exit_speed_kmh: c.exit_speed_kmh,
                    baseline_time_s: c.baseline_time_s,
                    baseline_exit_speed_kmh: c.baseline_exit_speed_kmh,
                    qss_time_s: c.qss_time_s,
                    qss_exit_speed_kmh: c.qss_exit_speed_kmh,
                    gain_s: c.baseline_time_s - c.time_s,
                    front_size: c.front.len(),
                    decision: c
                        .names
                        .iter()
                        .zip(&c.x)
                        .map(|(n, v)| (n.clone(), serde_json::json!(v)))
                        .collect(),
                })
                .collect(),
        }
    }
}

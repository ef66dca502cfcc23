//! Any section of any circuit, optimised with the paper's objectives
//! (Maniowski 2015, §3.1) and its constraints, for any car.
//!
//! **Decision variables.** The paper's variables — breakpoint times of
//! piecewise-linear steering and pedal profiles — fit one corner driven from
//! one start; on another section, another car or another entry speed they
//! mean nothing. Here the candidate tells the closed-loop driver
//! ([`apex_sim::closed_loop`]) what to do, so every candidate drives the real
//! section with the real car:
//!
//! - `offset_at_Dm` — the line moved sideways at knots every about
//!   `knot_spacing_m` along it (D: the knot's distance along the line from A;
//!   the last knot is at C), positive to the left, within the road less the
//!   car's half width and `edge_clearance_m`; a natural cubic spline through
//!   the car's own offset at A, the knots and the lap's line from
//!   [`apex_sim::lap::BLEND_PAST_C_M`] past C;
//! - `lateral_use`, `traction_use`, `braking_use` — the shares of the car's
//!   envelope its target speed asks for (the QSS speed profile on the moved
//!   line): how late it brakes, how fast it corners, how early it drives out;
//! - `upshift_rpm` — the engine speed of its upshifts (a driver holds a gear
//!   to the limiter rather than shift just before braking);
//! - optionally vehicle parameters by dotted path, as for the corner.
//!
//! The baseline is the lap driver's own run of the section from the same
//! start (offsets 0, its own shares and upshift speed), so it scores (1, 1).
//!
//! **Objectives**: `w1 = t_AC / t_AC,base`, `w2 = v_C,base / v_C`. **Constraints**:
//! c1 the bounds; c2 on the road all the way (the section's limits at B and
//! C are the road's); c3 no locked wheel; c5 no spin; C reached; and the
//! **run-out**: from the state in which the run crossed C, the lap driver's
//! own run of the next `run_out_m` of the lap (its line blending back from
//! where the car is) keeps to the same constraints. A section scored to C
//! alone rewards exits at the road's edge with the car still moving
//! outwards, which no next section can be driven from.
//!
//! A section starts either on the line at the lap driver's target speed (the
//! first section of a lap, or a section on its own) or exactly where the
//! previous section of a chain ended (`start`: the whole vehicle and driver
//! state).

use apex_opt::{Evaluation, Problem, ProblemSpec, Variable};
use apex_sim::circuit::{Circuit, CircuitSettings, ReferenceLine, SectionSpec};
use apex_sim::closed_loop::ClosedLoopFile;
use apex_sim::envelope::{self, Envelope};
use apex_sim::lap::{
    car_half_width_m, ChainState, Crew, LapPlan, SectionChoice, SectionRun, SectionSetup,
};
use apex_sim::{SimConfig, Vehicle, VehicleParams, Violation};
use serde::{Deserialize, Serialize};

use crate::freed::FreedParameters;
use crate::scoring::paper_score;

/// The registry name.
pub const NAME: &str = "section";

/// Largest text of a data file or circuit given in the options [bytes].
pub const MAX_FILE_BYTES: usize = 2 * 1024 * 1024;
/// Most knots a section may have.
pub const MAX_KNOTS: usize = 64;

/// Options of a section job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SectionOptions {
    /// A shipped circuit by name: `BrandsHatch`, `Oschersleben`, `Norisring` …
    pub track: Option<String>,
    /// … or a circuit file's text (racetrack-database CSV), with the name it
    /// goes by (its file name, for messages and figures).
    pub track_csv: Option<String>,
    pub track_name: Option<String>,
    /// The reference line: `raceline` (the shipped circuit's, or `line_csv`) or `centre`.
    pub line: String,
    /// A line's text: `# x_m,y_m` points or `# s_m,n_m` offsets, and its name.
    pub line_csv: Option<String>,
    pub line_name: Option<String>,
    /// The window on the lap [m] (it may wrap past the start line).
    pub from_m: f64,
    pub to_m: f64,
    /// Distance between the line's knots along it [m], [10, 200].
    pub knot_spacing_m: f64,
    /// Range of the three envelope shares, within [0.5, 1.2].
    pub use_range: [f64; 2],
    /// The moved line may bring a tyre this close to an edge [m], [0, 3].
    pub edge_clearance_m: f64,
    /// Upshift engine speeds allowed: redline − this … redline + 100 rpm [rpm], [0, 3000].
    pub upshift_range_rpm: f64,
    /// Length of the run-out past C the lap driver must be able to drive from
    /// a run's end [m], [0, 200]; 0 scores to C alone. Default 40 m (a
    /// judgement: the candidate's line rejoins the lap's line 40 m past C,
    /// `apex_sim::lap::BLEND_PAST_C_M`, and the exits seen to fail left the
    /// road 11–13 m past C).
    pub run_out_m: f64,
    /// Vehicle parameters freed as variables (dotted paths), each ± `bound_fraction`.
    pub vehicle_parameters: Vec<String>,
    pub bound_fraction: f64,
    /// Replacement data files (TOML text); `None`: the built-in ones.
    pub vehicle_toml: Option<String>,
    pub driver_toml: Option<String>,
    pub circuit_settings_toml: Option<String>,
    /// Road friction in place of the settings', (0.05, 3].
    pub road_friction: Option<f64>,
    /// Where the section starts: where the previous section of a chain ended.
    pub start: Option<ChainState>,
    /// The car's envelope, if measured already (checked against the car and road).
    pub envelope: Option<Envelope>,
    /// Integrator step [s].
    pub dt_s: f64,
}

impl Default for SectionOptions {
    fn default() -> Self {
        SectionOptions {
            track: None,
            track_csv: None,
            track_name: None,
            line: "raceline".into(),
            line_csv: None,
            line_name: None,
            from_m: 0.0,
            to_m: 0.0,
            knot_spacing_m: 30.0,
            use_range: [0.85, 1.05],
            edge_clearance_m: 0.15,
            upshift_range_rpm: 1200.0,
            run_out_m: 40.0,
            vehicle_parameters: Vec::new(),
            bound_fraction: 0.3,
            vehicle_toml: None,
            driver_toml: None,
            circuit_settings_toml: None,
            road_friction: None,
            start: None,
            envelope: None,
            dt_s: apex_sim::sim::DEFAULT_DT_S,
        }
    }
}

fn in_range(name: &str, x: f64, lo: f64, hi: f64) -> Result<(), String> {
    if x.is_finite() && x >= lo && x <= hi {
        Ok(())
    } else {
        Err(format!("{name} must lie in [{lo}, {hi}], got {x}"))
    }
}

impl SectionOptions {
    /// Checks every option against its range without building anything.
    pub fn validate(&self) -> Result<(), String> {
        match (&self.track, &self.track_csv) {
            (Some(name), None) => {
                if apex_sim::defaults::circuit(name).is_none() {
                    let known: Vec<&str> =
                        apex_sim::defaults::CIRCUITS.iter().map(|c| c.0).collect();
                    return Err(format!(
                        "track: no shipped circuit `{name}` (known: {})",
                        known.join(", ")
                    ));
                }
            }
            (None, Some(_)) => {}
            _ => return Err("give exactly one of track (a shipped circuit) and track_csv".into()),
        }
        if !matches!(self.line.as_str(), "raceline" | "centre") {
            return Err(format!(
                "line must be `raceline` or `centre`, got `{}`",
                self.line
            ));
        }
        if self.line == "raceline" && self.track.is_none() && self.line_csv.is_none() {
            return Err("line `raceline` on a track_csv needs line_csv".into());
        }
        for (field, text) in [
            ("track_csv", &self.track_csv),
            ("line_csv", &self.line_csv),
            ("track_name", &self.track_name),
            ("line_name", &self.line_name),
            ("vehicle_toml", &self.vehicle_toml),
            ("driver_toml", &self.driver_toml),
            ("circuit_settings_toml", &self.circuit_settings_toml),
        ] {
            if text.as_ref().is_some_and(|t| t.len() > MAX_FILE_BYTES) {
                return Err(format!("{field} is longer than {MAX_FILE_BYTES} bytes"));
            }
        }
        in_range(
            "from_m",
            self.from_m,
            0.0,
            crate::corner::MAX_TRACK_LENGTH_M * 10.0,
        )?;
        in_range(
            "to_m",
            self.to_m,
            0.0,
            crate::corner::MAX_TRACK_LENGTH_M * 20.0,
        )?;
        in_range("knot_spacing_m", self.knot_spacing_m, 10.0, 200.0)?;
        in_range("use_range[0]", self.use_range[0], 0.5, 1.2)?;
        in_range("use_range[1]", self.use_range[1], self.use_range[0], 1.2)?;
        in_range("edge_clearance_m", self.edge_clearance_m, 0.0, 3.0)?;
        in_range("upshift_range_rpm", self.upshift_range_rpm, 0.0, 3000.0)?;
        in_range("run_out_m", self.run_out_m, 0.0, 200.0)?;
        in_range("bound_fraction", self.bound_fraction, 1e-6, 0.99)?;
        if self.vehicle_parameters.len() > crate::corner::MAX_FREED_PARAMETERS {
            return Err(format!(
                "at most {} vehicle_parameters",
                crate::corner::MAX_FREED_PARAMETERS
            ));
        }
        if let Some(mu) = self.road_friction {
            in_range("road_friction", mu, 0.05, 3.0)?;
        }
        let max_dt = apex_sim::sim::MAX_DT_S;
        in_range("dt_s", self.dt_s, crate::corner::MIN_DT_S, max_dt)?;
        if let Some(s) = &self.start {
            if s.run.dt_s != self.dt_s {
                return Err(format!(
                    "start was integrated with dt = {} s, not dt_s = {} s",
                    s.run.dt_s, self.dt_s
                ));
            }
        }
        Ok(())
    }

    /// The circuit file's text.
    fn circuit_text(&self) -> (&str, String) {
        match (&self.track, &self.track_csv) {
            (Some(name), _) => (
                apex_sim::defaults::circuit(name).map_or("", |c| c.0),
                format!("{name}.csv"),
            ),
            (None, Some(text)) => (
                text.as_str(),
                self.track_name
                    .clone()
                    .map_or("track_csv".into(), |n| format!("{n}.csv")),
            ),
            (None, None) => ("", "track".into()),
        }
    }

    /// The most integrator steps one evaluation can take, from the window's
    /// length (a lap at most: the circuit's polygon length) and the section
    /// time cap, and of its run-out past C, without fitting anything.
    pub fn max_steps(&self) -> Result<u64, String> {
        self.validate()?;
        let (text, name) = self.circuit_text();
        let mut pts: Vec<(f64, f64)> = Vec::new();
        for line in text.lines() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let mut f = line.split(',').map(|v| v.trim().parse::<f64>());
            if let (Some(Ok(x)), Some(Ok(y))) = (f.next(), f.next()) {
                pts.push((x, y));
            }
            if pts.len() > apex_sim::circuit::MAX_POINTS {
                return Err(format!(
                    "{name}: more than {} points",
                    apex_sim::circuit::MAX_POINTS
                ));
            }
        }
        let lap: f64 = pts
            .iter()
            .zip(pts.iter().cycle().skip(1))
            .map(|(a, b)| ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt())
            .sum();
        if !(lap.is_finite() && lap > 0.0 && lap <= 2.0 * crate::corner::MAX_TRACK_LENGTH_M) {
            return Err(format!(
                "{name}: the circuit must be up to {} m round",
                2.0 * crate::corner::MAX_TRACK_LENGTH_M
            ));
        }
        let length = if self.to_m > self.from_m {
            self.to_m - self.from_m
        } else {
            self.to_m + lap - self.from_m
        }
        .min(lap);
        let settings = self.settings()?;
        // A run's steps are at most its section's time cap over the step; the
        // run-out past C is a section run of its own.
        let steps = |length_m: f64| {
            let cap_s = (length_m / settings.sections.min_average_speed_ms + 10.0).min(3600.0);
            (cap_s / self.dt_s).ceil() as u64 + 1
        };
        let run_out = if self.run_out_m > 0.0 {
            steps(self.run_out_m)
        } else {
            0
        };
        Ok(steps(length) + run_out)
    }

    fn settings(&self) -> Result<CircuitSettings, String> {
        match &self.circuit_settings_toml {
            Some(t) => {
                CircuitSettings::from_toml("circuit_settings_toml", t).map_err(|e| e.to_string())
            }
            None => Ok(CircuitSettings::builtin()),
        }
    }
}

/// Everything a lap of a circuit needs, built from section (or lap) options:
/// the circuit, its line, the car, the driver, the envelope and the plan.
#[derive(Debug, Clone)]
pub struct LapBasis {
    pub circuit: Circuit,
    pub reference: ReferenceLine,
    pub vehicle: Vehicle,
    pub driver: ClosedLoopFile,
    pub envelope: Envelope,
    pub plan: LapPlan,
}

impl LapBasis {
    /// Reads and builds (measuring the envelope unless the options carry it).
    pub fn new(o: &SectionOptions) -> Result<LapBasis, String> {
        o.validate()?;
        let (text, name) = o.circuit_text();
        let mut circuit =
            Circuit::from_csv_with(&name, text, o.settings()?).map_err(|e| e.to_string())?;
        if let Some(mu) = o.road_friction {
            let mut env = circuit.environment().clone();
            env.road_friction = mu;
            circuit = circuit
                .with_environment("road_friction", env)
                .map_err(|e| e.to_string())?;
        }
        let reference = match (o.line.as_str(), &o.line_csv, &o.track) {
            ("centre", _, _) => ReferenceLine::Centre,
            (_, Some(text), _) => {
                let offsets = text
                    .lines()
                    .find(|l| !l.trim().is_empty())
                    .is_some_and(|l| l.contains("s_m"));
                let name = o
                    .line_name
                    .clone()
                    .map_or("line_csv".into(), |n| format!("{n}.csv"));
                if offsets {
                    ReferenceLine::from_offsets_csv(&circuit, &name, text)
                } else {
                    ReferenceLine::from_raceline_csv(&circuit, &name, text)
                }
                .map_err(|e| e.to_string())?
            }
            (_, None, Some(track)) => {
                let raceline = apex_sim::defaults::circuit(track).map_or("", |c| c.1);
                ReferenceLine::from_raceline_csv(
                    &circuit,
                    &format!("{track}_raceline.csv"),
                    raceline,
                )
                .map_err(|e| e.to_string())?
            }
            _ => return Err("line: no racing line for this track".into()),
        };
        let vehicle = Vehicle::new(
            VehicleParams::from_toml(
                "vehicle_toml",
                o.vehicle_toml
                    .as_deref()
                    .unwrap_or(apex_sim::defaults::VEHICLE_TOML),
            )
            .map_err(|e| e.to_string())?,
        );
        let driver = ClosedLoopFile::from_toml(
            "driver_toml",
            o.driver_toml
                .as_deref()
                .unwrap_or(apex_sim::defaults::CLOSED_LOOP_DRIVER_TOML),
        )
        .map_err(|e| e.to_string())?;
        let fingerprint = envelope::fingerprint(&vehicle, circuit.environment());
        let envelope = match &o.envelope {
            Some(e) => {
                if e.fingerprint != fingerprint
                    || e.method_version != envelope::METHOD_VERSION
                    || !e.is_usable()
                {
                    return Err(
                        "envelope: not the envelope of this car on this road (measure it again)"
                            .into(),
                    );
                }
                e.clone()
            }
            None => {
                Envelope::measure(&vehicle, circuit.environment()).map_err(|e| e.to_string())?
            }
        };
        let plan = LapPlan::new(&circuit, &reference, &vehicle, &envelope, &driver)
            .map_err(|e| e.to_string())?;
        Ok(LapBasis {
            circuit,
            reference,
            vehicle,
            driver,
            envelope,
            plan,
        })
    }
}

pub use crate::corner::VariableInfo;

/// The section problem, ready to evaluate.
#[derive(Debug, Clone)]
pub struct SectionProblem {
    options: SectionOptions,
    basis: LapBasis,
    setup: SectionSetup,
    freed: FreedParameters,
    spec: ProblemSpec,
    baseline_x: Vec<f64>,
    baseline: SectionRun,
    /// The baseline's run-out's violations.
    baseline_run_out: Vec<Violation>,
    /// The run-out past C (`None` when `run_out_m` is 0).
    run_out: Option<SectionSetup>,
    config: SimConfig,
}

/// Decision-vector layout: knots, then the three shares, the upshift speed,
/// the freed vehicle parameters.
const SHARES: usize = 3;

impl SectionProblem {
    /// Builds the problem: checks the options, builds the lap, runs the baseline.
    pub fn new(options: SectionOptions) -> Result<SectionProblem, String> {
        let basis = LapBasis::new(&options)?;
        Self::with_basis(options, basis)
    }

    /// Builds on a lap already built from the same circuit, line, car, driver
    /// and road (a lap's sections share one).
    pub fn with_basis(options: SectionOptions, basis: LapBasis) -> Result<SectionProblem, String> {
        options.validate()?;
        let spec_window = SectionSpec {
            from_m: options.from_m,
            to_m: options.to_m,
            point_b_m: None,
        };
        let setup = SectionSetup::new(&basis.plan, &spec_window, options.knot_spacing_m)
            .map_err(|e| e.to_string())?;
        if setup.knots_m.len() > MAX_KNOTS {
            return Err(format!(
                "{} knots: at most {MAX_KNOTS} (a longer knot_spacing_m or a shorter section)",
                setup.knots_m.len()
            ));
        }
        let config = SimConfig {
            dt_s: options.dt_s,
            record_interval_s: None,
            enforce_track: true,
        };
        let driver = &basis.driver;
        let base_choice = setup.baseline_choice(driver);
        let baseline = setup.drive(
            &base_choice,
            options.start.as_ref(),
            &basis.plan.target,
            &Crew {
                vehicle: &basis.vehicle,
                envelope: &basis.envelope,
                driver,
                config: &config,
            },
        )?;
        if baseline.time_s.is_none() {
            return Err(format!(
                "the closed-loop driver's baseline does not reach C: {:?}",
                baseline.result.summary.violations
            ));
        }
        // Variables: the knots' offsets within the road, the shares, the upshift speed.
        let keep = car_half_width_m(&basis.vehicle) + options.edge_clearance_m;
        let mut variables = Vec::new();
        let mut baseline_x = Vec::new();
        for &d in &setup.knots_m {
            let p = setup.line.points[setup
                .line
                .points
                .partition_point(|q| q.distance_m < d)
                .min(setup.line.points.len() - 1)];
            let (wl, wr) = setup.track.widths_at(p.s_m);
            // Room to either side of the line at the knot, measured across the road.
            let left = (wl - p.n_m - keep).max(0.0);
            let right = (wr + p.n_m - keep).max(0.0);
            variables.push(Variable::real(format!("offset_at_{d:.0}m"), -right, left));
            baseline_x.push(0.0);
        }
        let [lo, hi] = options.use_range;
        for (name, v) in [
            ("lateral_use", base_choice.lateral_use),
            ("traction_use", base_choice.traction_use),
            ("braking_use", base_choice.braking_use),
        ] {
            variables.push(Variable::real(name, lo.min(v), hi.max(v)));
            baseline_x.push(v);
        }
        let redline = basis.vehicle.params.powertrain.redline_rpm;
        let up = driver.gears.upshift_rpm;
        variables.push(Variable::real(
            "upshift_rpm",
            (redline - options.upshift_range_rpm).min(up),
            (redline + 100.0).max(up),
        ));
        baseline_x.push(up);
        let (freed, freed_variables, freed_baseline) = FreedParameters::new(
            &basis.vehicle.params,
            &options.vehicle_parameters,
            options.bound_fraction,
        )?;
        variables.extend(freed_variables);
        baseline_x.extend(freed_baseline);
        let spec = ProblemSpec::new(variables, vec!["w1".into(), "w2".into()])
            .with_metrics(vec!["section_time_s".into(), "exit_speed_kmh".into()]);
        spec.validate().map_err(|e| e.to_string())?;
        let run_out = run_out_setup(&basis, &setup, &options)?;
        let mut problem = SectionProblem {
            options,
            basis,
            setup,
            freed,
            spec,
            baseline_x,
            baseline,
            baseline_run_out: Vec::new(),
            run_out,
            config,
        };
        problem.baseline_run_out = problem.run_out_of(&problem.basis.vehicle, &problem.baseline)?;
        Ok(problem)
    }

    pub fn options(&self) -> &SectionOptions {
        &self.options
    }

    pub fn basis(&self) -> &LapBasis {
        &self.basis
    }

    pub fn setup(&self) -> &SectionSetup {
        &self.setup
    }

    /// The baseline run (the lap driver's own choice from the same start).
    pub fn baseline(&self) -> &SectionRun {
        &self.baseline
    }

    pub fn baseline_x(&self) -> &[f64] {
        &self.baseline_x
    }

    /// The baseline's section time [s] and exit speed [km/h].
    pub fn baseline_time_and_speed(&self) -> (f64, f64) {
        (
            self.baseline.time_s.unwrap_or(f64::NAN),
            self.baseline
                .result
                .summary
                .exit_speed_kmh
                .unwrap_or(f64::NAN),
        )
    }

    /// The choice, driver and car a decision vector stands for.
    pub fn decode(&self, x: &[f64]) -> Result<(SectionChoice, ClosedLoopFile, Vehicle), String> {
        self.spec.check(x).map_err(|e| e.to_string())?;
        let k = self.setup.knots_m.len();
        let choice = SectionChoice {
            offsets_m: x[..k].to_vec(),
            lateral_use: x[k],
            traction_use: x[k + 1],
            braking_use: x[k + 2],
        };
        let mut driver = self.basis.driver.clone();
        driver.gears.upshift_rpm = x[k + SHARES];
        let vehicle = if self.freed.is_empty() {
            self.basis.vehicle.clone()
        } else {
            Vehicle::new(self.freed.vehicle(&x[k + SHARES + 1..])?)
        };
        Ok((choice, driver, vehicle))
    }

    /// Drives the section with a decision vector (a trace every `record_s`).
    pub fn run(&self, x: &[f64], record_s: Option<f64>) -> Result<SectionRun, String> {
        let (choice, driver, vehicle) = self.decode(x)?;
        self.drive_decoded(&choice, &driver, &vehicle, record_s)
    }

    fn drive_decoded(
        &self,
        choice: &SectionChoice,
        driver: &ClosedLoopFile,
        vehicle: &Vehicle,
        record_s: Option<f64>,
    ) -> Result<SectionRun, String> {
        let config = SimConfig {
            record_interval_s: record_s,
            ..self.config
        };
        self.setup.drive(
            choice,
            self.options.start.as_ref(),
            &self.basis.plan.target,
            &Crew {
                vehicle,
                envelope: &self.basis.envelope,
                driver,
                config: &config,
            },
        )
    }

    /// The lap driver's own run of `setup` (another window of this lap) from
    /// `start` with `vehicle`: a next section's baseline, or a run-out.
    fn lap_driver_run(
        &self,
        setup: &SectionSetup,
        start: &ChainState,
        vehicle: &Vehicle,
    ) -> Result<SectionRun, String> {
        let basis = &self.basis;
        setup.drive(
            &setup.baseline_choice(&basis.driver),
            Some(start),
            &basis.plan.target,
            &Crew {
                vehicle,
                envelope: &basis.envelope,
                driver: &basis.driver,
                config: &self.config,
            },
        )
    }

    /// Whether the lap driver's own run of `next` (another section of this
    /// lap) from `start` reaches its C feasibly: the baseline `next`'s search
    /// would be seeded with (the chaining rule, `lap.rs`).
    pub fn baseline_is_feasible_on(
        &self,
        next: &SectionSetup,
        start: &ChainState,
    ) -> Result<bool, String> {
        let run = self.lap_driver_run(next, start, &self.basis.vehicle)?;
        Ok(run.time_s.is_some() && constraints_of(&run.result.summary.violations).is_feasible())
    }

    /// The violations of the run-out past C from where `run` crossed C
    /// (none when the run did not reach C: it is infeasible already, or when
    /// the problem has no run-out), with the candidate's `vehicle`.
    fn run_out_of(&self, vehicle: &Vehicle, run: &SectionRun) -> Result<Vec<Violation>, String> {
        let (Some(setup), Some(end)) = (&self.run_out, &run.end) else {
            return Ok(Vec::new());
        };
        Ok(self
            .lap_driver_run(setup, end, vehicle)?
            .result
            .summary
            .violations)
    }

    /// The baseline's evaluation (its run and its run-out).
    pub fn baseline_evaluation(&self) -> Evaluation {
        self.score(&self.baseline, &self.baseline_run_out)
    }

    /// The evaluation of a run and its run-out's violations.
    pub fn score(&self, run: &SectionRun, run_out: &[Violation]) -> Evaluation {
        let (base_t, base_v) = self.baseline_time_and_speed();
        let s = &run.result.summary;
        // A run that stopped is timed from crossing A too: the time from crossing A
        // to the run's start is the same for every run from this start.
        let lead = self.baseline.time_s.unwrap_or(0.0)
            - self.baseline.result.summary.section_time_s.unwrap_or(0.0);
        let t = run.time_s.unwrap_or(s.time_or_stop_s() + lead);
        paper_score(
            t,
            s.speed_or_stop_kmh(),
            base_t,
            base_v,
            &s.violations,
            run_out_extra(run_out),
        )
    }

    /// The variable table.
    pub fn variable_table(&self) -> Vec<VariableInfo> {
        self.spec
            .variables
            .iter()
            .zip(&self.baseline_x)
            .map(|(v, &b)| {
                let (lower, upper) = v.range();
                let name = v.name().to_string();
                let unit = if name.ends_with("_m") || name.starts_with("offset_at_") {
                    "m"
                } else if name == "upshift_rpm" {
                    "rpm"
                } else {
                    "-"
                };
                VariableInfo {
                    kind: "continuous",
                    unit,
                    name,
                    baseline: b,
                    lower,
                    upper,
                }
            })
            .collect()
    }
}

/// The run-out past C of a section: the next `run_out_m` of the lap from its
/// C (wrapping past the start line).
fn run_out_setup(
    basis: &LapBasis,
    setup: &SectionSetup,
    options: &SectionOptions,
) -> Result<Option<SectionSetup>, String> {
    if options.run_out_m <= 0.0 {
        return Ok(None);
    }
    let l = basis.circuit.length_m();
    if options.run_out_m > l - 10.0 {
        return Err(format!(
            "run_out_m: {} m leaves less than 10 m of the {l:.1}-m lap",
            options.run_out_m
        ));
    }
    let window = setup
        .track
        .circuit()
        .expect("a circuit section knows its window");
    let c = (window.from_m + setup.track.point_c_m()).rem_euclid(l);
    let from = if c < l { c } else { 0.0 };
    let to = from + options.run_out_m;
    let spec = SectionSpec {
        from_m: from,
        to_m: if to > l { to - l } else { to },
        point_b_m: None,
    };
    SectionSetup::new(&basis.plan, &spec, options.knot_spacing_m)
        .map(Some)
        .map_err(|e| format!("run_out_m: {e}"))
}

/// The paper score's constraint part of `violations` alone (objectives 1, 1).
fn constraints_of(violations: &[Violation]) -> Evaluation {
    paper_score(1.0, 1.0, 1.0, 1.0, violations, (0.0, Vec::new()))
}

/// A run-out's violations as the paper score's extra constraint: their sum,
/// and their reasons marked as the run-out's.
fn run_out_extra(run_out: &[Violation]) -> (f64, Vec<String>) {
    if run_out.is_empty() {
        return (0.0, Vec::new());
    }
    let own = constraints_of(run_out);
    if own.violation > 0.0 {
        let why = own.failure.unwrap_or_default();
        (own.violation, vec![format!("run-out past C: {why}")])
    } else {
        (0.0, Vec::new())
    }
}

impl Problem for SectionProblem {
    fn name(&self) -> &str {
        NAME
    }

    fn spec(&self) -> &ProblemSpec {
        &self.spec
    }

    fn evaluate(&self, x: &[f64]) -> Evaluation {
        let scored = self.decode(x).and_then(|(choice, driver, vehicle)| {
            let run = self.drive_decoded(&choice, &driver, &vehicle, None)?;
            Ok((self.run_out_of(&vehicle, &run)?, run))
        });
        match scored {
            Ok((run_out, r)) => self.score(&r, &run_out),
            Err(reason) => Evaluation::failed(reason),
        }
    }

    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![1.1, 1.1])
    }

    /// w1: the run's time at most the section's time cap plus a step and a
    /// margin of 1 s, over the baseline's; w2 at most v_base / 1 km/h.
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        let (base_t, base_v) = self.baseline_time_and_speed();
        let cap = self.setup.track.time_cap_s();
        Some(vec![
            (0.0, (cap + self.options.dt_s + 1.0) / base_t),
            (0.0, base_v),
        ])
    }
}

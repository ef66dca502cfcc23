//! The paper's optimisation problem (Maniowski 2015, §3.1): driver actions and
//! the start line through the right-hand opening corner.
//!
//! Decision vector `d = [δ Ay]`: the 19 parameters of the piecewise-linear
//! δh, δb, δa profiles and the corner gear ([`apex_sim::DECISION_NAMES`]),
//! then the lateral start position `Ay`; optionally followed by freed vehicle
//! parameters (the paper's conclusion: combined optimisation of driver actions,
//! trajectory and chassis).
//!
//! Objectives, both minimised and normalised so that the baseline scores (1, 1):
//! `w1 = tAC / tAC_base`, `w2 = vC_base / vC`. The raw section time [s] and exit
//! speed [km/h] are kept beside them as metrics.
//!
//! Constraints, summed into one violation:
//! - c1 — each variable within ±30 % of its baseline (an absolute range where
//!   the baseline is 0): the variable bounds themselves;
//! - c2 — the CG within ±1.5 m of the centre line at B and at C [m beyond], and
//!   the whole path inside the track, curbs being walls [m beyond the edge];
//! - c3 — no locked wheel [s locked];
//! - c4 — brake/throttle overlap is allowed: no constraint;
//! - c5 — no spin [degrees beyond the threshold, + 1];
//! - reaching C within the time cap [share of the section not covered].

use apex_opt::{Evaluation, Problem, ProblemSpec, Variable};

use crate::freed::FreedParameters;
use apex_sim::{Scenario, SimConfig, SimResult, Summary, DECISION_NAMES};
use serde::{Deserialize, Serialize};

/// The registry name.
pub const NAME: &str = "corner";

/// Index of the corner gear and of Ay in the decision vector.
const GEAR_INDEX: usize = 18;
const AY_INDEX: usize = 19;
/// Indices of pedal levels, which must stay within [0, 1].
const PEDAL_INDICES: [usize; 3] = [9, 11, 15];

/// Smallest integrator step a corner job may ask for [s]: 1 ms, a tenth of
/// the default. A smaller one buys no accuracy the paper needs (halving the
/// default step moves the section time by 0.01 ms) and costs in proportion:
/// `dt_s = 1e-6` once took ~30 s of a coordinator's CPU for the baseline
/// alone. The largest is the simulator's stability limit,
/// [`apex_sim::sim::MAX_DT_S`].
pub const MIN_DT_S: f64 = 0.001;
/// Largest `deviation_limit_m` [m] (the road itself is 4.5 m wide).
pub const MAX_DEVIATION_LIMIT_M: f64 = 10.0;
/// Most vehicle parameters freed as variables.
pub const MAX_FREED_PARAMETERS: usize = 16;
/// Largest replacement data file (`vehicle_toml`, `track_toml`, `driver_toml`) [bytes].
pub const MAX_DATA_FILE_BYTES: usize = 256 * 1024;
/// Longest centre line of a replacement track [m]: it is sampled every
/// 0.1 m when built, so length is memory.
pub const MAX_TRACK_LENGTH_M: f64 = 10_000.0;
/// Most segments of a replacement track.
pub const MAX_TRACK_SEGMENTS: usize = 1_000;

/// Options of a corner job (all optional in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CornerOptions {
    /// c1: each driver variable within ± this fraction of its baseline value.
    pub bound_fraction: f64,
    /// Ay may lie in ± this many metres (its baseline is 0, so the range is absolute).
    /// 1.4 m keeps the tyres on the 4.5 m road at A.
    pub start_offset_range_m: f64,
    /// Lowest and highest gear allowed in the corner (the discrete variable).
    pub corner_gears: [i8; 2],
    /// c2: largest offset of the CG from the centre line at B and C [m].
    pub deviation_limit_m: f64,
    /// Vehicle parameters freed as extra decision variables, as dotted paths into
    /// the vehicle file (e.g. `brakes.front_bias`, `suspension.anti_roll_rear_n_per_m`);
    /// each within ± `bound_fraction` of its value in the file.
    pub vehicle_parameters: Vec<String>,
    /// Integrator step [s].
    pub dt_s: f64,
    /// Replacement data files (TOML text); `None` = the built-in ones.
    pub vehicle_toml: Option<String>,
    pub track_toml: Option<String>,
    pub driver_toml: Option<String>,
}

impl Default for CornerOptions {
    fn default() -> Self {
        CornerOptions {
            bound_fraction: 0.3,
            start_offset_range_m: 1.4,
            corner_gears: [1, 3],
            deviation_limit_m: 1.5,
            vehicle_parameters: Vec::new(),
            dt_s: apex_sim::sim::DEFAULT_DT_S,
            vehicle_toml: None,
            track_toml: None,
            driver_toml: None,
        }
    }
}

/// One row of a problem's variable table (`apex problem show corner|section`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariableInfo {
    pub name: String,
    pub unit: &'static str,
    pub baseline: f64,
    pub lower: f64,
    pub upper: f64,
    pub kind: &'static str,
}

/// The corner problem, ready to evaluate.
#[derive(Debug, Clone)]
pub struct CornerProblem {
    options: CornerOptions,
    scenario: Scenario,
    /// The vehicle parameters freed as variables.
    freed: FreedParameters,
    spec: ProblemSpec,
    baseline_x: Vec<f64>,
    baseline: Summary,
    config: SimConfig,
}

fn unit_of(name: &str) -> &'static str {
    if name.ends_with("_s") {
        "s"
    } else if name.ends_with("_deg") {
        "deg"
    } else if name.ends_with("_n_per_m") {
        "N/m"
    } else if name.ends_with("_m") {
        "m"
    } else if name == "corner_gear" {
        "gear"
    } else {
        "-"
    }
}

impl CornerOptions {
    /// Checks every option against its documented range
    /// (`docs/corner-problem.md`) without building anything: no data file is
    /// built and nothing is simulated, so this is cheap enough to run before
    /// a job's cost is known. The data files' own fields are checked when
    /// the problem is built.
    pub fn validate(&self) -> Result<(), String> {
        let o = self;
        if !(o.bound_fraction.is_finite() && o.bound_fraction > 0.0 && o.bound_fraction < 1.0) {
            return Err(format!(
                "bound_fraction must lie in (0, 1), got {}",
                o.bound_fraction
            ));
        }
        if !(o.start_offset_range_m.is_finite()
            && o.start_offset_range_m >= 0.0
            && o.start_offset_range_m <= 10.0)
        {
            return Err(format!(
                "start_offset_range_m must lie in [0, 10] m, got {}",
                o.start_offset_range_m
            ));
        }
        if !(o.deviation_limit_m.is_finite()
            && o.deviation_limit_m > 0.0
            && o.deviation_limit_m <= MAX_DEVIATION_LIMIT_M)
        {
            return Err(format!(
                "deviation_limit_m must lie in (0, {MAX_DEVIATION_LIMIT_M}] m, got {}",
                o.deviation_limit_m
            ));
        }
        let max_dt = apex_sim::sim::MAX_DT_S;
        if !(o.dt_s.is_finite() && (MIN_DT_S..=max_dt).contains(&o.dt_s)) {
            return Err(format!(
                "dt_s must lie in [{MIN_DT_S}, {max_dt}] s, got {}",
                o.dt_s
            ));
        }
        let [g_lo, g_hi] = o.corner_gears;
        if !(1 <= g_lo && g_lo <= g_hi && g_hi <= 10) {
            return Err(format!(
                "corner_gears must satisfy 1 ≤ low ≤ high ≤ 10, got [{g_lo}, {g_hi}]"
            ));
        }
        if o.vehicle_parameters.len() > MAX_FREED_PARAMETERS {
            return Err(format!(
                "vehicle_parameters may free at most {MAX_FREED_PARAMETERS} parameters, got {}",
                o.vehicle_parameters.len()
            ));
        }
        for (i, path) in o.vehicle_parameters.iter().enumerate() {
            if path.is_empty() || path.len() > 100 {
                return Err(format!(
                    "vehicle_parameters[{i}] must be a dotted path of 1 to 100 bytes"
                ));
            }
            if o.vehicle_parameters[..i].contains(path) {
                return Err(format!("vehicle_parameters names `{path}` twice"));
            }
        }
        for (field, text) in [
            ("vehicle_toml", &o.vehicle_toml),
            ("track_toml", &o.track_toml),
            ("driver_toml", &o.driver_toml),
        ] {
            if text.as_ref().is_some_and(|t| t.len() > MAX_DATA_FILE_BYTES) {
                return Err(format!(
                    "{field} is longer than {MAX_DATA_FILE_BYTES} bytes"
                ));
            }
        }
        self.track_params().map(|_| ())
    }

    /// The track's parameters, parsed but not built; its size checked
    /// (a long centre line is a large table once built).
    fn track_params(&self) -> Result<apex_sim::track::TrackParams, String> {
        use apex_sim::track::Segment;
        let text = self
            .track_toml
            .as_deref()
            .unwrap_or(apex_sim::defaults::TRACK_TOML);
        let params: apex_sim::track::TrackParams =
            toml::from_str(text).map_err(|e| format!("track_toml: {e}"))?;
        if params.segments.len() > MAX_TRACK_SEGMENTS {
            return Err(format!(
                "track_toml: at most {MAX_TRACK_SEGMENTS} segments, got {}",
                params.segments.len()
            ));
        }
        let length: f64 = params
            .segments
            .iter()
            .map(|s| match s {
                Segment::Straight { length_m }
                | Segment::Arc { length_m, .. }
                | Segment::Clothoid { length_m, .. } => length_m.abs(),
            })
            .sum();
        if !(length.is_finite() && length <= MAX_TRACK_LENGTH_M) {
            return Err(format!(
                "track_toml: the centre line may be at most {MAX_TRACK_LENGTH_M} m long, got {length} m"
            ));
        }
        Ok(params)
    }

    /// The most integrator steps one evaluation can take: the track's time
    /// cap over the step (a run ends at C, or at the cap). What a corner
    /// job's cost is counted in (`crate::evaluation_cost`). Checks the
    /// options first ([`CornerOptions::validate`]).
    pub fn max_steps(&self) -> Result<u64, String> {
        self.validate()?;
        let cap = self.track_params()?.time_cap_s;
        if !(cap.is_finite() && cap > 0.0 && cap <= 600.0) {
            return Err(format!(
                "track_toml: time_cap_s must lie in (0, 600] s, got {cap}"
            ));
        }
        Ok((cap / self.dt_s).ceil() as u64 + 1)
    }
}

impl CornerProblem {
    /// Builds the problem: checks the options, parses the data, runs the
    /// baseline, sets the bounds.
    pub fn new(options: CornerOptions) -> Result<Self, String> {
        options.validate()?;
        let o = &options;
        let scenario = Scenario::from_named_toml(
            (
                "vehicle",
                o.vehicle_toml
                    .as_deref()
                    .unwrap_or(apex_sim::defaults::VEHICLE_TOML),
            ),
            (
                "track",
                o.track_toml
                    .as_deref()
                    .unwrap_or(apex_sim::defaults::TRACK_TOML),
            ),
            (
                "driver",
                o.driver_toml
                    .as_deref()
                    .unwrap_or(apex_sim::defaults::DRIVER_TOML),
            ),
        )
        .map_err(|e| e.to_string())?;
        let n_gears = scenario.vehicle.params.powertrain.overall_ratios.len() as i8;
        let [g_lo, g_hi] = o.corner_gears;
        if !(1 <= g_lo && g_lo <= g_hi && g_hi <= n_gears) {
            return Err(format!(
                "corner_gears must satisfy 1 ≤ low ≤ high ≤ {n_gears}, got [{g_lo}, {g_hi}]"
            ));
        }
        let config = SimConfig {
            dt_s: o.dt_s,
            record_interval_s: None,
            enforce_track: true,
        };
        let baseline = scenario.run(&config).map_err(|e| e.to_string())?.summary;
        if !baseline.feasible {
            return Err(format!(
                "the baseline itself is infeasible: {:?}",
                baseline.violations
            ));
        }
        let f = o.bound_fraction;
        let mut baseline_x = scenario.driver.decision();
        if !(g_lo..=g_hi).contains(&scenario.driver.plan.corner_gear) {
            return Err("the baseline's corner gear lies outside corner_gears".into());
        }
        let mut variables = Vec::new();
        for (i, (&name, &b)) in DECISION_NAMES.iter().zip(&baseline_x).enumerate() {
            let v = match i {
                GEAR_INDEX => Variable::integer(name, i64::from(g_lo), i64::from(g_hi)),
                AY_INDEX => Variable::real(name, -o.start_offset_range_m, o.start_offset_range_m),
                _ if b == 0.0 => Variable::real(name, -1.0, 1.0),
                _ => {
                    let (mut lo, mut hi) = ((1.0 - f) * b, (1.0 + f) * b);
                    if lo > hi {
                        std::mem::swap(&mut lo, &mut hi);
                    }
                    if PEDAL_INDICES.contains(&i) {
                        hi = hi.min(1.0);
                        lo = lo.max(0.0);
                    }
                    Variable::real(name, lo, hi)
                }
            };
            variables.push(v);
        }
        let (freed, freed_variables, freed_baseline) =
            FreedParameters::new(&scenario.vehicle.params, &o.vehicle_parameters, f)?;
        variables.extend(freed_variables);
        baseline_x.extend(freed_baseline);
        let spec = ProblemSpec::new(variables, vec!["w1".into(), "w2".into()])
            .with_metrics(vec!["section_time_s".into(), "exit_speed_kmh".into()]);
        spec.validate().map_err(|e| e.to_string())?;
        Ok(CornerProblem {
            options,
            scenario,
            freed,
            spec,
            baseline_x,
            baseline,
            config,
        })
    }

    /// The options it was built with.
    pub fn options(&self) -> &CornerOptions {
        &self.options
    }

    /// The baseline's summary (tAC_base, vC_base, …).
    pub fn baseline(&self) -> &Summary {
        &self.baseline
    }

    /// The baseline as a decision vector of this problem.
    pub fn baseline_x(&self) -> &[f64] {
        &self.baseline_x
    }

    /// The scenario (car, track, baseline driver).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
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
                let unit = unit_of(&name);
                VariableInfo {
                    kind: if matches!(v, Variable::Real { .. }) {
                        "continuous"
                    } else {
                        "discrete"
                    },
                    unit,
                    name,
                    baseline: b,
                    lower,
                    upper,
                }
            })
            .collect()
    }

    /// Simulates a decision vector of this problem, with a trace every `record_s`.
    pub fn simulate(&self, x: &[f64], record_s: Option<f64>) -> Result<SimResult, String> {
        self.spec.check(x).map_err(|e| e.to_string())?;
        let config = SimConfig {
            record_interval_s: record_s,
            ..self.config
        };
        let n = DECISION_NAMES.len();
        if x.len() == n {
            return self
                .scenario
                .run_decision(x, &config)
                .map_err(|e| e.to_string());
        }
        let params = self.freed.vehicle(&x[n..])?;
        let scenario = Scenario {
            vehicle: apex_sim::Vehicle::new(params),
            ..self.scenario.clone()
        };
        scenario
            .run_decision(&x[..n], &config)
            .map_err(|e| e.to_string())
    }

    /// The baseline's section time [s] and exit speed [km/h] (the baseline is feasible).
    pub fn baseline_time_and_speed(&self) -> (f64, f64) {
        (
            self.baseline.time_or_stop_s(),
            self.baseline.speed_or_stop_kmh(),
        )
    }

    /// The evaluation of a finished run: objectives, violation, metrics.
    ///
    /// A run that stopped before C (it is infeasible anyway) is scored with
    /// the time, speed and offset where it stopped, so that the optimiser's
    /// ranking of infeasible candidates is the same as it has always been.
    pub fn score(&self, s: &Summary) -> Evaluation {
        let (base_t, base_v) = self.baseline_time_and_speed();
        let limit = self.options.deviation_limit_m;
        let mut violation = 0.0;
        let mut reasons = Vec::new();
        let stop_n = s.stopped.as_ref().map_or(0.0, |p| p.n_m);
        let at_b = s.deviation_at_b_m.unwrap_or(stop_n);
        let at_c = s.deviation_at_c_m.unwrap_or(stop_n);
        for (point, n) in [("B", at_b), ("C", at_c)] {
            let excess = n.abs() - limit;
            if excess > 0.0 {
                violation += excess;
                reasons.push(format!(
                    "c2: {:.2} m off the centre line at {point} (limit {limit} m)",
                    n.abs()
                ));
            }
        }
        crate::scoring::paper_score(
            s.time_or_stop_s(),
            s.speed_or_stop_kmh(),
            base_t,
            base_v,
            &s.violations,
            (violation, reasons),
        )
    }
}

impl Problem for CornerProblem {
    fn name(&self) -> &str {
        NAME
    }

    fn spec(&self) -> &ProblemSpec {
        &self.spec
    }

    fn evaluate(&self, x: &[f64]) -> Evaluation {
        match self.simulate(x, None) {
            Ok(r) => self.score(&r.summary),
            Err(reason) => Evaluation::failed(reason),
        }
    }

    /// The baseline scores (1, 1); points that improve on it in both objectives
    /// add hypervolume against (1.1, 1.1).
    fn reference_point(&self) -> Option<Vec<f64>> {
        Some(vec![1.1, 1.1])
    }

    /// w1 = t / t_base with the run's time at most the track's time cap (plus
    /// the last step, with a margin of 1 s); w2 = v_base / max(v, 1 km/h), at
    /// most v_base / 1.
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        let cap = self.scenario.track.time_cap_s();
        let (base_t, base_v) = self.baseline_time_and_speed();
        Some(vec![(0.0, (cap + 1.0) / base_t), (0.0, base_v)])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baseline_scores_one_one_and_is_feasible() {
        let p = CornerProblem::new(CornerOptions::default()).unwrap();
        let e = p.evaluate(p.baseline_x());
        assert!(e.is_feasible(), "{:?}", e.failure);
        assert_eq!(e.objectives, vec![1.0, 1.0]);
        assert_eq!(Some(e.metrics[0]), p.baseline().section_time_s);
        assert_eq!(p.spec().n_variables(), 20);
        assert!(p.spec().contains(p.baseline_x()));
    }

    #[test]
    fn table_has_bounds_of_thirty_percent_and_a_discrete_gear() {
        let p = CornerProblem::new(CornerOptions::default()).unwrap();
        let t = p.variable_table();
        assert_eq!(t.len(), 20);
        let peak = t.iter().find(|v| v.name == "steer_peak_deg").unwrap();
        assert!(
            (peak.lower - 1.3 * peak.baseline).abs() < 1e-9
                && (peak.upper - 0.7 * peak.baseline).abs() < 1e-9
        );
        let gear = t.iter().find(|v| v.name == "corner_gear").unwrap();
        assert_eq!((gear.kind, gear.lower, gear.upper), ("discrete", 1.0, 3.0));
        let ay = t
            .iter()
            .find(|v| v.name == "start_lateral_offset_m")
            .unwrap();
        assert_eq!((ay.baseline, ay.lower, ay.upper), (0.0, -1.4, 1.4));
    }

    #[test]
    fn freed_vehicle_parameters_become_variables() {
        let opts = CornerOptions {
            vehicle_parameters: vec![
                "brakes.front_bias".into(),
                "suspension.anti_roll_rear_n_per_m".into(),
            ],
            ..CornerOptions::default()
        };
        let p = CornerProblem::new(opts).unwrap();
        assert_eq!(p.spec().n_variables(), 22);
        let e = p.evaluate(p.baseline_x());
        assert_eq!(e.objectives, vec![1.0, 1.0]);
        // A stiffer rear bar changes the run.
        let mut x = p.baseline_x().to_vec();
        x[21] *= 1.25;
        let e2 = p.evaluate(&x);
        assert_ne!(e2.metrics[0], e.metrics[0]);
        let bad = CornerOptions {
            vehicle_parameters: vec!["brakes.no_such".into()],
            ..CornerOptions::default()
        };
        assert!(CornerProblem::new(bad)
            .unwrap_err()
            .contains("brakes.no_such"));
    }

    #[test]
    fn leaving_the_road_is_infeasible_with_a_reason() {
        let p = CornerProblem::new(CornerOptions::default()).unwrap();
        let mut x = p.baseline_x().to_vec();
        x[4] *= 0.7; // much less steering: the car runs wide into the outer curb
        let e = p.evaluate(&x);
        assert!(!e.is_feasible());
        assert!(e.violation > 0.0);
        assert!(
            e.failure.as_deref().unwrap_or("").contains("c2"),
            "{:?}",
            e.failure
        );
    }

    #[test]
    fn out_of_bounds_vector_fails_cleanly() {
        let p = CornerProblem::new(CornerOptions::default()).unwrap();
        let e = p.evaluate(&[0.0; 3]);
        assert!(e.is_failed());
    }

    /// Issue 13: every numeric option has a documented range, checked
    /// before anything is built or simulated.
    #[test]
    fn options_out_of_their_range_are_refused_before_any_simulation() {
        let cases: Vec<(CornerOptions, &str)> = vec![
            (
                CornerOptions {
                    dt_s: 1e-6,
                    ..Default::default()
                },
                "dt_s",
            ),
            (
                CornerOptions {
                    dt_s: 0.02,
                    ..Default::default()
                },
                "dt_s",
            ),
            (
                CornerOptions {
                    dt_s: f64::NAN,
                    ..Default::default()
                },
                "dt_s",
            ),
            (
                CornerOptions {
                    deviation_limit_m: 1e9,
                    ..Default::default()
                },
                "deviation_limit_m",
            ),
            (
                CornerOptions {
                    corner_gears: [1, 99],
                    ..Default::default()
                },
                "corner_gears",
            ),
            (
                CornerOptions {
                    vehicle_parameters: vec!["brakes.front_bias".into(); 2],
                    ..Default::default()
                },
                "twice",
            ),
            (
                CornerOptions {
                    vehicle_parameters: (0..17).map(|i| format!("p{i}")).collect(),
                    ..Default::default()
                },
                "at most",
            ),
            (
                CornerOptions {
                    driver_toml: Some("#".repeat(MAX_DATA_FILE_BYTES + 1)),
                    ..Default::default()
                },
                "driver_toml",
            ),
        ];
        for (options, needle) in cases {
            let started = std::time::Instant::now();
            let e = options.validate().unwrap_err();
            assert!(e.contains(needle), "{needle}: {e}");
            let e = CornerProblem::new(options).unwrap_err();
            assert!(e.contains(needle), "{needle}: {e}");
            assert!(started.elapsed() < std::time::Duration::from_millis(500));
        }
        // A track 180 km longer (1.8 million table rows once built) is
        // refused by its length before it is built.
        let mut long = String::from(apex_sim::defaults::TRACK_TOML);
        for _ in 0..20 {
            long.push_str("\n[[segments]]\nkind = \"straight\"\nlength_m = 9000.0\n");
        }
        let o = CornerOptions {
            track_toml: Some(long),
            ..Default::default()
        };
        assert!(
            o.validate().unwrap_err().contains("at most"),
            "{:?}",
            o.validate()
        );
        // The cost unit: the built-in track's 15 s cap at the default step.
        assert_eq!(CornerOptions::default().max_steps().unwrap(), 1501);
        let fine = CornerOptions {
            dt_s: 0.001,
            ..Default::default()
        };
        assert_eq!(fine.max_steps().unwrap(), 15_001);
    }

    #[test]
    fn the_baseline_lies_inside_the_declared_objective_range() {
        let p = CornerProblem::new(CornerOptions::default()).unwrap();
        let bounds = p.objective_bounds().unwrap();
        assert_eq!(bounds.len(), 2);
        let e = p.evaluate(p.baseline_x());
        assert!(apex_opt::check_reported(&p, &e).is_ok());
        let mut x = p.baseline_x().to_vec();
        x[4] *= 0.7; // infeasible, still a result inside the range
        assert!(apex_opt::check_reported(&p, &p.evaluate(&x)).is_ok());
        // Vectors all over the domain (most of them infeasible: spins, walls,
        // time caps) still report inside the range.
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        for _ in 0..40 {
            let x: Vec<f64> = p
                .spec()
                .variables
                .iter()
                .map(|v| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                    let (lo, hi) = v.range();
                    let value = lo + u * (hi - lo);
                    if matches!(v, Variable::Integer { .. }) {
                        value.round()
                    } else {
                        value
                    }
                })
                .collect();
            let e = p.evaluate(&x);
            if let Err(why) = apex_opt::check_reported(&p, &e) {
                panic!("{x:?}: {why} ({e:?})");
            }
        }
        let forged = apex_opt::Evaluation::new(vec![-1e308, 1.0]).with_metrics(vec![8.0, 70.0]);
        assert!(apex_opt::check_reported(&p, &forged).is_err());
    }
}

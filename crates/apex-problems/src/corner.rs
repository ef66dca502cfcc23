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
use apex_sim::{
    Scenario, SimConfig, SimResult, Summary, VehicleParams, ViolationKind, DECISION_NAMES,
};
use serde::{Deserialize, Serialize};

/// The registry name.
pub const NAME: &str = "corner";

/// Index of the corner gear and of Ay in the decision vector.
const GEAR_INDEX: usize = 18;
const AY_INDEX: usize = 19;
/// Indices of pedal levels, which must stay within [0, 1].
const PEDAL_INDICES: [usize; 3] = [9, 11, 15];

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

/// One row of the variable table (`apex problem show corner`).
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
    /// The vehicle file as JSON, for setting freed parameters by path.
    vehicle_json: serde_json::Value,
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

/// Reads a number at a dotted path of a JSON value.
fn get_path<'a>(v: &'a serde_json::Value, path: &str) -> Option<&'a serde_json::Value> {
    path.split('.').try_fold(v, |node, key| node.get(key))
}

fn set_path(v: &mut serde_json::Value, path: &str, x: f64) -> bool {
    let mut node = v;
    for key in path.split('.') {
        match node.get_mut(key) {
            Some(n) => node = n,
            None => return false,
        }
    }
    match serde_json::Number::from_f64(x) {
        Some(n) => {
            *node = serde_json::Value::Number(n);
            true
        }
        None => false,
    }
}

impl CornerProblem {
    /// Builds the problem: parses the data, runs the baseline, sets the bounds.
    pub fn new(options: CornerOptions) -> Result<Self, String> {
        let o = &options;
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
        if !(o.deviation_limit_m.is_finite() && o.deviation_limit_m > 0.0) {
            return Err(format!(
                "deviation_limit_m must be positive, got {}",
                o.deviation_limit_m
            ));
        }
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
        let vehicle_json =
            serde_json::to_value(&scenario.vehicle.params).map_err(|e| e.to_string())?;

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
        for path in &o.vehicle_parameters {
            let b = get_path(&vehicle_json, path)
                .and_then(serde_json::Value::as_f64)
                .ok_or_else(|| {
                    format!("vehicle parameter `{path}` is not a number in the vehicle file")
                })?;
            if b == 0.0 {
                return Err(format!(
                    "vehicle parameter `{path}` is 0: give it a value to vary around"
                ));
            }
            let (lo, hi) = ((1.0 - f) * b, (1.0 + f) * b);
            let (lo, hi) = (lo.min(hi), lo.max(hi));
            // Check that both ends make a valid car before the optimiser tries them.
            for end in [lo, hi] {
                let mut v = vehicle_json.clone();
                set_path(&mut v, path, end);
                let p: VehicleParams = serde_json::from_value(v).map_err(|e| e.to_string())?;
                p.validate("vehicle")
                    .map_err(|e| format!("`{path}` = {end}: {e}"))?;
            }
            variables.push(Variable::real(format!("vehicle.{path}"), lo, hi));
            baseline_x.push(b);
        }
        let spec = ProblemSpec::new(variables, vec!["w1".into(), "w2".into()])
            .with_metrics(vec!["section_time_s".into(), "exit_speed_kmh".into()]);
        spec.validate().map_err(|e| e.to_string())?;
        Ok(CornerProblem {
            options,
            scenario,
            vehicle_json,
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
        let mut v = self.vehicle_json.clone();
        for (path, &value) in self.options.vehicle_parameters.iter().zip(&x[n..]) {
            if !set_path(&mut v, path, value) {
                return Err(format!("cannot set vehicle parameter `{path}` to {value}"));
            }
        }
        let params: VehicleParams = serde_json::from_value(v).map_err(|e| e.to_string())?;
        params.validate("vehicle").map_err(|e| e.to_string())?;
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
        let (t, v) = (s.time_or_stop_s(), s.speed_or_stop_kmh());
        let w1 = t / base_t;
        let w2 = base_v / v.max(1.0);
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
        for v in &s.violations {
            let tag = match v.kind {
                ViolationKind::OffTrack => "c2",
                ViolationKind::WheelLock => "c3",
                ViolationKind::Spin => "c5",
                ViolationKind::TimeCap => "time cap",
                ViolationKind::Unfinished => "not finished",
                ViolationKind::Diverged => "diverged",
                // The gate at B and C is this problem's own c2 above, with its own limit.
                ViolationKind::GateMissed => continue,
            };
            violation += v.amount;
            reasons.push(format!("{tag}: {}", v.detail));
        }
        let metrics = vec![t, v];
        if violation > 0.0 {
            Evaluation::infeasible(vec![w1, w2], violation, reasons.join("; "))
                .with_metrics(metrics)
        } else {
            Evaluation::new(vec![w1, w2]).with_metrics(metrics)
        }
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
}

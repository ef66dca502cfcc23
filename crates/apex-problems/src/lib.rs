//! # apex-problems — what Apex can optimise
//!
//! The paper's problem, [`corner::CornerProblem`]: the driver's actions and the
//! start line through the corner (Maniowski 2015, §3), which joins the
//! simulator (`apex-sim`) and the optimiser (`apex-opt`); neither of those
//! depends on this crate. Beside it, the optimiser's benchmark problems. The
//! [`build`] registry turns a problem name and its options (JSON, as a job or
//! a command line gives them) into a [`Problem`], the same way for a local run
//! and for a worker.

pub mod corner;
pub mod freed;
pub mod lap;
pub mod scoring;
pub mod section;

use apex_opt::Problem;

pub use corner::{CornerOptions, CornerProblem};
pub use section::{SectionOptions, SectionProblem};

/// A problem that could not be built from its name and options.
#[derive(Debug, thiserror::Error)]
pub enum ProblemError {
    #[error("unknown problem `{0}`; known: {known}", known = names().join(", "))]
    Unknown(String),
    #[error("problem `{problem}`: invalid options: {reason}")]
    InvalidOptions { problem: String, reason: String },
}

/// The version of what evaluating a decision vector returns, for every
/// problem and the same spec: the simulator's equations and numerics, the
/// shipped vehicle, driver and circuit data, and the problems' scoring. A
/// coordinator keys its evaluation cache by it (so a release whose results
/// differ does not answer from an older one's cache) and registers only
/// workers that evaluate with the same version. A release that changes any
/// evaluation's result for the same input bumps it; one that changes no
/// result (`cargo run --release -p apex-sim --example digest` prints the
/// same lines) keeps it.
pub const EVALUATION_VERSION: u32 = 1;

/// Every problem name [`build`] accepts.
pub fn names() -> Vec<&'static str> {
    let mut v = vec![corner::NAME, section::NAME];
    v.extend_from_slice(apex_opt::problems::benchmark_names());
    v
}

/// The most one evaluation of the problem can cost, in integrator steps of
/// the vehicle model (about 4 µs of one core each, see docs/security.md):
/// for the corner the track's time cap over the step
/// ([`CornerOptions::max_steps`]), for a benchmark 1 (microseconds at most).
/// A job's estimated cost is its budget of evaluations times this. Cheap: it
/// checks the options but builds nothing and simulates nothing, so it can
/// run before anything expensive does.
pub fn evaluation_cost(name: &str, options: &serde_json::Value) -> Result<u64, ProblemError> {
    let invalid = |reason: String| ProblemError::InvalidOptions {
        problem: name.into(),
        reason,
    };
    if name.eq_ignore_ascii_case(corner::NAME) {
        let opts: CornerOptions = if options.is_null() {
            CornerOptions::default()
        } else {
            serde_json::from_value(options.clone()).map_err(|e| invalid(e.to_string()))?
        };
        return opts.max_steps().map_err(invalid);
    }
    if name.eq_ignore_ascii_case(section::NAME) {
        let opts: SectionOptions =
            serde_json::from_value(options.clone()).map_err(|e| invalid(e.to_string()))?;
        return opts.max_steps().map_err(invalid);
    }
    if !apex_opt::problems::benchmark_names()
        .iter()
        .any(|n| n.eq_ignore_ascii_case(name))
    {
        return Err(ProblemError::Unknown(name.to_string()));
    }
    if !(options.is_null() || options.as_object().is_some_and(|o| o.is_empty())) {
        return Err(invalid("this problem takes no options".into()));
    }
    Ok(1)
}

/// Builds a problem from its name and options (`null` or `{}` for the defaults).
/// Benchmark problems take no options.
pub fn build(name: &str, options: &serde_json::Value) -> Result<Box<dyn Problem>, ProblemError> {
    let empty = options.is_null() || options.as_object().is_some_and(|o| o.is_empty());
    if name.eq_ignore_ascii_case(corner::NAME) {
        let opts: CornerOptions = if options.is_null() {
            CornerOptions::default()
        } else {
            serde_json::from_value(options.clone()).map_err(|e| ProblemError::InvalidOptions {
                problem: name.into(),
                reason: e.to_string(),
            })?
        };
        let p = CornerProblem::new(opts).map_err(|reason| ProblemError::InvalidOptions {
            problem: name.into(),
            reason,
        })?;
        return Ok(Box::new(p));
    }
    if name.eq_ignore_ascii_case(section::NAME) {
        let invalid = |reason: String| ProblemError::InvalidOptions {
            problem: name.into(),
            reason,
        };
        let opts: SectionOptions =
            serde_json::from_value(options.clone()).map_err(|e| invalid(e.to_string()))?;
        return Ok(Box::new(SectionProblem::new(opts).map_err(invalid)?));
    }
    let p = apex_opt::problems::problem_by_name(name)
        .ok_or_else(|| ProblemError::Unknown(name.to_string()))?;
    if !empty {
        return Err(ProblemError::InvalidOptions {
            problem: name.into(),
            reason: "this problem takes no options".into(),
        });
    }
    Ok(p)
}

/// A number a problem reports about a solution: an objective (minimised) or
/// a metric kept beside the objectives, with its unit and, for a problem
/// with a baseline, the baseline's value.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Quantity {
    pub name: String,
    /// `-` for a ratio or a dimensionless benchmark value.
    pub unit: &'static str,
    pub description: String,
    /// The baseline's value (the corner: w1 = w2 = 1 and its section time and
    /// exit speed); `None` for a benchmark.
    pub baseline: Option<f64>,
}

/// One decision variable of a problem as a catalogue lists it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct VariableDescription {
    pub name: String,
    pub unit: &'static str,
    /// `continuous` or `discrete` (a whole number, e.g. the corner gear).
    pub kind: &'static str,
    pub lower: f64,
    pub upper: f64,
    /// The baseline's value; `None` for a benchmark.
    pub baseline: Option<f64>,
}

/// What a problem of the registry optimises, as `GET /api/v1/problems` and
/// the dashboard show it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ProblemDescription {
    pub name: &'static str,
    pub summary: &'static str,
    /// A job of this problem must give options (the section: its track and
    /// window); a problem that needs none runs with its defaults.
    pub options_required: bool,
    /// Solutions are simulated drives with a track map, time histories and a
    /// gg-diagram (the corner, a section); a benchmark has none.
    pub simulated: bool,
    pub objectives: Vec<Quantity>,
    pub metrics: Vec<Quantity>,
    /// The variables with the default options; empty when they depend on the
    /// options (a section's knots depend on its length).
    pub variables: Vec<VariableDescription>,
}

/// The unit a metric's or variable's name ends in.
fn unit_of_name(name: &str) -> &'static str {
    if name.ends_with("_kmh") {
        "km/h"
    } else if name.ends_with("_s") {
        "s"
    } else if name.ends_with("_m") {
        "m"
    } else {
        "-"
    }
}

/// The paper's objectives and metrics of a simulated section, against a
/// baseline of `time_s` and `speed_kmh` (`None`: it depends on the options).
fn paper_quantities(baseline: Option<(f64, f64)>) -> (Vec<Quantity>, Vec<Quantity>) {
    let q = |name: &str, unit, description: &str, b: Option<f64>| Quantity {
        name: name.into(),
        unit,
        description: description.into(),
        baseline: b,
    };
    let one = baseline.map(|_| 1.0);
    (
        vec![
            q(
                "w1",
                "-",
                "section time over the baseline's, tAC / tAC,base",
                one,
            ),
            q(
                "w2",
                "-",
                "the baseline's exit speed over the exit speed, vC,base / vC",
                one,
            ),
        ],
        vec![
            q(
                "section_time_s",
                "s",
                "section time tAC from A to C",
                baseline.map(|b| b.0),
            ),
            q(
                "exit_speed_kmh",
                "km/h",
                "exit speed vC at C",
                baseline.map(|b| b.1),
            ),
        ],
    )
}

/// The description of one problem of the registry with its default options.
/// The corner runs its baseline (a fraction of a second), so its baseline
/// values are real; a section needs its options and lists no variables.
pub fn describe(name: &str) -> Result<ProblemDescription, ProblemError> {
    if name.eq_ignore_ascii_case(corner::NAME) {
        let p = CornerProblem::new(CornerOptions::default()).map_err(|reason| {
            ProblemError::InvalidOptions {
                problem: name.into(),
                reason,
            }
        })?;
        let (objectives, metrics) = paper_quantities(Some(p.baseline_time_and_speed()));
        return Ok(ProblemDescription {
            name: corner::NAME,
            summary: "the paper's corner: the driver's actions and start line from A through the corner to C",
            options_required: false,
            simulated: true,
            objectives,
            metrics,
            variables: p
                .variable_table()
                .into_iter()
                .map(|v| VariableDescription {
                    name: v.name,
                    unit: v.unit,
                    kind: v.kind,
                    lower: v.lower,
                    upper: v.upper,
                    baseline: Some(v.baseline),
                })
                .collect(),
        });
    }
    if name.eq_ignore_ascii_case(section::NAME) {
        let (objectives, metrics) = paper_quantities(None);
        return Ok(ProblemDescription {
            name: section::NAME,
            summary: "a window of a surveyed circuit (options: track, from_m, to_m, …): line offsets at knots, envelope shares and upshift speed of the closed-loop driver",
            options_required: true,
            simulated: true,
            objectives,
            metrics,
            variables: Vec::new(),
        });
    }
    let p = build(name, &serde_json::Value::Null)?;
    let spec = p.spec();
    let name = apex_opt::problems::benchmark_names()
        .iter()
        .copied()
        .find(|n| n.eq_ignore_ascii_case(name))
        .ok_or_else(|| ProblemError::Unknown(name.to_string()))?;
    let quantity = |n: &String| Quantity {
        name: n.clone(),
        unit: unit_of_name(n),
        description: String::new(),
        baseline: None,
    };
    Ok(ProblemDescription {
        name,
        summary: "a benchmark with a known Pareto front",
        options_required: false,
        simulated: false,
        objectives: spec
            .objective_names
            .iter()
            .map(|n| Quantity {
                description: "minimised".into(),
                ..quantity(n)
            })
            .collect(),
        metrics: spec.metric_names.iter().map(quantity).collect(),
        variables: spec
            .variables
            .iter()
            .map(|v| {
                let (lower, upper) = v.range();
                VariableDescription {
                    name: v.name().to_owned(),
                    unit: "-",
                    kind: if matches!(v, apex_opt::Variable::Real { .. }) {
                        "continuous"
                    } else {
                        "discrete"
                    },
                    lower,
                    upper,
                    baseline: None,
                }
            })
            .collect(),
    })
}

/// Every problem of the registry described, in the order of [`names`].
pub fn catalogue() -> Result<Vec<ProblemDescription>, ProblemError> {
    names().into_iter().map(describe).collect()
}

#[cfg(test)]
mod catalogue_tests {
    use super::*;

    #[test]
    fn the_catalogue_lists_every_problem_build_accepts() {
        let all = catalogue().expect("catalogue");
        let listed: Vec<&str> = all.iter().map(|d| d.name).collect();
        assert_eq!(listed, names());
        let corner = &all[0];
        assert_eq!(corner.name, "corner");
        assert!(corner.simulated && !corner.options_required);
        assert_eq!(corner.variables.len(), 20);
        let gear = corner
            .variables
            .iter()
            .find(|v| v.name == "corner_gear")
            .expect("gear");
        assert_eq!(gear.kind, "discrete");
        let time = &corner.metrics[0];
        assert_eq!((time.name.as_str(), time.unit), ("section_time_s", "s"));
        assert!(
            time.baseline.is_some_and(|t| t > 1.0 && t < 15.0),
            "{time:?}"
        );
        assert_eq!(corner.metrics[1].unit, "km/h");
        let section = all.iter().find(|d| d.name == "section").expect("section");
        assert!(section.options_required && section.variables.is_empty());
        let zdt1 = all.iter().find(|d| d.name == "zdt1").expect("zdt1");
        assert!(!zdt1.simulated);
        assert_eq!(zdt1.variables.len(), 30);
        assert_eq!(zdt1.objectives.len(), 2);
        assert!(zdt1.variables.iter().all(|v| v.baseline.is_none()));
    }
}

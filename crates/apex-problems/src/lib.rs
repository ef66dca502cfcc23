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

//! The problem interface used by the local driver and the benchmark suite.
//!
//! The ask/tell engine itself never calls a `Problem`: it only needs the [`ProblemSpec`].
//! A distributed run evaluates far away and tells the results back; a local run wraps a
//! `Problem` in [`crate::run`].

use crate::evaluation::Evaluation;
use crate::spec::ProblemSpec;

/// A multi-objective problem: objectives minimised, constraints summed into a violation.
pub trait Problem: Send + Sync {
    /// Short identifier, e.g. `"zdt1"`.
    fn name(&self) -> &str;

    /// Variables, objectives and metrics.
    fn spec(&self) -> &ProblemSpec;

    /// Evaluate one decision vector. Must not panic for any vector inside the spec's domain;
    /// a failure is reported with [`Evaluation::failed`].
    fn evaluate(&self, x: &[f64]) -> Evaluation;

    /// About `n` points sampled on the true Pareto front, when it is known.
    fn true_front(&self, _n: usize) -> Option<Vec<Vec<f64>>> {
        None
    }

    /// The hypervolume reference point conventionally used for this problem, if any.
    fn reference_point(&self) -> Option<Vec<f64>> {
        None
    }

    /// The range `[low, high]` that each objective of [`Problem::evaluate`]
    /// lies in for every vector of the spec's domain, where the problem can
    /// promise one. A coordinator refuses reported evaluations outside it
    /// ([`check_reported`]): results come from workers, and one `-1e308`
    /// would otherwise become a job's whole front.
    fn objective_bounds(&self) -> Option<Vec<(f64, f64)>> {
        None
    }
}

/// Longest failure reason a reported evaluation may carry [bytes].
pub const MAX_FAILURE_REASON_BYTES: usize = 4096;

/// Why an evaluation reported for `problem` (by a worker, over the network)
/// cannot be accepted; `Ok` when it can. Accepted are:
///
/// * a result: the problem's number of objectives and of metrics, every
///   number finite, the violation `>= 0` (`0` = feasible), each objective
///   within [`Problem::objective_bounds`] where the problem declares them
///   (give or take a rounding error of 1e-9 relative);
/// * a failure as [`Evaluation::failed`] makes it: infinite violation, a
///   reason, and no objectives or metrics (or NaN in their places).
///
/// A failure reason is at most [`MAX_FAILURE_REASON_BYTES`].
pub fn check_reported(problem: &dyn Problem, e: &Evaluation) -> Result<(), String> {
    let spec = problem.spec();
    let (m, k) = (spec.n_objectives(), spec.n_metrics());
    if e.failure
        .as_ref()
        .is_some_and(|f| f.len() > MAX_FAILURE_REASON_BYTES)
    {
        return Err(format!(
            "the failure reason is longer than {MAX_FAILURE_REASON_BYTES} bytes"
        ));
    }
    if e.violation == f64::INFINITY {
        let empty_or_nan =
            |v: &[f64], n: usize| v.is_empty() || (v.len() == n && v.iter().all(|x| x.is_nan()));
        if e.failure.as_deref().is_none_or(|f| f.trim().is_empty()) {
            return Err("a failed evaluation (infinite violation) needs a failure reason".into());
        }
        if !empty_or_nan(&e.objectives, m) {
            return Err("a failed evaluation (infinite violation) has no objective values".into());
        }
        if !(e.metrics.is_empty()
            || (e.metrics.len() == k && e.metrics.iter().all(|x| x.is_nan() || x.is_finite())))
        {
            return Err(format!("a failed evaluation has no metrics or exactly {k}"));
        }
        return Ok(());
    }
    if !(e.violation.is_finite() && e.violation >= 0.0) {
        return Err(format!(
            "violation must be a finite number >= 0 (or infinite for a failure), got {}",
            e.violation
        ));
    }
    if e.objectives.len() != m || e.metrics.len() != k {
        return Err(format!(
            "{} objectives and {} metrics, the problem has {m} and {k}",
            e.objectives.len(),
            e.metrics.len()
        ));
    }
    if let Some(i) = e.objectives.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "objective {} ({}) is {}; report a failure instead",
            i + 1,
            spec.objective_names[i],
            e.objectives[i]
        ));
    }
    if let Some(i) = e.metrics.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "metric {} ({}) is {}",
            i + 1,
            spec.metric_names[i],
            e.metrics[i]
        ));
    }
    if let Some(bounds) = problem.objective_bounds() {
        for (i, (&v, &(lo, hi))) in e.objectives.iter().zip(&bounds).enumerate() {
            let slack = |b: f64| 1e-9 * (1.0 + b.abs());
            if !(v >= lo - slack(lo) && v <= hi + slack(hi)) {
                return Err(format!(
                    "objective {} ({}) is {v}, outside the problem's range [{lo}, {hi}]",
                    i + 1,
                    spec.objective_names[i]
                ));
            }
        }
    }
    Ok(())
}

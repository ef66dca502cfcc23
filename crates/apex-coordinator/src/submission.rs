//! From a [`JobSubmission`] to a job the store can hold — "parse, don't
//! validate": a [`ValidJob`] can only be made by [`ValidJob::parse`], which
//! builds the problem and the optimiser exactly as a local `apex optimize`
//! run does, so nothing is written for a submission that could not run.

use apex_opt::{Nsga2, Settings, Termination};
use apex_problems::ProblemError;
use apex_proto::{
    AlgorithmSpec, JobStatus, JobSubmission, JobView, Preset, ProblemRef, MAX_EVALUATIONS,
    MAX_POPULATION,
};
use apex_store::{Job, NewCandidate, NewJob};
use serde_json::Value;

use crate::budget::{budget_of, Budget};
use crate::built_problem::build_problem;
use crate::caches::ObjectivesCache;
use crate::error::ApiError;
use crate::generation::{self, candidates_of};

/// Smallest population a job may ask for.
pub use apex_proto::MIN_POPULATION;

/// A submission that was checked in full: problem built, optimiser started.
pub struct ValidJob {
    pub new_job: NewJob,
    pub candidates: Vec<NewCandidate>,
}

/// A submission checked in everything that costs nothing to check: name,
/// population, seed, budget, settings, the problem's name and options
/// against their ranges, and its estimated cost. What is left is
/// [`CheckedJob::build`], which for the corner runs a simulation.
pub struct CheckedJob {
    name: String,
    seed: i64,
    termination: Termination,
    settings: Settings,
    problem: ProblemRef,
    algorithm: AlgorithmSpec,
    /// The evaluations the job will have made when it finishes.
    pub budget_evaluations: u64,
    /// Budget × the most one evaluation costs ([`apex_problems::evaluation_cost`]),
    /// in integrator steps.
    pub estimated_cost: u64,
}

fn problem_error(e: ProblemError) -> ApiError {
    match e {
        ProblemError::Unknown(_) => ApiError::invalid("unknown-problem", e.to_string()),
        ProblemError::InvalidOptions { .. } => {
            ApiError::invalid("invalid-problem-options", e.to_string())
        }
    }
}

/// The settings of a job: the preset for its population with the overrides
/// of `algorithm.settings` applied field by field.
pub fn settings_of(spec: &AlgorithmSpec) -> Result<Settings, ApiError> {
    let base = match spec.preset {
        Preset::Gamultiobj => Settings::gamultiobj(spec.population),
        Preset::Deb => Settings::deb(spec.population),
    };
    let Some(overrides) = &spec.settings else {
        return Ok(base);
    };
    let Value::Object(overrides) = overrides else {
        return Err(ApiError::invalid(
            "invalid-settings",
            "algorithm.settings must be an object of Settings fields",
        ));
    };
    let mut merged = serde_json::to_value(&base).map_err(|e| ApiError::internal(&e))?;
    let Value::Object(fields) = &mut merged else {
        return Err(ApiError::internal(
            &"settings did not serialise to an object",
        ));
    };
    for (key, value) in overrides {
        if key == "population" {
            return Err(ApiError::invalid(
                "invalid-settings",
                "algorithm.settings.population: give the population as algorithm.population",
            ));
        }
        if !fields.contains_key(key) {
            return Err(ApiError::invalid(
                "invalid-settings",
                format!("algorithm.settings: unknown field `{key}`"),
            ));
        }
        fields.insert(key.clone(), value.clone());
    }
    serde_json::from_value(merged)
        .map_err(|e| ApiError::invalid("invalid-settings", format!("algorithm.settings: {e}")))
}

fn termination_of(spec: &AlgorithmSpec) -> Result<(Termination, u64), ApiError> {
    let pop = spec.population as u64;
    match (spec.generations, spec.evaluations) {
        (Some(_), Some(_)) => Err(ApiError::invalid(
            "invalid-budget",
            "give algorithm.generations or algorithm.evaluations, not both",
        )),
        (Some(0), None) | (None, Some(0)) => Err(ApiError::invalid(
            "invalid-budget",
            "the budget must be at least one generation",
        )),
        (None, Some(e)) if e > MAX_EVALUATIONS => Err(ApiError::invalid(
            "invalid-budget",
            format!("algorithm.evaluations {e} exceeds the maximum of {MAX_EVALUATIONS}"),
        )),
        (None, Some(e)) => Ok((Termination::Evaluations(e), e.div_ceil(pop) * pop)),
        (g, None) => {
            let g = g.unwrap_or(50);
            let total = (u64::from(g) + 1).saturating_mul(pop);
            if total > MAX_EVALUATIONS {
                return Err(ApiError::invalid(
                    "invalid-budget",
                    format!(
                        "algorithm.generations {g} × population {pop} exceeds the maximum of \
                         {MAX_EVALUATIONS} evaluations"
                    ),
                ));
            }
            Ok((Termination::Generations(g), total))
        }
    }
}

impl CheckedJob {
    /// The cheap checks, in the order a person fixes them.
    pub fn check(sub: &JobSubmission) -> Result<CheckedJob, ApiError> {
        apex_proto::check_name("name", &sub.name)
            .map_err(|e| ApiError::invalid("invalid-name", e))?;
        let name = sub.name.trim();
        let a = &sub.algorithm;
        if !(MIN_POPULATION..=MAX_POPULATION).contains(&a.population) {
            return Err(ApiError::invalid(
                "invalid-population",
                format!(
                    "algorithm.population must lie in [{MIN_POPULATION}, {MAX_POPULATION}], got {}",
                    a.population
                ),
            ));
        }
        let seed = i64::try_from(a.seed).map_err(|_| {
            ApiError::invalid("invalid-seed", "algorithm.seed must be at most 2^63 - 1")
        })?;
        let (termination, budget_evaluations) = termination_of(a)?;
        let settings = settings_of(a)?;
        let per_evaluation =
            apex_problems::evaluation_cost(&sub.problem.name, &sub.problem.options)
                .map_err(problem_error)?;
        Ok(CheckedJob {
            name: name.to_owned(),
            seed,
            termination,
            settings,
            problem: sub.problem.clone(),
            algorithm: a.clone(),
            budget_evaluations,
            estimated_cost: budget_evaluations.saturating_mul(per_evaluation),
        })
    }

    /// Builds the problem and starts the optimiser, exactly as a local
    /// `apex optimize` run does; slow for the corner (it simulates the
    /// baseline): run it off the async threads.
    pub fn build(self) -> Result<ValidJob, ApiError> {
        let built = build_problem(&self.problem).map_err(problem_error)?;
        let problem = built.problem();
        let seed = self.algorithm.seed;
        let optimiser = match built.baseline_x() {
            Some(x) => Nsga2::with_initial(problem.spec().clone(), self.settings, seed, vec![x]),
            None => Nsga2::new(problem.spec().clone(), self.settings, seed),
        }
        .map_err(|e| ApiError::invalid("invalid-settings", e.to_string()))?;
        let state = serde_json::to_string(&optimiser).map_err(|e| ApiError::internal(&e))?;
        let candidates = candidates_of(&optimiser);
        let canonical = ProblemRef {
            name: problem.name().to_owned(),
            options: self.problem.options.clone(),
        };
        let budget = Budget {
            termination: self.termination,
            budget_evaluations: self.budget_evaluations,
            objective_names: problem.spec().objective_names.clone(),
        };
        let new_job = NewJob {
            name: self.name,
            problem: canonical.name.clone(),
            problem_spec: serde_json::to_value(&canonical).map_err(|e| ApiError::internal(&e))?,
            algorithm: serde_json::to_value(&self.algorithm).map_err(|e| ApiError::internal(&e))?,
            seed: self.seed,
            budget: serde_json::to_value(&budget).map_err(|e| ApiError::internal(&e))?,
            state,
            budget_evaluations: self.budget_evaluations,
            estimated_cost: self.estimated_cost,
            evaluation_version: apex_problems::EVALUATION_VERSION,
        };
        Ok(ValidJob {
            new_job,
            candidates,
        })
    }
}

impl ValidJob {
    /// Checks everything ([`CheckedJob::check`], then [`CheckedJob::build`]);
    /// slow for the corner (builds the problem).
    pub fn parse(sub: &JobSubmission) -> Result<ValidJob, ApiError> {
        CheckedJob::check(sub)?.build()
    }
}

pub fn proto_status(s: apex_store::JobStatus) -> JobStatus {
    use apex_store::JobStatus as S;
    match s {
        S::Queued => JobStatus::Queued,
        S::Running => JobStatus::Running,
        S::Paused => JobStatus::Paused,
        S::Completed => JobStatus::Completed,
        S::Cancelled => JobStatus::Cancelled,
        S::Failed => JobStatus::Failed,
    }
}

pub fn store_status(s: JobStatus) -> apex_store::JobStatus {
    use apex_store::JobStatus as S;
    match s {
        JobStatus::Queued => S::Queued,
        JobStatus::Running => S::Running,
        JobStatus::Paused => S::Paused,
        JobStatus::Completed => S::Completed,
        JobStatus::Cancelled => S::Cancelled,
        JobStatus::Failed => S::Failed,
    }
}

/// The lowest value of each objective over the feasible members of the
/// optimiser's population, as the job's last advance stored it
/// ([`apex_store::GenerationStats::best_objectives`]); empty before the
/// first advance.
///
/// A job last advanced by a store older than that column has none stored:
/// its answer is read off the job's optimiser state instead, which is
/// megabytes for a large population and is therefore parsed once per (job,
/// version) and kept in `cache`.
pub async fn best_objectives(
    store: &apex_store::Store,
    cache: &ObjectivesCache,
    job: &Job,
) -> Vec<f64> {
    if let Some(best) = &job.best_objectives {
        return best.clone();
    }
    if job.generation == 0 && job.status != apex_store::JobStatus::Completed {
        return Vec::new();
    }
    if let Some(best) = cache.get(job.id, job.version) {
        return best;
    }
    let Ok(n_objectives) = budget_of(job).map(|b| b.objective_names.len()) else {
        return Vec::new();
    };
    let Ok(loaded) = store.load_job_with_state(job.id).await else {
        return Vec::new();
    };
    let (id, version) = (loaded.id, loaded.version);
    let Ok(best) = tokio::task::spawn_blocking(move || {
        loaded
            .state
            .as_deref()
            .and_then(|s| serde_json::from_str::<apex_opt::Nsga2>(s).ok())
            .map(|optimiser| generation::best_objectives(&optimiser, n_objectives))
            .unwrap_or_default()
    })
    .await
    else {
        return Vec::new();
    };
    cache.keep(id, version, best.clone());
    best
}

/// A job as the API shows it; `best_objectives` from [`best_objectives`].
pub fn job_view(job: &Job, best_objectives: Vec<f64>) -> Result<JobView, ApiError> {
    let budget = budget_of(job).map_err(|e| ApiError::internal(&e))?;
    let problem: ProblemRef = serde_json::from_value(job.problem_spec.clone())
        .map_err(|e| ApiError::internal(&format!("job {}: problem column: {e}", job.id)))?;
    let algorithm: AlgorithmSpec = serde_json::from_value(job.algorithm.clone())
        .map_err(|e| ApiError::internal(&format!("job {}: algorithm column: {e}", job.id)))?;
    let evaluations = u64::try_from(job.evaluations).unwrap_or(0);
    let progress = if job.status == apex_store::JobStatus::Completed {
        1.0
    } else if budget.budget_evaluations == 0 {
        0.0
    } else {
        (evaluations as f64 / budget.budget_evaluations as f64).clamp(0.0, 1.0)
    };
    Ok(JobView {
        id: job.id.0,
        team_id: job.team_id.0,
        name: job.name.clone(),
        problem,
        algorithm,
        status: proto_status(job.status),
        generation: u64::try_from(job.generation).unwrap_or(0),
        evaluations,
        budget_evaluations: budget.budget_evaluations,
        progress,
        hypervolume: job.hypervolume,
        best_objectives,
        drive: None,
        objective_names: budget.objective_names,
        failure: job.failure_reason.clone(),
        created_at_ms: job.created_at,
        updated_at_ms: job.updated_at,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn spec(v: serde_json::Value) -> AlgorithmSpec {
        serde_json::from_value(v).expect("algorithm spec")
    }

    #[test]
    fn budget_follows_the_local_termination_rule() {
        let (t, n) = termination_of(&spec(json!({"population": 10, "generations": 4}))).unwrap();
        assert_eq!((t, n), (Termination::Generations(4), 50));
        // An evaluation budget finishes the generation that reaches it.
        let (t, n) = termination_of(&spec(json!({"population": 10, "evaluations": 45}))).unwrap();
        assert_eq!((t, n), (Termination::Evaluations(45), 50));
        let (t, n) = termination_of(&spec(json!({"population": 10}))).unwrap();
        assert_eq!((t, n), (Termination::Generations(50), 510));
        assert!(termination_of(&spec(json!({"generations": 1, "evaluations": 5}))).is_err());
    }

    #[test]
    fn settings_overrides_apply_field_by_field() {
        let s = settings_of(&spec(
            json!({"population": 20, "preset": "deb", "settings": {"sbx_eta": 15.0}}),
        ))
        .unwrap();
        assert_eq!(s.sbx_eta, 15.0);
        assert_eq!(s.population, 20);
        assert_eq!(s.islands, Settings::deb(20).islands);
        let e = settings_of(&spec(json!({"settings": {"colour": 1}}))).unwrap_err();
        assert!(e.detail.contains("colour"), "{e}");
        let e = settings_of(&spec(json!({"settings": {"population": 8}}))).unwrap_err();
        assert!(e.detail.contains("algorithm.population"), "{e}");
        let e = settings_of(&spec(json!({"settings": [1]}))).unwrap_err();
        assert_eq!(e.status, axum::http::StatusCode::UNPROCESSABLE_ENTITY);
    }

    #[test]
    fn a_submission_is_checked_before_anything_is_written() {
        let sub: JobSubmission = serde_json::from_value(json!({
            "name": "z", "problem": {"name": "ZDT1"}, "algorithm": {"population": 8, "generations": 2}
        }))
        .unwrap();
        let v = ValidJob::parse(&sub).expect("valid");
        assert_eq!(
            v.new_job.problem, "zdt1",
            "canonical name, as workers register it"
        );
        assert_eq!(v.candidates.len(), 8);
        let budget: Budget = serde_json::from_value(v.new_job.budget).unwrap();
        assert_eq!(budget.budget_evaluations, 24);
        assert_eq!(v.new_job.budget_evaluations, 24);
        assert_eq!(
            v.new_job.estimated_cost, 24,
            "a benchmark evaluation costs 1"
        );
    }

    /// Issue 13: a corner job's cost is its evaluations times the steps of
    /// one, known before anything is simulated; options out of range are
    /// refused then too.
    #[test]
    fn a_corner_jobs_cost_is_known_before_its_baseline_runs() {
        let sub = |options: serde_json::Value| -> JobSubmission {
            serde_json::from_value(json!({
                "name": "c", "problem": {"name": "corner", "options": options},
                "algorithm": {"population": 10, "generations": 9}
            }))
            .unwrap()
        };
        let started = std::time::Instant::now();
        let checked = CheckedJob::check(&sub(json!({"dt_s": 0.001}))).unwrap();
        assert_eq!(checked.budget_evaluations, 100);
        assert_eq!(checked.estimated_cost, 100 * 15_001);
        let e = CheckedJob::check(&sub(json!({"dt_s": 1e-6})))
            .err()
            .unwrap();
        assert_eq!(e.kind, "invalid-problem-options");
        assert!(
            e.detail.contains("dt_s must lie in [0.001, 0.01]"),
            "{}",
            e.detail
        );
        assert!(started.elapsed() < std::time::Duration::from_millis(200));
    }
}

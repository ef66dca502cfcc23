//! Checks and encodings of what comes in. Everything that comes from the
//! network is checked here before any SQL runs: the store never panics on
//! input and never writes what it could not read back.

use std::collections::HashSet;

use serde_json::Value;

use crate::hash::{cache_key, json_hash, problem_hash};
use crate::types::*;
use crate::{Result, StoreError, MAX_BATCH, MAX_LEASE_MS};

const MAX_NAME: usize = 200;

pub(crate) fn name(field: &str, value: &str) -> Result<()> {
    if value.trim().is_empty() {
        return Err(StoreError::InvalidInput(format!("{field} is empty")));
    }
    if value.chars().count() > MAX_NAME {
        return Err(StoreError::InvalidInput(format!(
            "{field} is longer than {MAX_NAME} characters"
        )));
    }
    if value.chars().any(char::is_control) {
        return Err(StoreError::InvalidInput(format!(
            "{field} contains control characters"
        )));
    }
    Ok(())
}

pub(crate) fn label(value: &str) -> Result<()> {
    if value.chars().count() > MAX_NAME || value.chars().any(char::is_control) {
        return Err(StoreError::InvalidInput(format!(
            "label must be at most {MAX_NAME} characters without control characters"
        )));
    }
    Ok(())
}

/// A token about to be created: its label, and an expiry after `now`.
pub(crate) fn token_spec(spec: &TokenSpec, now: i64) -> Result<()> {
    label(&spec.label)?;
    if let Some(at) = spec.expires_at {
        if at <= now {
            return Err(StoreError::InvalidInput(
                "a token's expiry must lie in the future".into(),
            ));
        }
    }
    Ok(())
}

/// Who registers a worker.
pub(crate) fn owner(owner: &WorkerOwner) -> Result<()> {
    name("worker credential", &owner.credential)
}

/// A worker's registration, as [`crate::Store::register_worker_as`] takes it.
pub(crate) struct Registration<'a> {
    pub worker: WorkerId,
    pub name: &'a str,
    pub problems: &'a [String],
    pub threads: u32,
    pub evaluation_version: u32,
    pub owner: &'a WorkerOwner,
}

impl Registration<'_> {
    /// Checks the credential, then the name, problems and evaluation
    /// version; answers the problems encoded (a JSON array).
    pub(crate) fn check(&self) -> Result<String> {
        owner(self.owner)?;
        evaluation_version(self.evaluation_version)?;
        worker(self.name, self.problems)
    }
}

/// An evaluation version (of a job or a worker) starts at 1.
fn evaluation_version(version: u32) -> Result<()> {
    if version == 0 {
        return Err(StoreError::InvalidInput(
            "evaluation_version must be at least 1".into(),
        ));
    }
    Ok(())
}

/// Largest fair-share weight.
pub(crate) const MAX_WEIGHT: u32 = 1000;

/// The range of each limit: at least 1 (0 would lock a team out for good:
/// ask for it with a weight instead), and no more than the columns hold.
pub(crate) fn limits_update(update: &LimitsUpdate) -> Result<()> {
    if let Some(w) = update.weight {
        if !(1..=MAX_WEIGHT).contains(&w) {
            return Err(StoreError::InvalidInput(format!(
                "weight must lie in [1, {MAX_WEIGHT}], got {w}"
            )));
        }
    }
    let ranges = [
        (Limit::ActiveJobs, update.max_active_jobs, 100_000u64),
        (
            Limit::QueuedEvaluations,
            update.max_queued_evaluations,
            1_000_000_000_000,
        ),
        (
            Limit::StoredEvaluations,
            update.max_stored_evaluations,
            1_000_000_000_000,
        ),
        (Limit::JobCost, update.max_job_cost, 1_000_000_000_000_000),
    ];
    for (limit, value, max) in ranges {
        if let Some(v) = value {
            if !(1..=max).contains(&v) {
                return Err(StoreError::InvalidInput(format!(
                    "{limit} must lie in [1, {max}], got {v}"
                )));
            }
        }
    }
    Ok(())
}

/// A limit as stored (every valid one fits).
pub(crate) fn limit_value(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

pub(crate) fn finite(field: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(StoreError::InvalidInput(format!("{field} is not finite")))
    }
}

pub(crate) fn candidate_id(id: u64) -> Result<i64> {
    i64::try_from(id)
        .map_err(|_| StoreError::InvalidInput(format!("candidate id {id} exceeds i64::MAX")))
}

pub(crate) fn to_json(value: &Value) -> String {
    // Serialising a `Value` cannot fail: its keys are strings, its numbers finite.
    serde_json::to_string(value).unwrap_or_else(|_| "null".to_owned())
}

pub(crate) fn lease_request(max_n: usize, lease_ms: i64) -> Result<()> {
    if max_n > MAX_BATCH {
        return Err(StoreError::InvalidInput(format!(
            "at most {MAX_BATCH} candidates per lease"
        )));
    }
    lease_ms_in_range(lease_ms)
}

pub(crate) fn lease_ms_in_range(lease_ms: i64) -> Result<()> {
    if !(1..=MAX_LEASE_MS).contains(&lease_ms) {
        return Err(StoreError::InvalidInput(format!(
            "lease duration must be 1..={MAX_LEASE_MS} ms"
        )));
    }
    Ok(())
}

/// A candidate as it is inserted.
pub(crate) struct EncodedCandidate {
    pub id: i64,
    pub x: String,
    pub cache_key: [u8; 16],
}

pub(crate) fn candidates(
    candidates: &[NewCandidate],
    problem_hash: &str,
) -> Result<Vec<EncodedCandidate>> {
    candidates
        .iter()
        .map(|c| {
            let x = to_json(&c.x);
            let x_hash = if is_number_array(&c.x) {
                // Its compact text is its canonical text (no keys to sort):
                // hashed as written, not written a second time.
                crate::hash::sha256_hex(x.as_bytes())
            } else {
                json_hash(&c.x)
            };
            Ok(EncodedCandidate {
                id: candidate_id(c.id)?,
                cache_key: cache_key(problem_hash, &x_hash),
                x,
            })
        })
        .collect()
}

/// A flat array of numbers, as every decision vector is.
fn is_number_array(value: &Value) -> bool {
    value
        .as_array()
        .is_some_and(|items| items.iter().all(Value::is_number))
}

/// A job row as it is inserted.
pub(crate) struct EncodedJob {
    pub problem_spec: String,
    pub problem_hash: String,
    pub algorithm: String,
    pub budget: String,
    pub budget_evaluations: i64,
}

pub(crate) fn job(job: &NewJob) -> Result<EncodedJob> {
    name("job name", &job.name)?;
    name("problem name", &job.problem)?;
    evaluation_version(job.evaluation_version)?;
    let budget_evaluations = i64::try_from(job.budget_evaluations)
        .map_err(|_| StoreError::InvalidInput("budget_evaluations exceeds i64::MAX".into()))?;
    Ok(EncodedJob {
        problem_spec: to_json(&job.problem_spec),
        problem_hash: problem_hash(&job.problem_spec, job.evaluation_version),
        algorithm: to_json(&job.algorithm),
        budget: to_json(&job.budget),
        budget_evaluations,
    })
}

/// The job as `create_job` wrote it, before cache hits.
pub(crate) fn created_job(id: JobId, team: TeamId, job: &NewJob, hash: String, now: i64) -> Job {
    Job {
        id,
        team_id: team,
        name: job.name.clone(),
        problem: job.problem.clone(),
        problem_spec: job.problem_spec.clone(),
        problem_hash: hash,
        algorithm: job.algorithm.clone(),
        seed: job.seed,
        budget: job.budget.clone(),
        status: JobStatus::Queued,
        state: None,
        generation: 0,
        evaluations: 0,
        cache_hits: 0,
        hypervolume: None,
        best_objectives: None,
        version: 0,
        failure_reason: None,
        created_at: now,
        updated_at: now,
    }
}

/// A report's results as they are written.
pub(crate) struct EncodedResult {
    pub job_id: JobId,
    pub candidate_id: i64,
    pub result: String,
}

pub(crate) fn report(items: &[ReportItem]) -> Result<Vec<EncodedResult>> {
    if items.is_empty() {
        return Err(StoreError::InvalidInput("empty report".into()));
    }
    if items.len() > MAX_BATCH {
        return Err(StoreError::InvalidInput(format!(
            "at most {MAX_BATCH} results per report"
        )));
    }
    let mut seen = HashSet::with_capacity(items.len());
    items
        .iter()
        .map(|item| {
            let candidate_id = candidate_id(item.candidate_id)?;
            if !seen.insert((item.job_id, candidate_id)) {
                return Err(StoreError::InvalidInput(format!(
                    "candidate {} of job {} appears twice in the report",
                    item.candidate_id, item.job_id
                )));
            }
            Ok(EncodedResult {
                job_id: item.job_id,
                candidate_id,
                result: to_json(&item.result),
            })
        })
        .collect()
}

/// An advance request, checked before the transaction.
pub(crate) struct EncodedAdvance<'a> {
    /// The request as given.
    pub advance: &'a Advance,
    pub front: String,
    /// Points of the front (an array; anything else counts 0).
    pub front_size: i64,
    /// JSON array of the best objectives (finite numbers).
    pub best_objectives: String,
    /// Checked, encoded once the job's problem hash is read.
    pub candidates: &'a [NewCandidate],
    pub complete: bool,
}

pub(crate) fn advance(advance: &Advance) -> Result<EncodedAdvance<'_>> {
    let stats = &advance.stats;
    if let Some(hv) = stats.hypervolume {
        finite("hypervolume", hv)?;
    }
    finite("feasible share", stats.feasible_share)?;
    if !(0.0..=1.0).contains(&stats.feasible_share) {
        return Err(StoreError::InvalidInput(
            "feasible share must be within [0, 1]".into(),
        ));
    }
    if stats.evaluations < 0 {
        return Err(StoreError::InvalidInput("evaluations is negative".into()));
    }
    for &v in &stats.best_objectives {
        finite("best objective", v)?;
    }
    if advance.expected_generation == i64::MAX {
        return Err(StoreError::InvalidInput("generation overflow".into()));
    }
    let (candidates, complete) = match &advance.to {
        AdvanceTo::Next(next) if next.is_empty() => {
            return Err(StoreError::InvalidInput(
                "the next generation has no candidates (complete the job instead)".into(),
            ))
        }
        AdvanceTo::Next(next) => {
            for c in next {
                candidate_id(c.id)?;
            }
            (next.as_slice(), false)
        }
        AdvanceTo::Complete => (&[][..], true),
    };
    Ok(EncodedAdvance {
        advance,
        front: to_json(&stats.front),
        front_size: stats
            .front
            .as_array()
            .map_or(0, |a| i64::try_from(a.len()).unwrap_or(i64::MAX)),
        best_objectives: serde_json::to_string(&stats.best_objectives)
            .unwrap_or_else(|_| "[]".to_owned()),
        candidates,
        complete,
    })
}

/// Candidates deleted per transaction when a job is deleted.
pub(crate) const DELETE_SLICE: i64 = 10_000;

/// Only a finished job may be deleted.
pub(crate) fn deletable(job: JobId, status: JobStatus) -> Result<()> {
    if status.is_terminal() {
        Ok(())
    } else {
        Err(StoreError::Conflict {
            what: format!("job {job} is {status}: cancel it before deleting it"),
        })
    }
}

/// Checks a status change request; `Ok` means every `from → to` is legal.
pub(crate) fn transition(from: &[JobStatus], to: JobStatus) -> Result<()> {
    if from.is_empty() {
        return Err(StoreError::InvalidInput("no status to change from".into()));
    }
    for &f in from {
        if !f.can_become(to) {
            return Err(StoreError::InvalidTransition { from: f, to });
        }
    }
    Ok(())
}

pub(crate) fn worker(name_: &str, problems: &[String]) -> Result<String> {
    name("worker name", name_)?;
    if problems.len() > 1000 {
        return Err(StoreError::InvalidInput("too many problems".into()));
    }
    for p in problems {
        name("problem name", p)?;
    }
    Ok(serde_json::to_string(problems).unwrap_or_else(|_| "[]".to_owned()))
}

/// Whether the advance target status keeps the job's status or completes it.
pub(crate) fn advance_target(current: JobStatus, complete: bool) -> Result<JobStatus> {
    let to = if complete {
        JobStatus::Completed
    } else {
        JobStatus::Running
    };
    match current {
        JobStatus::Running | JobStatus::Paused => Ok(if complete { to } else { current }),
        from => Err(StoreError::InvalidTransition { from, to }),
    }
}

#[cfg(test)]
mod cache_key_tests {
    use serde_json::json;

    use super::candidates;
    use crate::hash::{cache_key, json_hash};
    use crate::NewCandidate;

    /// The shortcut for number arrays gives the keys the canonical hash
    /// gives, so the cache of a database written before it still answers.
    #[test]
    fn number_arrays_keep_their_canonical_cache_key() {
        let xs = [
            json!([0.1, -0.0, 0.0, 1e-300, 1.7976931348623157e308, 3, -7, 0.5]),
            json!([]),
            json!([{"b": 1, "a": 2}, 0.25]),
        ];
        let new: Vec<NewCandidate> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| NewCandidate {
                id: i as u64,
                x: x.clone(),
            })
            .collect();
        let encoded = candidates(&new, "problem-hash").unwrap();
        for (x, e) in xs.iter().zip(&encoded) {
            assert_eq!(e.cache_key, cache_key("problem-hash", &json_hash(x)), "{x}");
        }
    }
}

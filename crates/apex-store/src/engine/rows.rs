//! Rows read back into the store's types: jobs, job summaries, workers.

use sqlx::Row as _;

use super::typed;
use crate::dialect::shared_impl;
use crate::stored::{parse_json, parse_objectives, parse_status};
use crate::types::*;
use crate::{Result, StoreError};

/// The columns `summary_of` reads.
pub(crate) const SUMMARY_COLUMNS: &str = "id, team_id, name, problem, status, generation, \
     evaluations, cache_hits, hypervolume, version, failure_reason, created_at, updated_at";

/// The columns `job_of` reads, but for `state`.
pub(crate) const JOB_COLUMNS: &str = "id, team_id, name, problem, problem_spec, problem_hash, \
     algorithm, seed, budget, status, generation, evaluations, cache_hits, hypervolume, \
     best_objectives, version, failure_reason, created_at, updated_at";

/// The columns `worker_of` reads.
pub(crate) const WORKER_COLUMNS: &str =
    "id, name, problems, threads, registered_at, last_seen_at, evaluations, team_id, credential, \
     evaluation_version";

type Row<D> = <<D as crate::dialect::Dialect>::DB as sqlx::Database>::Row;

shared_impl! {
    pub(crate) fn summary_of(row: &Row<D>) -> Result<JobSummary> {
        Ok(JobSummary {
            id: typed::<D, _>("jobs.id", row.try_get("id")?)?,
            team_id: typed::<D, _>("jobs.team_id", row.try_get("team_id")?)?,
            name: row.try_get("name")?,
            problem: row.try_get("problem")?,
            status: parse_status(&row.try_get::<String, _>("status")?)?,
            generation: row.try_get("generation")?,
            evaluations: row.try_get("evaluations")?,
            cache_hits: row.try_get("cache_hits")?,
            hypervolume: row.try_get("hypervolume")?,
            version: row.try_get("version")?,
            failure_reason: row.try_get("failure_reason")?,
            created_at: row.try_get("created_at")?,
            updated_at: row.try_get("updated_at")?,
        })
    }

    /// A job from [`JOB_COLUMNS`] and a `state` column (NULL when not read).
    pub(crate) fn job_of(row: &Row<D>) -> Result<Job> {
        let s = Self::summary_of(row)?;
        let text = |c: &str| -> Result<String> { Ok(row.try_get::<String, _>(c)?) };
        let best: Option<String> = row.try_get("best_objectives")?;
        Ok(Job {
            id: s.id,
            team_id: s.team_id,
            name: s.name,
            problem: s.problem,
            problem_spec: parse_json("problem_spec", &text("problem_spec")?)?,
            problem_hash: text("problem_hash")?,
            algorithm: parse_json("algorithm", &text("algorithm")?)?,
            seed: row.try_get("seed")?,
            budget: parse_json("budget", &text("budget")?)?,
            status: s.status,
            state: row.try_get("state")?,
            generation: s.generation,
            evaluations: s.evaluations,
            cache_hits: s.cache_hits,
            hypervolume: s.hypervolume,
            best_objectives: best.as_deref().map(parse_objectives).transpose()?,
            version: s.version,
            failure_reason: s.failure_reason,
            created_at: s.created_at,
            updated_at: s.updated_at,
        })
    }

    /// A worker from [`WORKER_COLUMNS`]: alive when seen within `window`
    /// before `now`.
    pub(crate) fn worker_of(row: &Row<D>, now: i64, window: i64) -> Result<WorkerInfo> {
        let team: Option<D::Id> = row.try_get("team_id")?;
        let credential: Option<String> = row.try_get("credential")?;
        let owner = match (team, credential) {
            (Some(team), Some(credential)) => Some(WorkerOwner {
                team: typed::<D, _>("workers.team_id", team)?,
                credential,
            }),
            _ => None,
        };
        let problems: String = row.try_get("problems")?;
        let last_seen_at: i64 = row.try_get("last_seen_at")?;
        Ok(WorkerInfo {
            id: typed::<D, _>("workers.id", row.try_get("id")?)?,
            owner,
            name: row.try_get("name")?,
            problems: serde_json::from_str(&problems).map_err(|e| {
                StoreError::Corrupt(format!("workers.problems is not a list: {e}"))
            })?,
            threads: row.try_get("threads")?,
            registered_at: row.try_get("registered_at")?,
            last_seen_at,
            alive: last_seen_at >= now.saturating_sub(window),
            evaluations: row.try_get("evaluations")?,
            evaluation_version: {
                let stored: i64 = row.try_get("evaluation_version")?;
                u32::try_from(stored).map_err(|_| {
                    StoreError::Corrupt(format!("workers.evaluation_version {stored}"))
                })?
            },
        })
    }
}

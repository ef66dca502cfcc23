//! Jobs, their generations and their history: creating a job with its
//! first generation, status changes, the compare-and-swap advance, and
//! writing a generation's candidates (cached ones done at once, the rest
//! pending or handed out to waiting workers).

use serde_json::Value;

use super::rows::{JOB_COLUMNS, SUMMARY_COLUMNS};
use super::{id, typed, Args, Conn, Tx};
use crate::checks::{self, EncodedCandidate};
use crate::dialect::{shared_impl, Column};
use crate::error::taken_or_missing;
use crate::handout::{cached_results, handed_out, plan_generation, GenerationHead};
use crate::stored::{collect_results, parse_json, parse_status, record_of, stored_u64, summary_of};
use crate::types::*;
use crate::{Result, StoreError};

/// A history row with its front, as `record_of` reads it.
const HISTORY: &str = "generation, evaluations, hypervolume, feasible_share, front, created_at";
/// A history row without its front, as `summary_of` reads it.
const HISTORY_SUMMARY: &str =
    "generation, evaluations, hypervolume, feasible_share, front_size, created_at";

shared_impl! {
    /// A new job, `queued` with no handout or else already `running`.
    pub(crate) async fn create_job(
        &self,
        team: TeamId,
        job: &NewJob,
        candidates: &[NewCandidate],
        started: Option<Handout<'_>>,
        now: i64,
    ) -> Result<(Job, Vec<Option<Lease>>)> {
        let status = if started.is_some() {
            JobStatus::Running
        } else {
            JobStatus::Queued
        };
        let encoded = checks::job(job)?;
        let rows = checks::candidates(candidates, &encoded.problem_hash)?;
        let job_id = JobId::new_random();
        let mut tx = self.begin().await?;
        // The limits are read and checked under the team row's lock (SQLite:
        // the write lock): two submissions of one team take turns here, so
        // they cannot both take the last slot of a limit.
        let team_now = Self::team_record_in(&mut tx, team, true).await?;
        team_now
            .limits
            .admit(&team_now.usage, job.budget_evaluations, job.estimated_cost)?;
        sqlx::query(
            "INSERT INTO jobs (id, team_id, name, problem, problem_spec, problem_hash, algorithm, \
             seed, budget, status, generation, created_at, updated_at, budget_evaluations) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $11, 0, $10, $10, $12)",
        )
        .bind(id::<D>(job_id))
        .bind(id::<D>(team))
        .bind(&job.name)
        .bind(&job.problem)
        .bind(&encoded.problem_spec)
        .bind(&encoded.problem_hash)
        .bind(&encoded.algorithm)
        .bind(job.seed)
        .bind(&encoded.budget)
        .bind(now)
        .bind(status.as_str())
        .bind(encoded.budget_evaluations)
        .execute(&mut *tx)
        .await
        .map_err(taken_or_missing(|| "job id collision".to_owned(), "team"))?;
        sqlx::query("INSERT INTO job_states (job_id, state) VALUES ($1, $2)")
            .bind(id::<D>(job_id))
            .bind(&job.state)
            .execute(&mut *tx)
            .await?;
        let head = GenerationHead {
            job: job_id,
            team,
            problem: &job.problem,
            problem_spec: &encoded.problem_spec,
            generation: 0,
            running: status == JobStatus::Running,
        };
        let (cached, leases) =
            Self::write_generation(&mut tx, &head, &rows, started.unwrap_or(Handout::NONE), now).await?;
        tx.commit().await?;
        let mut created = checks::created_job(job_id, team, job, encoded.problem_hash, now);
        created.status = status;
        created.evaluations = cached;
        created.cache_hits = cached;
        Ok((created, leases))
    }

    /// A job; its optimiser state (megabytes for a large population) only
    /// `with_state`.
    pub(crate) async fn get_job(&self, team: Option<TeamId>, job: JobId, with_state: bool) -> Result<Job> {
        let state = if with_state {
            "(SELECT state FROM job_states WHERE job_id = jobs.id)"
        } else {
            "CAST(NULL AS TEXT)"
        };
        let sql = format!(
            "SELECT {JOB_COLUMNS}, {state} AS state FROM jobs \
             WHERE id = $1 AND ($2 IS NULL OR team_id = $2)"
        );
        let row = sqlx::query(&sql)
            .bind(id::<D>(job))
            .bind(team.map(id::<D>))
            .fetch_optional(&mut *self.read().await?)
            .await?;
        Self::job_of(&row.ok_or(StoreError::NotFound { what: "job" })?)
    }

    pub(crate) async fn list_jobs(&self, team: Option<TeamId>, statuses: &[JobStatus]) -> Result<Vec<JobSummary>> {
        let sql = format!(
            "SELECT {SUMMARY_COLUMNS} FROM jobs WHERE ($1 IS NULL OR team_id = $1) AND {} \
             ORDER BY created_at DESC, id",
            D::STATUS_FILTER
        );
        let args = Args::<D>::new()
            .bind(team.map(id::<D>))?
            .batch(vec![Column::Texts(statuses.iter().map(|s| s.as_str()).collect())])?;
        let rows = sqlx::query_with(&sql, args.0)
            .fetch_all(&mut *self.read().await?)
            .await?;
        rows.iter().map(Self::summary_of).collect()
    }

    pub(crate) async fn change_status(
        &self,
        team: Option<TeamId>,
        job: JobId,
        from: &[JobStatus],
        to: JobStatus,
        reason: Option<&str>,
        now: i64,
    ) -> Result<JobStatus> {
        checks::transition(from, to)?;
        let mut tx = self.begin().await?;
        let sql = format!(
            "SELECT status FROM jobs WHERE id = $1 AND ($2 IS NULL OR team_id = $2){}",
            D::FOR_UPDATE
        );
        let current: Option<String> = sqlx::query_scalar(&sql)
            .bind(id::<D>(job))
            .bind(team.map(id::<D>))
            .fetch_optional(&mut *tx)
            .await?;
        let current = parse_status(&current.ok_or(StoreError::NotFound { what: "job" })?)?;
        if !from.contains(&current) {
            return Err(StoreError::InvalidTransition { from: current, to });
        }
        sqlx::query(
            "UPDATE jobs SET status = $1, updated_at = $2, \
             failure_reason = coalesce($3, failure_reason) WHERE id = $4",
        )
        .bind(to.as_str())
        .bind(now)
        .bind(reason)
        .bind(id::<D>(job))
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(current)
    }

    pub(crate) async fn delete_job(&self, team: TeamId, job: JobId) -> Result<()> {
        let status: Option<String> =
            sqlx::query_scalar("SELECT status FROM jobs WHERE id = $1 AND team_id = $2")
                .bind(id::<D>(job))
                .bind(id::<D>(team))
                .fetch_optional(&mut *self.read().await?)
                .await?;
        let status = parse_status(&status.ok_or(StoreError::NotFound { what: "job" })?)?;
        checks::deletable(job, status)?;
        // The candidates go in slices, each its own transaction: a job of
        // millions of evaluations holds no transaction (nor SQLite's one
        // writer) for long.
        loop {
            let mut w = self.begin_one().await?;
            let done = sqlx::query(D::DELETE_CANDIDATE_SLICE)
                .bind(id::<D>(job))
                .bind(checks::DELETE_SLICE)
                .execute(&mut *w)
                .await?;
            w.commit().await?;
            if D::rows_affected(&done) == 0 {
                break;
            }
        }
        let mut tx = self.begin().await?;
        let sql = format!("SELECT status FROM jobs WHERE id = $1 AND team_id = $2{}", D::FOR_UPDATE);
        let status: Option<String> = sqlx::query_scalar(&sql)
            .bind(id::<D>(job))
            .bind(id::<D>(team))
            .fetch_optional(&mut *tx)
            .await?;
        let status = parse_status(&status.ok_or(StoreError::NotFound { what: "job" })?)?;
        checks::deletable(job, status)?;
        Self::exec_id(&mut tx, "DELETE FROM jobs WHERE id = $1", job).await?;
        tx.commit().await?;
        Ok(())
    }

    // ---- candidates and generations ----------------------------------------

    pub(crate) async fn candidate(&self, job: JobId, candidate_id: u64) -> Result<Option<CandidateRecord>> {
        let Ok(cid) = i64::try_from(candidate_id) else {
            return Ok(None);
        };
        let row: Option<(i64, String, String, Option<String>)> = sqlx::query_as(
            "SELECT generation, x, status, result FROM candidates \
             WHERE job_id = $1 AND candidate_id = $2",
        )
        .bind(id::<D>(job))
        .bind(cid)
        .fetch_optional(&mut *self.read().await?)
        .await?;
        row.map(|(generation, x, status, result)| {
            Ok(CandidateRecord {
                job_id: job,
                candidate_id,
                generation,
                x: parse_json("candidates.x", &x)?,
                status: CandidateStatus::parse(&status)?,
                result: result
                    .map(|r| parse_json("candidates.result", &r))
                    .transpose()?,
            })
        })
        .transpose()
    }

    pub(crate) async fn generation_results(&self, job: JobId, generation: i64) -> Result<Option<Vec<(u64, Value)>>> {
        let mut conn = self.read().await?;
        Self::job_exists(&mut conn, job, None).await?;
        if !Self::generation_complete(&mut conn, job, generation).await? {
            return Ok(None);
        }
        // Nothing of this generation can become undone again: read the results.
        let rows: Vec<(i64, Option<String>)> = sqlx::query_as(D::GENERATION_RESULTS)
            .bind(id::<D>(job))
            .bind(generation)
            .fetch_all(&mut *conn)
            .await?;
        collect_results(rows)
    }

    pub(crate) async fn jobs_ready_to_advance(&self) -> Result<Vec<JobId>> {
        let rows: Vec<D::Id> = sqlx::query_scalar(
            "SELECT j.id FROM jobs j WHERE j.status = 'running' \
             AND EXISTS (SELECT 1 FROM candidates c WHERE c.job_id = j.id \
                         AND c.status = 'done' AND c.generation = j.generation) \
             AND NOT EXISTS (SELECT 1 FROM candidates c WHERE c.job_id = j.id \
                             AND c.status <> 'done' AND c.generation = j.generation) \
             ORDER BY j.created_at, j.id",
        )
        .fetch_all(&mut *self.read().await?)
        .await?;
        rows.into_iter().map(|r| typed::<D, _>("jobs.id", r)).collect()
    }

    pub(crate) async fn mark_done(&self, job: JobId, candidate: u64, result: &Value, now: i64) -> Result<MarkDoneOutcome> {
        let cid = checks::candidate_id(candidate)?;
        let mut tx = self.begin().await?;
        let generation: Option<i64> = sqlx::query_scalar(
            "UPDATE candidates SET status = 'done', result = $1, done_at = $2 \
             WHERE job_id = $3 AND candidate_id = $4 AND status = 'pending' RETURNING generation",
        )
        .bind(checks::to_json(result))
        .bind(now)
        .bind(id::<D>(job))
        .bind(cid)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(generation) = generation else {
            let status: Option<String> = sqlx::query_scalar(
                "SELECT status FROM candidates WHERE job_id = $1 AND candidate_id = $2",
            )
            .bind(id::<D>(job))
            .bind(cid)
            .fetch_optional(&mut *tx)
            .await?;
            return Err(match status {
                None => StoreError::NotFound { what: "candidate" },
                Some(s) => StoreError::Conflict {
                    what: format!("candidate {candidate} is {s}, not pending"),
                },
            });
        };
        sqlx::query("UPDATE jobs SET evaluations = evaluations + 1, updated_at = $1 WHERE id = $2")
            .bind(now)
            .bind(id::<D>(job))
            .execute(&mut *tx)
            .await?;
        let complete = Self::generation_complete(&mut tx, job, generation).await?;
        tx.commit().await?;
        Ok(MarkDoneOutcome {
            generation_complete: complete,
        })
    }

    pub(crate) async fn advance_generation(
        &self,
        job: JobId,
        encoded: &checks::EncodedAdvance<'_>,
        handout: Handout<'_>,
        now: i64,
    ) -> Result<(AdvanceOutcome, Vec<Option<Lease>>)> {
        let advance = encoded.advance;
        let mut tx = self.begin().await?;
        // The row lock (SQLite: the write lock) makes concurrent advances of
        // one job take turns; the second one then sees the first one's
        // version and gives up.
        let sql = format!(
            "SELECT status, version, generation, problem_hash, team_id, problem, problem_spec \
             FROM jobs WHERE id = $1{}",
            D::FOR_UPDATE
        );
        type Head<I> = (String, i64, i64, String, I, String, String);
        let row: Option<Head<D::Id>> = sqlx::query_as(&sql)
            .bind(id::<D>(job))
            .fetch_optional(&mut *tx)
            .await?;
        let (status, version, generation, problem_hash, team, problem, problem_spec) =
            row.ok_or(StoreError::NotFound { what: "job" })?;
        if version != advance.expected_version || generation != advance.expected_generation {
            return Err(StoreError::Conflict {
                what: format!(
                    "job {job} is at version {version} generation {generation}, \
                     not version {} generation {}",
                    advance.expected_version, advance.expected_generation
                ),
            });
        }
        let status = checks::advance_target(parse_status(&status)?, encoded.complete)?;
        if !Self::generation_complete(&mut tx, job, generation).await? {
            return Err(StoreError::GenerationIncomplete { generation });
        }
        let next_generation = if encoded.complete {
            generation
        } else {
            generation + 1
        };
        let swapped = sqlx::query(
            "UPDATE jobs SET generation = $1, version = version + 1, status = $2, \
             hypervolume = $3, updated_at = $4, best_objectives = $8 \
             WHERE id = $5 AND version = $6 AND generation = $7",
        )
        .bind(next_generation)
        .bind(status.as_str())
        .bind(advance.stats.hypervolume)
        .bind(now)
        .bind(id::<D>(job))
        .bind(version)
        .bind(generation)
        .bind(&encoded.best_objectives)
        .execute(&mut *tx)
        .await?;
        if D::rows_affected(&swapped) != 1 {
            return Err(StoreError::Conflict {
                what: format!("job {job} changed during the advance"),
            });
        }
        // In the same transaction as the version swap above: the state and
        // the version move together or not at all.
        sqlx::query("UPDATE job_states SET state = $1 WHERE job_id = $2")
            .bind(&advance.state)
            .bind(id::<D>(job))
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "INSERT INTO generations (job_id, generation, evaluations, hypervolume, \
             feasible_share, front, created_at, front_size) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(id::<D>(job))
        .bind(generation)
        .bind(advance.stats.evaluations)
        .bind(advance.stats.hypervolume)
        .bind(advance.stats.feasible_share)
        .bind(&encoded.front)
        .bind(now)
        .bind(encoded.front_size)
        .execute(&mut *tx)
        .await
        .map_err(taken_or_missing(|| format!("generation {generation} already has a history row"), "job"))?;
        let mut cached = 0;
        let mut complete = false;
        let mut leases = vec![None; handout.asks.len()];
        if !encoded.complete {
            let rows = checks::candidates(encoded.candidates, &problem_hash)?;
            let head = GenerationHead {
                job,
                team: typed::<D, _>("jobs.team_id", team)?,
                problem: &problem,
                problem_spec: &problem_spec,
                generation: next_generation,
                // A job paused meanwhile keeps its new generation pending.
                running: status == JobStatus::Running,
            };
            (cached, leases) = Self::write_generation(&mut tx, &head, &rows, handout, now).await?;
            complete = cached > 0 && Self::generation_complete(&mut tx, job, next_generation).await?;
        }
        tx.commit().await?;
        let outcome = AdvanceOutcome {
            version: version + 1,
            generation: next_generation,
            cached: stored_u64(cached)?,
            generation_complete: complete,
        };
        Ok((outcome, leases))
    }

    pub(crate) async fn history(&self, team: TeamId, job: JobId) -> Result<Vec<GenerationRecord>> {
        let rows = self.history_rows(team, job, HISTORY, "").await?;
        rows.into_iter().map(record_of).collect()
    }

    pub(crate) async fn history_summary(&self, team: TeamId, job: JobId) -> Result<Vec<GenerationSummary>> {
        let rows = self.history_rows(team, job, HISTORY_SUMMARY, "").await?;
        Ok(rows.into_iter().map(summary_of).collect())
    }

    pub(crate) async fn latest_generation(&self, team: TeamId, job: JobId) -> Result<Option<GenerationRecord>> {
        let mut rows = self.history_rows(team, job, HISTORY, " DESC LIMIT 1").await?;
        rows.pop().map(record_of).transpose()
    }

    pub(crate) async fn front(&self, team: TeamId, job: JobId) -> Result<Option<Value>> {
        let mut rows: Vec<(String,)> = self.history_rows(team, job, "front", " DESC LIMIT 1").await?;
        rows.pop().map(|(f,)| parse_json("front", &f)).transpose()
    }

    /// `columns` of the history rows of `team`'s job, by generation, the
    /// order followed by `tail`; `NotFound` for another team's job.
    async fn history_rows<R>(&self, team: TeamId, job: JobId, columns: &str, tail: &str) -> Result<Vec<R>>
    where
        R: for<'r> sqlx::FromRow<'r, <D::DB as sqlx::Database>::Row> + Send + Unpin,
    {
        let mut conn = self.read().await?;
        Self::job_exists(&mut conn, job, Some(team)).await?;
        let sql = format!("SELECT {columns} FROM generations WHERE job_id = $1 ORDER BY generation{tail}");
        Ok(sqlx::query_as(&sql).bind(id::<D>(job)).fetch_all(&mut *conn).await?)
    }

    /// `NotFound` unless the job exists (and is `team`'s, when given).
    async fn job_exists(conn: &mut Conn<D>, job: JobId, team: Option<TeamId>) -> Result<()> {
        let found: bool = sqlx::query_scalar(
            "SELECT EXISTS (SELECT 1 FROM jobs WHERE id = $1 AND ($2 IS NULL OR team_id = $2))",
        )
        .bind(id::<D>(job))
        .bind(team.map(id::<D>))
        .fetch_one(&mut *conn)
        .await?;
        if found {
            Ok(())
        } else {
            Err(StoreError::NotFound { what: "job" })
        }
    }

    /// Whether every candidate of the generation is done (walks
    /// `candidates_open`, which holds only the others).
    pub(crate) async fn generation_complete(conn: &mut Conn<D>, job: JobId, generation: i64) -> Result<bool> {
        let open: bool = sqlx::query_scalar(D::GENERATION_OPEN)
            .persistent(D::PREPARE_PARAMETER_SENSITIVE)
            .bind(id::<D>(job))
            .bind(generation)
            .fetch_one(&mut *conn)
            .await?;
        Ok(!open)
    }

    /// Writes a generation's candidates in their final state, one statement:
    /// answered from the evaluation cache (done), handed out to one of the
    /// `handout`'s waiting workers (leased, with its lease rows written here
    /// too), or pending. Returns how many came from the cache, counted into
    /// the job, and one lease answer per ask.
    async fn write_generation(
        tx: &mut Tx<D>,
        head: &GenerationHead<'_>,
        rows: &[EncodedCandidate],
        handout: Handout<'_>,
        now: i64,
    ) -> Result<(i64, Vec<Option<Lease>>)> {
        // The cache's answers for these decision vectors: only what the
        // job's own team or the fleet produced (the job's own team's rows
        // last: they win, see `cached_results`).
        let keys: Vec<&[u8]> = rows.iter().map(|c| &c.cache_key[..]).collect();
        let args = Args::<D>::new()
            .batch(vec![Column::Bytes(keys.clone())])?
            .bind(id::<D>(head.team))?;
        let hits: Vec<(Vec<u8>, String)> =
            sqlx::query_as_with(D::CACHE_HITS, args.0).fetch_all(&mut **tx).await?;
        let cached = cached_results(rows, hits);
        // The waiting workers that still exist are seen now.
        let known = Self::see_workers(tx, handout.asks, now).await?;
        let plan = plan_generation(head, cached, handout, &known, now);
        if !plan.shares.is_empty() {
            let leases: Vec<(LeaseId, WorkerId, usize)> = plan
                .shares
                .iter()
                .map(|(ask, lease, share)| (*lease, handout.asks[*ask].worker, share.len()))
                .collect();
            Self::insert_leases(tx, &leases, now, plan.expires_at).await?;
        }
        let args = Args::<D>::new()
            .bind(id::<D>(head.job))?
            .bind(head.generation)?
            .bind(now)?
            .batch(vec![
                Column::Ints(rows.iter().map(|c| c.id).collect()),
                Column::Texts(rows.iter().map(|c| c.x.as_str()).collect()),
                Column::Bytes(keys),
                Column::Texts((0..rows.len()).map(|r| plan.status(r)).collect()),
                Column::OptIds(plan.lease_of_row.iter().map(|l| l.map(|l| l.0)).collect()),
                Column::OptTexts(plan.cached.iter().map(|c| c.as_deref()).collect()),
            ])?;
        sqlx::query_with(D::INSERT_CANDIDATES, args.0)
            .execute(&mut **tx)
            .await
            .map_err(taken_or_missing(|| format!("a candidate id is already used in job {}", head.job), "job"))?;
        let hits = plan.cached_count();
        if hits > 0 {
            sqlx::query(
                "UPDATE jobs SET evaluations = evaluations + $1, cache_hits = cache_hits + $1 \
                 WHERE id = $2",
            )
            .bind(hits)
            .bind(id::<D>(head.job))
            .execute(&mut **tx)
            .await?;
        }
        let answers = handed_out(head, &plan, rows, handout.asks)?;
        Ok((hits, answers))
    }
}

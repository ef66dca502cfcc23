//! Leases: taking pending candidates (fairly, see `fair.rs`), extending,
//! releasing, expiring and purging leases.

use std::collections::{BTreeSet, HashMap};

use serde_json::Value;

use super::{count, id, typed, Args, Conn};
use crate::dialect::{shared_impl, Column};
use crate::error::taken_or_missing;
use crate::handout::{group_asks, initial_lease_answers, share_out};
use crate::stored::{parse_json, stored_u64, LeaseRow};
use crate::types::*;
use crate::{checks, fair, Result, StoreError};

/// A lease request moves its worker's `last_seen_at` only when it is older
/// than this [ms]. A worker that leases and reports in a tight loop is seen
/// by its reports (and heartbeats) anyway; on PostgreSQL, writing its row in
/// every lease transaction made each lease wait for the worker's report in
/// flight to commit, and that report for the lease
/// (`docs/service-performance.md`, "Small batches on PostgreSQL"). A
/// sighting is used against windows of tens of seconds (lost workers).
pub(crate) const LEASE_SIGHTING_MS: i64 = 1_000;

/// The batch of lease rows (id, worker, number of candidates).
fn lease_columns(leases: &[(LeaseId, WorkerId, usize)]) -> Vec<Column<'static>> {
    vec![
        Column::Ids(leases.iter().map(|l| l.0 .0).collect()),
        Column::Ids(leases.iter().map(|l| l.1 .0).collect()),
        Column::Ints(leases.iter().map(|l| count(l.2)).collect()),
    ]
}

/// A lease and the worker that says it holds it.
pub(crate) type Held = (LeaseId, WorkerId);

/// A picked candidate: (job, candidate id, generation, x).
type Pick = (JobId, i64, i64, String);

/// The lease a call that serves one ask writes with its pick, where the
/// dialect has `PICK_LEASING`.
struct DirectLease {
    lease: LeaseId,
    worker: WorkerId,
    now: i64,
    expires_at: i64,
}

shared_impl! {
    /// One ask of `lease_many`.
    pub(crate) async fn lease_batch(
        &self,
        ask: LeaseAsk,
        lease_ms: i64,
        now: i64,
    ) -> Result<Option<Lease>> {
        self.lease_many(std::slice::from_ref(&ask), lease_ms, now)
            .await?
            .pop()
            .unwrap_or(Ok(None))
    }

    /// Serves many asks in one transaction (one commit, a handful of
    /// statements however many asks): the asks of one group (same team
    /// scope and problems) share one pick of pending candidates, handed out
    /// in ask order. On PostgreSQL rows another transaction (another
    /// coordinator) is leasing right now are skipped, not waited for.
    pub(crate) async fn lease_many(
        &self,
        asks: &[LeaseAsk],
        lease_ms: i64,
        now: i64,
    ) -> Result<Vec<Result<Option<Lease>>>> {
        for ask in asks {
            checks::lease_request(ask.max_n, lease_ms)?;
        }
        let expires_at = now.saturating_add(lease_ms);
        let mut tx = self.begin_lease().await?;
        // Every asking worker is seen now; unknown ones get NotFound.
        let known = Self::see_workers(&mut tx, asks, now).await?;

        // Per share: (ask index, its picks).
        let mut shares: Vec<(usize, Vec<Pick>)> = Vec::new();
        // Candidates this call has picked so far, by job: leased by the end
        // of it, so in flight for the fair share and not to be picked again
        // by a later group (PostgreSQL's SKIP LOCKED does not skip the rows
        // this transaction locked itself).
        let mut taken: HashMap<JobId, BTreeSet<i64>> = HashMap::new();
        // The problem and spec (as stored) of every job picked from.
        let mut specs: HashMap<JobId, (String, String)> = HashMap::new();
        // A call for one ask may pick and lease in one statement: its lease
        // id is chosen before the pick.
        let direct = match (D::PICK_LEASING, asks, known.as_slice()) {
            (Some(_), [ask], [true]) => Some(DirectLease {
                lease: LeaseId::new_random(),
                worker: ask.worker,
                now,
                expires_at,
            }),
            _ => None,
        };
        let mut leased_directly = None;
        for group in group_asks(asks, &known) {
            let first = &asks[group[0].0];
            let need: u64 = group
                .iter()
                .map(|&(_, n)| n as u64)
                .fold(0u64, u64::saturating_add);
            let (picks, leased) =
                Self::pick(&mut tx, first, need, &mut taken, &mut specs, direct.as_ref()).await?;
            leased_directly = leased_directly.or(leased);
            shares.extend(share_out(&group, picks));
        }
        let mut answers = initial_lease_answers(&known);
        if shares.is_empty() {
            tx.commit().await?;
            return Ok(answers);
        }
        let leases: Vec<LeaseId> = match leased_directly {
            // The one ask's lease, written with the pick.
            Some(lease) if shares.len() == 1 => vec![lease],
            Some(_) => {
                return Err(StoreError::Conflict {
                    what: "one ask's pick shared out to several".into(),
                })
            }
            None => {
                let leases: Vec<LeaseId> = shares.iter().map(|_| LeaseId::new_random()).collect();
                Self::mark_leased(&mut tx, asks, &shares, &leases, now, expires_at).await?;
                leases
            }
        };
        tx.commit().await?;

        let mut parsed: HashMap<JobId, (String, Value)> = HashMap::with_capacity(specs.len());
        for (job, (problem, spec)) in specs {
            parsed.insert(job, (problem, parse_json("problem_spec", &spec)?));
        }
        for ((ask, share), lease) in shares.into_iter().zip(leases) {
            let mut items = Vec::with_capacity(share.len());
            for (job, candidate, generation, x) in share {
                let (problem, spec) = parsed.get(&job).ok_or_else(|| {
                    StoreError::Corrupt(format!("leased candidate of no job {job}"))
                })?;
                items.push(LeasedCandidate {
                    job_id: job,
                    candidate_id: stored_u64(candidate)?,
                    generation,
                    problem: problem.clone(),
                    problem_spec: spec.clone(),
                    x_json: x,
                });
            }
            answers[ask] = Ok(Some(Lease {
                id: lease,
                worker_id: asks[ask].worker,
                expires_at,
                items,
            }));
        }
        Ok(answers)
    }

    /// Marks every picked candidate leased and writes every lease: a
    /// statement each, or one for both where the dialect has
    /// `MARK_LEASED_WRITING_LEASES`.
    async fn mark_leased(
        tx: &mut Conn<D>,
        asks: &[LeaseAsk],
        shares: &[(usize, Vec<Pick>)],
        leases: &[LeaseId],
        now: i64,
        expires_at: i64,
    ) -> Result<()> {
        let (mut job_ids, mut candidate_ids, mut lease_ids) = (Vec::new(), Vec::new(), Vec::new());
        let mut rows = Vec::with_capacity(shares.len());
        for ((ask, share), lease) in shares.iter().zip(leases) {
            for (job, candidate, ..) in share {
                job_ids.push(job.0);
                candidate_ids.push(*candidate);
                lease_ids.push(lease.0);
            }
            rows.push((*lease, asks[*ask].worker, share.len()));
        }
        let picked = job_ids.len() as u64;
        let marks = vec![
            Column::Ids(job_ids),
            Column::Ints(candidate_ids),
            Column::Ids(lease_ids),
        ];
        let marked = match D::MARK_LEASED_WRITING_LEASES {
            // One round trip for both (PostgreSQL).
            Some(sql) => {
                let args = Args::<D>::new()
                    .batch(marks)?
                    .batch(lease_columns(&rows))?
                    .bind(now)?
                    .bind(expires_at)?;
                sqlx::query_with(sql, args.0)
                    .execute(&mut *tx)
                    .await
                    .map_err(taken_or_missing(|| "lease id collision".to_owned(), "worker"))?
            }
            None => {
                let args = Args::<D>::new().batch(marks)?;
                let marked = sqlx::query_with(D::MARK_LEASED, args.0).execute(&mut *tx).await?;
                Self::insert_leases(tx, &rows, now, expires_at).await?;
                marked
            }
        };
        if D::rows_affected(&marked) != picked {
            // Cannot happen while this transaction holds the picked rows.
            return Err(StoreError::Conflict {
                what: "candidates changed while being leased".into(),
            });
        }
        Ok(())
    }

    /// Up to `need` pending candidates for the asks like `first`, shared
    /// between the running jobs that can serve them by the fair share, in
    /// lease order (job by job in the share's order, each in candidate
    /// order). Walks `candidates_open` of one job at a time in candidate
    /// order: no sort, however many candidates are pending. The problem and
    /// spec of each job picked from go into `specs`, read with the jobs:
    /// the lease needs no second look at them.
    async fn pick(
        tx: &mut Conn<D>,
        first: &LeaseAsk,
        need: u64,
        taken: &mut HashMap<JobId, BTreeSet<i64>>,
        specs: &mut HashMap<JobId, (String, String)>,
        direct: Option<&DirectLease>,
    ) -> Result<(Vec<Pick>, Option<LeaseId>)> {
        // The running jobs that can serve this group, least recently
        // served first (the fair share's tie-break, see `fair.rs`).
        let args = Args::<D>::new()
            .batch(vec![Column::Texts(first.problems.iter().map(String::as_str).collect())])?
            .bind(first.team.map(id::<D>))?;
        type Eligible<I> = (I, i64, I, i64, String, String);
        let rows: Vec<Eligible<D::Id>> =
            sqlx::query_as_with(D::ELIGIBLE_JOBS, args.0).fetch_all(&mut *tx).await?;
        if rows.is_empty() {
            return Ok((Vec::new(), None));
        }
        let mut jobs: Vec<(JobId, i64, TeamId, i64)> = Vec::with_capacity(rows.len());
        let mut about: Vec<(String, String)> = Vec::with_capacity(rows.len());
        for (job, generation, team, weight, problem, spec) in rows {
            jobs.push((typed::<D, _>("jobs.id", job)?, generation, typed::<D, _>("jobs.team_id", team)?, weight));
            about.push((problem, spec));
        }
        // What is in flight matters only when there is a choice.
        let mut leased: HashMap<JobId, i64> = HashMap::new();
        if jobs.len() > 1 {
            let args = Args::<D>::new().batch(vec![
                Column::Ids(jobs.iter().map(|j| j.0 .0).collect()),
                Column::Ints(jobs.iter().map(|j| j.1).collect()),
            ])?;
            let rows: Vec<(D::Id, i64)> = sqlx::query_as_with(D::IN_FLIGHT, args.0)
                .persistent(D::PREPARE_PARAMETER_SENSITIVE)
                .fetch_all(&mut *tx)
                .await?;
            for (job, n) in rows {
                leased.insert(typed::<D, _>("jobs.id", job)?, n);
            }
        }
        let contenders: Vec<fair::Contender> = jobs
            .iter()
            .map(|(job, _, team, weight)| fair::Contender {
                team: *team,
                weight: u64::try_from(*weight).unwrap_or(1).max(1),
                in_flight: u64::try_from(leased.get(job).copied().unwrap_or(0)).unwrap_or(0)
                    + taken.get(job).map_or(0, |t| t.len() as u64),
                open: true,
            })
            .collect();
        let mut picked: Vec<(usize, i64, String)> = Vec::new();
        // The lease written with its pick, if any.
        let mut written_lease: Option<LeaseId> = None;
        let mut picker = fair::Picker::new(contenders, need);
        while let Some(round) = picker.round() {
            for (k, n) in round {
                let (job, generation, ..) = jobs[k];
                let skip = taken.get(&job).map_or(0, BTreeSet::len);
                let limit = count(usize::try_from(n).unwrap_or(usize::MAX)).saturating_add(count(skip));
                // One job and one ask: its one round picks and leases at once
                // (a single contender is served in a single round, and with
                // nothing taken before it every row picked is handed out).
                let leasing = direct.filter(|_| jobs.len() == 1 && skip == 0 && written_lease.is_none());
                let rows = Self::pick_rows(tx, job, generation, limit, leasing).await?;
                if let (Some(d), false) = (leasing, rows.is_empty()) {
                    written_lease = Some(d.lease);
                }
                let seen = taken.entry(job).or_default();
                let fresh: Vec<(i64, String)> = rows
                    .into_iter()
                    .filter(|(c, _)| !seen.contains(c))
                    .take(usize::try_from(n).unwrap_or(usize::MAX))
                    .collect();
                seen.extend(fresh.iter().map(|(c, _)| *c));
                picker.got(k, n, fresh.len() as u64);
                picked.extend(fresh.into_iter().map(|(c, x)| (k, c, x)));
            }
        }
        // Job by job (in the fair share's order), each in candidate order.
        picked.sort_by_key(|p| (p.0, p.1));
        for &(k, ..) in &picked {
            specs.entry(jobs[k].0).or_insert_with(|| std::mem::take(&mut about[k]));
        }
        let picks = picked
            .into_iter()
            .map(|(k, candidate, x)| (jobs[k].0, candidate, jobs[k].1, x))
            .collect();
        Ok((picks, written_lease))
    }

    /// `(candidate_id, x)` of up to `limit` pending candidates of `job`'s
    /// `generation`; with `leasing`, leased to that lease in the same
    /// statement (`Dialect::PICK_LEASING`).
    async fn pick_rows(
        tx: &mut Conn<D>,
        job: JobId,
        generation: i64,
        limit: i64,
        leasing: Option<&DirectLease>,
    ) -> Result<Vec<(i64, String)>> {
        let (sql, lease) = match (D::PICK_LEASING, leasing) {
            (Some(sql), Some(d)) => (sql, Some(d)),
            _ => (D::PICK, None),
        };
        let mut query = sqlx::query_as(sql)
            .persistent(D::PREPARE_PARAMETER_SENSITIVE)
            .bind(id::<D>(job))
            .bind(generation)
            .bind(limit);
        if let Some(d) = lease {
            query = query
                .bind(id::<D>(d.lease))
                .bind(id::<D>(d.worker))
                .bind(d.now)
                .bind(d.expires_at);
        }
        query
            .fetch_all(&mut *tx)
            .await
            .map_err(taken_or_missing(|| "lease id collision".to_owned(), "worker"))
    }

    /// Moves the deadline of `worker`'s lease to `until` if later (the
    /// caller checked the extension's length).
    pub(crate) async fn extend_lease(&self, (lease, worker): Held, until: i64, now: i64) -> Result<i64> {
        let mut tx = self.begin_lease().await?;
        // `lease_row` locks the row on PostgreSQL: every refusal rolls back
        // at once, or the lock would outlive this call until the pooled
        // connection is reused (sqlx only queues the rollback of a dropped
        // transaction), and expiry, which skips locked leases, would miss
        // this one meanwhile.
        let refusal = match Self::lease_row(&mut tx, lease).await? {
            Some(r) if r.worker_id == worker && r.is_expired(now) => Some(StoreError::LeaseExpired),
            Some(r) if r.worker_id == worker && !r.is_live(now) => Some(StoreError::LeaseNotHeld),
            Some(r) if r.worker_id == worker => None,
            _ => Some(StoreError::LeaseNotHeld),
        };
        if let Some(e) = refusal {
            tx.rollback().await?;
            return Err(e);
        }
        let expires_at: i64 = sqlx::query_scalar(D::EXTEND_LEASE)
            .bind(until)
            .bind(id::<D>(lease))
            .fetch_one(&mut *tx)
            .await?;
        Self::see_worker(&mut tx, worker, now).await?;
        tx.commit().await?;
        Ok(expires_at)
    }

    pub(crate) async fn release_lease(
        &self,
        lease: LeaseId,
        worker: WorkerId,
        now: i64,
    ) -> Result<u64> {
        let mut tx = self.begin_lease().await?;
        // Refusals roll back at once so no row lock is left behind (see extend_lease).
        match Self::lease_row(&mut tx, lease).await? {
            Some(r) if r.worker_id == worker => {
                if r.state != "active" {
                    tx.rollback().await?;
                    return Ok(0);
                }
            }
            _ => {
                tx.rollback().await?;
                return Err(StoreError::LeaseNotHeld);
            }
        }
        let released = Self::exec_id(
            &mut tx,
            "UPDATE candidates SET status = 'pending', lease_id = NULL \
             WHERE status = 'leased' AND lease_id = $1",
            lease,
        )
        .await?;
        Self::exec_id(&mut tx, "UPDATE leases SET state = 'released' WHERE id = $1", lease).await?;
        Self::see_worker(&mut tx, worker, now).await?;
        tx.commit().await?;
        Ok(released)
    }

    /// Expires the due leases and puts their candidates back to pending; on
    /// PostgreSQL leases locked by a report, a release or another
    /// coordinator's expiry are skipped, so each expired lease is counted by
    /// exactly one transaction.
    pub(crate) async fn expire_leases(&self, now: i64) -> Result<u64> {
        let mut tx = self.begin_lease().await?;
        let expired: Vec<D::Id> = sqlx::query_scalar(D::EXPIRE_LEASES)
            .persistent(D::PREPARE_PARAMETER_SENSITIVE)
            .bind(now)
            .fetch_all(&mut *tx)
            .await?;
        if expired.is_empty() {
            tx.commit().await?;
            return Ok(0);
        }
        let mut ids = Vec::with_capacity(expired.len());
        for lease in expired {
            ids.push(D::uuid("leases.id", lease)?);
        }
        let n = count(ids.len());
        let args = Args::<D>::new().batch(vec![Column::Ids(ids)])?;
        sqlx::query_with(D::RETURN_CANDIDATES, args.0)
            .persistent(D::PREPARE_PARAMETER_SENSITIVE)
            .execute(&mut *tx)
            .await?;
        sqlx::query("UPDATE counters SET value = value + $1 WHERE name = 'leases_expired'")
            .bind(n)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        stored_u64(n)
    }

    pub(crate) async fn purge_leases(&self, before: i64) -> Result<u64> {
        let mut w = self.begin_one().await?;
        let done = sqlx::query("DELETE FROM leases WHERE state <> 'active' AND created_at < $1")
            .bind(before)
            .execute(&mut *w)
            .await?;
        w.commit().await?;
        Ok(D::rows_affected(&done))
    }

    /// Writes active leases, one per (lease, worker, number of candidates).
    pub(crate) async fn insert_leases(
        tx: &mut Conn<D>,
        leases: &[(LeaseId, WorkerId, usize)],
        now: i64,
        expires_at: i64,
    ) -> Result<()> {
        let args = Args::<D>::new()
            .batch(lease_columns(leases))?
            .bind(now)?
            .bind(expires_at)?;
        sqlx::query_with(D::INSERT_LEASES, args.0)
            .execute(&mut *tx)
            .await
            .map_err(taken_or_missing(|| "lease id collision".to_owned(), "worker"))?;
        Ok(())
    }

    /// Marks the asking workers seen now, unless they were seen less than
    /// [`LEASE_SIGHTING_MS`] ago; which of them exist (one flag per ask).
    pub(crate) async fn see_workers(tx: &mut Conn<D>, asks: &[LeaseAsk], now: i64) -> Result<Vec<bool>> {
        if asks.is_empty() {
            return Ok(Vec::new());
        }
        let ids: Vec<uuid::Uuid> = asks.iter().map(|a| a.worker.0).collect();
        let args = Args::<D>::new()
            .bind(now)?
            .batch(vec![Column::Ids(ids.clone())])?
            .bind(LEASE_SIGHTING_MS)?;
        let seen: Vec<D::Id> = sqlx::query_scalar_with(D::SEE_WORKERS, args.0)
            .fetch_all(&mut *tx)
            .await?;
        let mut found = BTreeSet::new();
        for s in seen {
            found.insert(D::uuid("workers.id", s)?);
        }
        Ok(ids.iter().map(|id| found.contains(id)).collect())
    }

    /// A lease's holder, state and deadline (locked on PostgreSQL).
    pub(crate) async fn lease_row(tx: &mut Conn<D>, lease: LeaseId) -> Result<Option<LeaseRow>> {
        let row: Option<(D::Id, String, i64)> = sqlx::query_as(D::LEASE_ROW)
            .bind(id::<D>(lease))
            .fetch_optional(&mut *tx)
            .await?;
        row.map(|(worker, state, expires_at)| {
            Ok(LeaseRow {
                worker_id: typed::<D, _>("leases.worker_id", worker)?,
                worker_team: None,
                state,
                expires_at,
            })
        })
        .transpose()
    }
}

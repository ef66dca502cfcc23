//! Reports: decided one by one against one read of their leases and
//! candidates, the accepted ones written with one statement per table.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use super::{id, typed, Args, Conn};
use crate::checks::{self, EncodedResult};
use crate::dialect::{shared_impl, Column};
use crate::stored::LeaseRow;
use crate::types::*;
use crate::{Result, StoreError};

/// Why a report was refused, from the lease and the reported candidates as
/// they are now. `expired`: the lease ran out (whether or not
/// `expire_leases` has processed it yet).
pub(crate) fn refusal(
    lease: LeaseId,
    expired: bool,
    current: &[Option<(CandidateStatus, Option<LeaseId>)>],
) -> StoreError {
    let reported_before = current
        .iter()
        .any(|c| matches!(c, Some((CandidateStatus::Done, Some(l))) if *l == lease));
    if reported_before {
        StoreError::AlreadyReported
    } else if expired {
        StoreError::LeaseExpired
    } else {
        StoreError::LeaseNotHeld
    }
}

/// One report of a batch: its lease, the reporting worker, its results.
pub(crate) type BatchReport<'a> = (LeaseId, WorkerId, &'a [EncodedResult]);

/// A reported candidate as stored: status, lease, generation, cache key.
pub(crate) type SeenCandidate = (CandidateStatus, Option<LeaseId>, i64, Vec<u8>);

/// Each report of a `report_many` call encoded, or the error that keeps it
/// out of the batch.
pub(crate) fn encode_reports(reports: &[ReportAsk]) -> Vec<Result<Vec<EncodedResult>>> {
    reports.iter().map(|r| checks::report(&r.results)).collect()
}

/// The reports that encoded, as a batch.
pub(crate) fn valid_batch<'a>(
    reports: &[ReportAsk],
    encoded: &'a [Result<Vec<EncodedResult>>],
) -> Vec<BatchReport<'a>> {
    reports
        .iter()
        .zip(encoded)
        .filter_map(|(r, e)| Some((r.lease, r.worker, e.as_ref().ok()?.as_slice())))
        .collect()
}

/// The batch's answers back among the reports that did not encode, in
/// report order.
pub(crate) fn merge_answers(
    encoded: Vec<Result<Vec<EncodedResult>>>,
    outcomes: Vec<Result<ReportOutcome>>,
) -> Vec<Result<ReportOutcome>> {
    let mut outcomes = outcomes.into_iter();
    encoded
        .into_iter()
        .map(|e| match e {
            Ok(_) => outcomes.next().unwrap_or(Err(StoreError::LeaseNotHeld)),
            Err(e) => Err(e),
        })
        .collect()
}

/// The reports of a batch decided, in order, against the leases and
/// candidates as the batch's transaction read them (both engines; the
/// engine then writes the accepted ones set-wise). A report is accepted
/// when its lease is the worker's, live, and still holds every reported
/// candidate; an accepted report's candidates count as done for the reports
/// after it, so a duplicate within one batch is refused like a later one.
pub(crate) fn decide_reports(
    reports: &[BatchReport<'_>],
    leases: &HashMap<LeaseId, LeaseRow>,
    candidates: &mut HashMap<(JobId, i64), SeenCandidate>,
    now: i64,
) -> (Vec<Result<ReportOutcome>>, Vec<usize>) {
    let mut answers: Vec<Result<ReportOutcome>> = Vec::with_capacity(reports.len());
    let mut accepted: Vec<usize> = Vec::new();
    for (index, &(lease, worker, items)) in reports.iter().enumerate() {
        let Some(row) = leases.get(&lease).filter(|r| r.worker_id == worker) else {
            answers.push(Err(StoreError::LeaseNotHeld));
            continue;
        };
        let held = |e: &EncodedResult| {
            matches!(
                candidates.get(&(e.job_id, e.candidate_id)),
                Some((CandidateStatus::Leased, Some(l), ..)) if *l == lease
            )
        };
        if row.is_live(now) && items.iter().all(held) {
            for e in items {
                if let Some(c) = candidates.get_mut(&(e.job_id, e.candidate_id)) {
                    c.0 = CandidateStatus::Done;
                }
            }
            accepted.push(index);
            answers.push(Ok(ReportOutcome {
                accepted: items.len(),
                ..ReportOutcome::default()
            }));
        } else {
            let current: Vec<Option<(CandidateStatus, Option<LeaseId>)>> = items
                .iter()
                .map(|e| {
                    candidates
                        .get(&(e.job_id, e.candidate_id))
                        .map(|c| (c.0, c.1))
                })
                .collect();
            answers.push(Err(refusal(lease, row.is_expired(now), &current)));
        }
    }
    (answers, accepted)
}

/// What the accepted reports of a batch write, table by table.
pub(crate) struct BatchWrites<'a> {
    /// (job, candidate, result, lease) of every candidate now done.
    pub done: Vec<(JobId, i64, &'a str, LeaseId)>,
    /// (cache key, producing team, result) for the evaluation cache: the
    /// team of the worker that reported it (none for an ownerless worker).
    pub cache: Vec<(&'a [u8], TeamId, &'a str)>,
    /// Per job: results accepted, and the generations they belong to.
    pub per_job: BTreeMap<JobId, (i64, BTreeSet<i64>)>,
    /// Results accepted per worker.
    pub per_worker: BTreeMap<WorkerId, i64>,
    /// The accepted reports' leases, in report order.
    pub leases: Vec<LeaseId>,
}

pub(crate) fn batch_writes<'a>(
    reports: &[BatchReport<'a>],
    accepted: &[usize],
    leases: &HashMap<LeaseId, LeaseRow>,
    candidates: &'a HashMap<(JobId, i64), SeenCandidate>,
) -> Result<BatchWrites<'a>> {
    let mut w = BatchWrites {
        done: Vec::new(),
        cache: Vec::new(),
        per_job: BTreeMap::new(),
        per_worker: BTreeMap::new(),
        leases: Vec::with_capacity(accepted.len()),
    };
    for &index in accepted {
        let (lease, worker, items) = reports[index];
        let producer = leases.get(&lease).and_then(|l| l.worker_team);
        for e in items {
            let Some((_, _, generation, key)) = candidates.get(&(e.job_id, e.candidate_id)) else {
                return Err(StoreError::Corrupt("reported candidate vanished".into()));
            };
            w.done
                .push((e.job_id, e.candidate_id, e.result.as_str(), lease));
            if let Some(team) = producer {
                w.cache.push((key.as_slice(), team, e.result.as_str()));
            }
            let job = w.per_job.entry(e.job_id).or_default();
            job.0 += 1;
            job.1.insert(*generation);
        }
        *w.per_worker.entry(worker).or_default() += i64::try_from(items.len()).unwrap_or(i64::MAX);
        w.leases.push(lease);
    }
    Ok(w)
}

/// Completes the accepted answers: what each lease still holds, and each
/// finished generation told to the last report of the batch that touched it.
pub(crate) fn finish_answers(
    answers: &mut [Result<ReportOutcome>],
    reports: &[BatchReport<'_>],
    accepted: &[usize],
    candidates: &HashMap<(JobId, i64), SeenCandidate>,
    remaining: &HashMap<LeaseId, i64>,
    finished: Vec<(JobId, i64)>,
) {
    for &index in accepted {
        if let Ok(outcome) = &mut answers[index] {
            let left = remaining.get(&reports[index].0).copied().unwrap_or(0);
            outcome.remaining = usize::try_from(left).unwrap_or(0);
        }
    }
    for (job, generation) in finished {
        let last = accepted.iter().rev().copied().find(|&i| {
            reports[i].2.iter().any(|e| {
                e.job_id == job
                    && candidates
                        .get(&(e.job_id, e.candidate_id))
                        .is_some_and(|c| c.2 == generation)
            })
        });
        if let Some(Ok(outcome)) = last.map(|i| &mut answers[i]) {
            outcome.completed_generations.push((job, generation));
        }
    }
}

shared_impl! {
    /// One report (its results checked and encoded by the caller).
    pub(crate) async fn report(&self, report: BatchReport<'_>, now: i64) -> Result<ReportOutcome> {
        let mut tx = self.begin().await?;
        let mut answers = Self::report_batch_in(&mut tx, &[report], now).await?;
        tx.commit().await?;
        answers.pop().unwrap_or(Err(StoreError::LeaseNotHeld))
    }

    /// Many reports in one write transaction and a handful of statements
    /// (see `report_batch_in`); answers in report order. A report that does
    /// not validate is answered with its error and takes no part.
    pub(crate) async fn report_many(
        &self,
        reports: &[ReportAsk],
        now: i64,
    ) -> Result<Vec<Result<ReportOutcome>>> {
        let encoded = encode_reports(reports);
        let batch = valid_batch(reports, &encoded);
        let mut tx = self.begin().await?;
        let outcomes = Self::report_batch_in(&mut tx, &batch, now).await?;
        tx.commit().await?;
        Ok(merge_answers(encoded, outcomes))
    }

    /// Reports decided and written together in `tx`, in order against one
    /// read of their leases and candidates ([`decide_reports`]); the
    /// accepted ones are written with one statement per table. Refused
    /// reports write nothing.
    ///
    /// The leases are read first, in id order, locked on PostgreSQL: that
    /// orders each report against expiry, release, a heartbeat and a
    /// duplicate of it, and two batches never wait on each other in a
    /// cycle. The job rows are written last, just before the completeness
    /// check: the last report of a generation must see every other one done
    /// (SQLite's single writer gives that anyway), and PostgreSQL's job row
    /// lock is then held only from there to the commit (taken per report,
    /// it queued a herd's reports behind one another).
    async fn report_batch_in(
        tx: &mut Conn<D>,
        reports: &[BatchReport<'_>],
        now: i64,
    ) -> Result<Vec<Result<ReportOutcome>>> {
        if reports.is_empty() {
            return Ok(Vec::new());
        }
        // The leases.
        let args = Args::<D>::new().batch(vec![Column::Ids(reports.iter().map(|r| r.0 .0).collect())])?;
        type LeaseRead<I> = (I, I, Option<I>, String, i64);
        let rows: Vec<LeaseRead<D::Id>> =
            sqlx::query_as_with(D::REPORT_LEASES, args.0).fetch_all(&mut *tx).await?;
        let mut leases: HashMap<LeaseId, LeaseRow> = HashMap::with_capacity(rows.len());
        for (lease, worker, team, state, expires_at) in rows {
            leases.insert(
                typed::<D, _>("leases.id", lease)?,
                LeaseRow {
                    worker_id: typed::<D, _>("leases.worker_id", worker)?,
                    worker_team: team.map(|t| typed::<D, _>("workers.team_id", t)).transpose()?,
                    state,
                    expires_at,
                },
            );
        }
        // The reported candidates as they are now.
        let (job_ids, cids): (Vec<uuid::Uuid>, Vec<i64>) = reports
            .iter()
            .flat_map(|r| r.2.iter().map(|e| (e.job_id.0, e.candidate_id)))
            .unzip();
        let args = Args::<D>::new().batch(vec![Column::Ids(job_ids), Column::Ints(cids)])?;
        /// (job, candidate, status, lease, generation, cache key) as stored.
        type Row<I> = (I, i64, String, Option<I>, i64, Vec<u8>);
        let rows: Vec<Row<D::Id>> = sqlx::query_as_with(D::REPORTED_CANDIDATES, args.0)
            .persistent(D::PREPARE_PARAMETER_SENSITIVE)
            .fetch_all(&mut *tx)
            .await?;
        let mut candidates: HashMap<(JobId, i64), SeenCandidate> = HashMap::with_capacity(rows.len());
        for (job, candidate, status, lease, generation, key) in rows {
            let lease = lease.map(|l| typed::<D, _>("candidates.lease_id", l)).transpose()?;
            candidates.insert(
                (typed::<D, _>("candidates.job_id", job)?, candidate),
                (CandidateStatus::parse(&status)?, lease, generation, key),
            );
        }
        let (mut answers, accepted) = decide_reports(reports, &leases, &mut candidates, now);
        if accepted.is_empty() {
            return Ok(answers);
        }
        let mut writes = batch_writes(reports, &accepted, &leases, &candidates)?;
        // Fenced write: only candidates still leased under the reported lease.
        let done = vec![
            Column::Ids(writes.done.iter().map(|d| d.0 .0).collect()),
            Column::Ints(writes.done.iter().map(|d| d.1).collect()),
            Column::Texts(writes.done.iter().map(|d| d.2).collect()),
            Column::Ids(writes.done.iter().map(|d| d.3 .0).collect()),
        ];
        // Sorted keys: two batches of the same vectors lock cache keys in one order.
        writes
            .cache
            .sort_unstable_by(|a, b| a.0.cmp(b.0).then(a.1.cmp(&b.1)));
        let cache = vec![
            Column::Bytes(writes.cache.iter().map(|c| c.0).collect()),
            Column::Ids(writes.cache.iter().map(|c| c.1 .0).collect()),
            Column::Texts(writes.cache.iter().map(|c| c.2).collect()),
        ];
        let counts = vec![
            Column::Ids(writes.per_worker.keys().map(|w| w.0).collect()),
            Column::Ints(writes.per_worker.values().copied().collect()),
        ];
        let updated = match D::MARK_REPORTED_CACHING_COUNTING {
            // One round trip for the three (PostgreSQL).
            Some(sql) => {
                let args = Args::<D>::new().bind(now)?.batch(done)?.batch(cache)?.batch(counts)?;
                sqlx::query_with(sql, args.0)
                    .persistent(D::PREPARE_PARAMETER_SENSITIVE)
                    .execute(&mut *tx)
                    .await?
            }
            None => {
                let args = Args::<D>::new().bind(now)?.batch(done)?;
                let updated = sqlx::query_with(D::MARK_REPORTED, args.0)
                    .persistent(D::PREPARE_PARAMETER_SENSITIVE)
                    .execute(&mut *tx)
                    .await?;
                let args = Args::<D>::new().batch(cache)?.bind(now)?;
                sqlx::query_with(D::INSERT_CACHE, args.0).execute(&mut *tx).await?;
                let args = Args::<D>::new().bind(now)?.batch(counts)?;
                sqlx::query_with(D::COUNT_WORKERS, args.0)
                    .persistent(D::PREPARE_PARAMETER_SENSITIVE)
                    .execute(&mut *tx)
                    .await?;
                updated
            }
        };
        if D::rows_affected(&updated) != writes.done.len() as u64 {
            // Cannot happen while this transaction holds the leases.
            return Err(StoreError::Conflict {
                what: "candidates changed while a report was written".into(),
            });
        }
        // What each accepted lease still holds; the emptied ones are completed.
        // (PostgreSQL completes them in the same statement.)
        let args = Args::<D>::new().batch(vec![Column::Ids(writes.leases.iter().map(|l| l.0).collect())])?;
        let sql = D::LEASES_LEFT_COMPLETING.unwrap_or(D::LEASES_LEFT);
        let left: Vec<(D::Id, i64)> = sqlx::query_as_with(sql, args.0).fetch_all(&mut *tx).await?;
        let mut remaining: HashMap<LeaseId, i64> = HashMap::with_capacity(left.len());
        for (lease, n) in left {
            remaining.insert(typed::<D, _>("candidates.lease_id", lease)?, n);
        }
        if D::LEASES_LEFT_COMPLETING.is_none() {
            let emptied: Vec<uuid::Uuid> = writes
                .leases
                .iter()
                .filter(|l| !remaining.contains_key(*l))
                .map(|l| l.0)
                .collect();
            let args = Args::<D>::new().batch(vec![Column::Ids(emptied)])?;
            sqlx::query_with(D::COMPLETE_LEASES, args.0).execute(&mut *tx).await?;
        }
        // The job rows last (see above), in id order.
        for (job, (n, _)) in &writes.per_job {
            sqlx::query("UPDATE jobs SET evaluations = evaluations + $1, updated_at = $2 WHERE id = $3")
                .bind(n)
                .bind(now)
                .bind(id::<D>(*job))
                .execute(&mut *tx)
                .await?;
        }
        // Generations this batch finished.
        let mut finished: Vec<(JobId, i64)> = Vec::new();
        for (job, (_, generations)) in &writes.per_job {
            for &generation in generations {
                if Self::generation_complete(tx, *job, generation).await? {
                    finished.push((*job, generation));
                }
            }
        }
        finish_answers(&mut answers, reports, &accepted, &candidates, &remaining, finished);
        Ok(answers)
    }
}

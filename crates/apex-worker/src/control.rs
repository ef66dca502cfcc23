//! The worker's control loop: one task that asks for leases, feeds their
//! candidates to the evaluation threads, heartbeats, and hands finished
//! leases to report tasks.
//!
//! It is pipelined so that the threads never wait on the network:
//! - the next lease is asked for while the leases in hand are evaluated,
//!   once fewer than half a lease's worth of their candidates are still
//!   waiting for a thread (so a worker holds at most about one lease more
//!   than it is running, two when its leases are cheaper than a round trip,
//!   and a generation's tail is not hoarded);
//! - when a lease's work takes the threads less time than a lease takes to
//!   arrive (cheap problems, small batches), a second request goes out
//!   beside the first ([`crate::lease_requests_wanted`]), so the worker is
//!   not paced by one lease round trip after another;
//! - a finished lease is reported by a task of its own while the threads go
//!   on with the next candidates;
//! - the candidates of all leases in hand share one queue, so a thread that
//!   finishes early takes the next lease's first candidate instead of
//!   waiting for the slowest candidate of its own batch.
//!
//! Exactly-once is unchanged: each lease is reported at most once (by the
//! task that got it), a lease the coordinator stops extending is abandoned,
//! and on shutdown nothing new is asked for.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use apex_proto::{
    Heartbeat, HeartbeatAck, LeaseGrant, LeaseRequest, ReleaseRequest, WorkerRegistered,
    WorkerRegistration, MAX_LEASE_WAIT_MS,
};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::Instant;
use tracing::{debug, info, warn};
use uuid::Uuid;

use crate::backoff::Backoff;
use crate::batches::{Batches, Complete};
use crate::eval::{self, Finished, ProblemCache};
use crate::http::{Answer, CallError, Coordinators};
use crate::report::{self, ReportDone, ReportJob, ReportPolicy, Reported};
use crate::{is_auth, lease_size, WorkerConfig, WorkerError, WorkerStats, STOP_LEASE_PATIENCE};

/// A lease request in flight; it answers with its round trip's duration.
type LeaseCall = Pin<Box<dyn Future<Output = (Duration, Result<Answer, CallError>)> + Send>>;

pub(crate) struct Worker {
    pub(crate) cfg: WorkerConfig,
    pub(crate) coord: Arc<Coordinators>,
    pub(crate) worker_id: Option<Uuid>,
    pub(crate) heartbeat_every: Duration,
    pub(crate) pool: Arc<rayon::ThreadPool>,
    pub(crate) cache: Arc<ProblemCache>,
    pub(crate) stats: WorkerStats,
    /// Measured evaluation time per candidate and thread [s] (a running mean).
    pub(crate) seconds_per_candidate: Option<f64>,
    /// How long a granted lease request took [s] ([`crate::next_lease_round_trip`]).
    pub(crate) lease_round_trip_s: Option<f64>,
    pub(crate) stop: watch::Receiver<bool>,
    pub(crate) backoff: Backoff,
}

enum LeaseOutcome {
    Grant(LeaseGrant),
    Empty,
    Unknown,
    Retry,
}

enum HeartbeatOutcome {
    /// Answered; these leases were not extended.
    Answered(Vec<Uuid>),
    Unknown,
    Failed,
}

/// The loop's state besides the worker itself.
struct Flow {
    batches: Batches,
    finished_tx: mpsc::UnboundedSender<Finished>,
    finished_rx: mpsc::UnboundedReceiver<Finished>,
    /// Lease requests in flight, oldest first (at most
    /// [`crate::MAX_LEASE_REQUESTS_IN_FLIGHT`]).
    lease_calls: Vec<LeaseCall>,
    /// No lease request before this (backoff after a failed one).
    next_lease_at: Instant,
    reports: JoinSet<ReportDone>,
    /// When the shutdown request was first seen.
    stop_seen: Option<Instant>,
    /// Shutdown's grace period ends here (set when shutdown finds leases in hand).
    grace_end: Option<Instant>,
    /// The grace period ran out: the leases in hand were told to stop.
    grace_over: bool,
}

/// The first of `calls` to answer, and its place (oldest first when several
/// are ready).
async fn first_answer(calls: &mut [LeaseCall]) -> (usize, (Duration, Result<Answer, CallError>)) {
    std::future::poll_fn(|cx| {
        for (k, call) in calls.iter_mut().enumerate() {
            if let std::task::Poll::Ready(answer) = call.as_mut().poll(cx) {
                return std::task::Poll::Ready((k, answer));
            }
        }
        std::task::Poll::Pending
    })
    .await
}

impl Worker {
    pub(crate) fn stopping(&self) -> bool {
        *self.stop.borrow()
    }

    /// Completes when shutdown is requested (at once if it already was).
    fn stopped(&self) -> impl Future<Output = ()> + 'static {
        let mut rx = self.stop.clone();
        async move {
            if rx.wait_for(|s| *s).await.is_err() {
                // The sender lives as long as `run`; never reached in practice.
                std::future::pending::<()>().await;
            }
        }
    }

    /// Sleeps `d`; `true` if shutdown was requested meanwhile.
    async fn sleep_or_stop(&self, d: Duration) -> bool {
        tokio::select! {
            () = tokio::time::sleep(d) => self.stopping(),
            () = self.stopped() => true,
        }
    }

    fn fail_over(&mut self) {
        if self.coord.fail_over() {
            self.stats.failovers += 1;
            info!(
                url = self.coord.url(),
                "failing over to the next coordinator"
            );
        }
    }

    /// After a transient failure: next coordinator, then a backoff delay.
    /// `true` if shutdown was requested meanwhile.
    async fn pause_after_failure(&mut self) -> bool {
        self.fail_over();
        let d = self.backoff.next_delay();
        self.sleep_or_stop(d).await
    }

    /// Writes the alive file (see [`WorkerConfig::alive_file`]); a failure
    /// is logged, never fatal.
    fn touch_alive(&self) {
        if let Some(path) = &self.cfg.alive_file {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            if let Err(e) = std::fs::write(path, format!("{now}\n")) {
                warn!(path = %path.display(), "cannot write the alive file: {e}");
            }
        }
    }

    fn unauthorized(&self, status: u16, detail: String) -> WorkerError {
        WorkerError::Unauthorized {
            url: self.coord.url().to_string(),
            status,
            detail,
        }
    }

    /// Candidates the next lease request asks for.
    fn next_lease_size(&self) -> u32 {
        match self.cfg.batch_time {
            Some(target) => lease_size(
                target,
                self.cfg.threads,
                self.seconds_per_candidate,
                self.cfg.batch,
            ),
            None => self.cfg.batch,
        }
    }

    fn heartbeat_ticker(&self) -> tokio::time::Interval {
        let mut t =
            tokio::time::interval_at(Instant::now() + self.heartbeat_every, self.heartbeat_every);
        t.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        t
    }

    pub(crate) async fn run_loop(&mut self) -> Result<(), WorkerError> {
        let (finished_tx, finished_rx) = mpsc::unbounded_channel();
        let mut flow = Flow {
            batches: Batches::new(),
            finished_tx,
            finished_rx,
            lease_calls: Vec::new(),
            next_lease_at: Instant::now(),
            reports: JoinSet::new(),
            stop_seen: None,
            grace_end: None,
            grace_over: false,
        };
        let mut ticker = self.heartbeat_ticker();
        loop {
            if self.stopping() && flow.stop_seen.is_none() {
                let now = Instant::now();
                flow.stop_seen = Some(now);
                if !flow.batches.is_empty() {
                    info!(grace = ?self.cfg.shutdown_grace, "shutdown: finishing the leases in hand");
                    flow.grace_end = Some(now + self.cfg.shutdown_grace);
                }
            }
            let stopping = flow.stop_seen.is_some();
            if stopping
                && flow.batches.is_empty()
                && flow.lease_calls.is_empty()
                && flow.reports.is_empty()
            {
                return Ok(());
            }
            if self.worker_id.is_none() {
                if stopping {
                    // Nothing can be asked for; what is in hand was granted
                    // to a registration the coordinator has forgotten.
                    flow.batches.abort_all();
                } else if flow.batches.is_empty() && flow.lease_calls.is_empty() {
                    self.touch_alive();
                    self.register().await?;
                    ticker = self.heartbeat_ticker();
                    continue;
                }
            }
            self.maybe_ask_for_lease(&mut flow);
            let patience_end = flow
                .stop_seen
                .map(|t| t + self.cfg.shutdown_grace.min(STOP_LEASE_PATIENCE));
            let lease_in_flight = !flow.lease_calls.is_empty();
            let next_lease_at = flow.next_lease_at;
            let backing_off = !stopping && !lease_in_flight && next_lease_at > Instant::now();
            let grace_end = flow.grace_end.filter(|_| !flow.grace_over);
            let stopped = self.stopped();
            tokio::select! {
                Some(f) = flow.finished_rx.recv() => {
                    if let Some(done) = flow.batches.finish(f) {
                        self.on_complete(done, &mut flow).await?;
                    }
                }
                (k, (took, answer)) = first_answer(&mut flow.lease_calls), if lease_in_flight => {
                    drop(flow.lease_calls.remove(k));
                    self.on_lease_answer(answer, took, &mut flow).await?;
                }
                () = async { tokio::time::sleep_until(patience_end.expect("guarded")).await },
                    if lease_in_flight && patience_end.is_some() => {
                    // The coordinator had nothing to give in time: cut the long-polls short.
                    flow.lease_calls.clear();
                }
                () = tokio::time::sleep_until(next_lease_at), if backing_off => {}
                () = async { tokio::time::sleep_until(grace_end.expect("guarded")).await },
                    if grace_end.is_some() => {
                    warn!("grace period over: reporting what is done, releasing the rest");
                    flow.grace_over = true;
                    flow.batches.abort_all();
                }
                Some(joined) = flow.reports.join_next(), if !flow.reports.is_empty() => {
                    if let Ok(done) = joined {
                        self.count_report(done)?;
                    }
                }
                _ = ticker.tick() => {
                    self.touch_alive();
                    self.heartbeat_in_hand(&mut flow).await?;
                }
                () = stopped, if !stopping => {
                    info!("shutdown requested: no new leases");
                }
            }
        }
    }

    /// Starts a lease request if one is wanted: fewer in flight than
    /// [`crate::lease_requests_wanted`] says, not shutting down, not backing
    /// off, and fewer than half a lease of candidates left waiting for a
    /// thread.
    fn maybe_ask_for_lease(&mut self, flow: &mut Flow) {
        let Some(worker_id) = self.worker_id else {
            return;
        };
        if flow.stop_seen.is_some() || Instant::now() < flow.next_lease_at {
            return;
        }
        let max_candidates = self.next_lease_size();
        let wanted = crate::lease_requests_wanted(
            max_candidates,
            self.cfg.threads,
            self.seconds_per_candidate,
            self.lease_round_trip_s,
        );
        if flow.lease_calls.len() >= wanted {
            return;
        }
        if flow.batches.unstarted() >= (max_candidates as usize).div_ceil(2).max(1) {
            return;
        }
        self.touch_alive();
        let wait_ms = (self.cfg.lease_wait.as_millis() as u64).min(MAX_LEASE_WAIT_MS);
        let body = LeaseRequest {
            max_candidates,
            wait_ms,
        };
        let path = format!("/workers/{worker_id}/lease");
        let timeout = self.cfg.request_timeout + Duration::from_millis(wait_ms);
        let coord = self.coord.clone();
        flow.lease_calls.push(Box::pin(async move {
            let sent = Instant::now();
            let answer = coord.post(&path, &body, timeout).await;
            (sent.elapsed(), answer)
        }));
    }

    /// What a lease request that took `took` answered.
    async fn on_lease_answer(
        &mut self,
        answer: Result<Answer, CallError>,
        took: Duration,
        flow: &mut Flow,
    ) -> Result<(), WorkerError> {
        match self.lease_outcome(answer)? {
            LeaseOutcome::Grant(grant) if flow.stop_seen.is_some() || self.stopping() => {
                // Granted after shutdown was asked for: not started, handed back.
                self.stats.leases += 1;
                if let Some(worker_id) = self.worker_id {
                    self.release(worker_id, grant.lease_id).await;
                }
            }
            LeaseOutcome::Grant(grant) => {
                let Some(worker_id) = self.worker_id else {
                    return Ok(());
                };
                self.stats.leases += 1;
                self.lease_round_trip_s =
                    Some(crate::next_lease_round_trip(self.lease_round_trip_s, took));
                debug!(lease_id = %grant.lease_id, candidates = grant.items.len(), "leased");
                let (slot, abort, unstarted) =
                    flow.batches
                        .hold(grant.lease_id, worker_id, grant.items.len());
                eval::queue_batch(
                    &self.pool,
                    self.cache.clone(),
                    slot,
                    grant.items,
                    abort,
                    unstarted,
                    flow.finished_tx.clone(),
                );
            }
            LeaseOutcome::Empty => {}
            LeaseOutcome::Unknown => self.forget_registration(),
            LeaseOutcome::Retry => {
                self.fail_over();
                flow.next_lease_at = Instant::now() + self.backoff.next_delay();
            }
        }
        Ok(())
    }

    fn lease_outcome(
        &mut self,
        attempt: Result<Answer, CallError>,
    ) -> Result<LeaseOutcome, WorkerError> {
        match attempt {
            Ok(answer) if answer.status == 204 || answer.body.is_empty() => {
                self.backoff.reset();
                Ok(LeaseOutcome::Empty)
            }
            Ok(answer) => match answer.json::<LeaseGrant>() {
                Ok(grant) => {
                    self.backoff.reset();
                    if grant.items.is_empty() {
                        Ok(LeaseOutcome::Empty)
                    } else {
                        Ok(LeaseOutcome::Grant(grant))
                    }
                }
                Err(e) => {
                    warn!("lease: {e}");
                    Ok(LeaseOutcome::Retry)
                }
            },
            Err(CallError::Refused { status: 404, .. }) => Ok(LeaseOutcome::Unknown),
            // The one 409 of a lease: this worker's evaluations are of another
            // version than the coordinator's jobs; asking again will not help.
            Err(CallError::Refused {
                status: 409,
                detail,
            }) => Err(WorkerError::EvaluationVersion {
                url: self.coord.url().to_string(),
                detail,
            }),
            Err(CallError::Refused { status, detail }) if is_auth(status) => {
                Err(self.unauthorized(status, detail))
            }
            Err(e) => {
                warn!("lease request failed, will retry: {e}");
                Ok(LeaseOutcome::Retry)
            }
        }
    }

    /// A lease whose candidates are all back: reported by a task of its own;
    /// after shutdown's grace period, what was done is reported at once and
    /// the lease released.
    async fn on_complete(&mut self, done: Complete, flow: &mut Flow) -> Result<(), WorkerError> {
        let evaluated = done.results.len();
        self.stats.evaluations += evaluated as u64;
        if evaluated == done.leased {
            if let Some(sample) = done.seconds_per_candidate {
                self.seconds_per_candidate = Some(match self.seconds_per_candidate {
                    Some(previous) => 0.5 * (previous + sample),
                    None => sample,
                });
            }
        }
        if flow.grace_over {
            if !done.results.is_empty() {
                let job = ReportJob {
                    lease_id: done.lease_id,
                    worker_id: done.worker_id,
                    results: done.results,
                    deadline: Some(Instant::now() + Duration::from_secs(2)),
                };
                let reported = report::report(
                    self.coord.clone(),
                    job,
                    self.report_policy(),
                    self.stop.clone(),
                )
                .await;
                self.count_report(reported)?;
            }
            if evaluated < done.leased {
                self.release(done.worker_id, done.lease_id).await;
            }
            return Ok(());
        }
        if done.results.is_empty() {
            return Ok(());
        }
        let job = ReportJob {
            lease_id: done.lease_id,
            worker_id: done.worker_id,
            results: done.results,
            deadline: flow.grace_end,
        };
        flow.reports.spawn(report::report(
            self.coord.clone(),
            job,
            self.report_policy(),
            self.stop.clone(),
        ));
        Ok(())
    }

    fn report_policy(&self) -> ReportPolicy {
        ReportPolicy {
            backoff: Backoff::new(self.cfg.backoff_min, self.cfg.backoff_max),
            request_timeout: self.cfg.request_timeout,
            shutdown_grace: self.cfg.shutdown_grace,
        }
    }

    fn count_report(&mut self, done: ReportDone) -> Result<(), WorkerError> {
        self.stats.report_retries += done.retries;
        self.stats.failovers += done.failovers;
        match done.how {
            Reported::Accepted => {
                self.backoff.reset();
                self.stats.reports_accepted += 1;
                self.stats.results_accepted += done.results;
            }
            Reported::Refused => self.stats.reports_refused += 1,
            Reported::TimedOut => {}
            Reported::Unauthorized {
                url,
                status,
                detail,
            } => {
                return Err(WorkerError::Unauthorized {
                    url,
                    status,
                    detail,
                })
            }
        }
        Ok(())
    }

    /// Heartbeats with every lease in hand; a lease the coordinator did not
    /// extend is abandoned at once.
    async fn heartbeat_in_hand(&mut self, flow: &mut Flow) -> Result<(), WorkerError> {
        let Some(worker_id) = self.worker_id else {
            return Ok(());
        };
        match self.heartbeat(worker_id, flow.batches.lease_ids()).await? {
            HeartbeatOutcome::Answered(lost) => {
                for lease_id in lost {
                    if flow.batches.abandon(lease_id) {
                        warn!(%lease_id, "the coordinator no longer holds this lease: batch abandoned");
                        self.stats.leases_lost += 1;
                    }
                }
            }
            HeartbeatOutcome::Unknown => {
                for lease_id in flow.batches.lease_ids() {
                    warn!(%lease_id, "the coordinator no longer knows this worker: batch abandoned");
                    flow.batches.abandon(lease_id);
                    self.stats.leases_lost += 1;
                }
                self.forget_registration();
            }
            HeartbeatOutcome::Failed => {}
        }
        Ok(())
    }

    /// After a clean stop: removes this worker from the coordinator's list
    /// (best effort, one attempt of at most 5 s; a failure is logged and the
    /// coordinator shows the worker lost once its heartbeats stop).
    pub(crate) async fn deregister(&mut self) {
        let Some(id) = self.worker_id else { return };
        match self
            .coord
            .delete(&format!("/workers/{id}"), Duration::from_secs(5))
            .await
        {
            Ok(_) => {
                self.stats.deregistered = true;
                info!(worker_id = %id, "deregistered");
            }
            Err(e) => warn!(worker_id = %id, "could not deregister: {e:?}"),
        }
    }

    fn forget_registration(&mut self) {
        info!(
            url = self.coord.url(),
            "the coordinator does not know this worker: registering again"
        );
        self.worker_id = None;
    }

    /// Registers (retrying transient failures) unless shutdown comes first.
    async fn register(&mut self) -> Result<(), WorkerError> {
        let body = WorkerRegistration {
            name: self.cfg.name.clone(),
            problems: self.cfg.registry.names().to_vec(),
            threads: self.cfg.threads.min(u32::MAX as usize) as u32,
            worker_id: self.cfg.worker_id,
            evaluation_version: Some(apex_problems::EVALUATION_VERSION),
        };
        loop {
            if self.stopping() {
                return Ok(());
            }
            let attempt = tokio::select! {
                r = self.coord.post("/workers", &body, self.cfg.request_timeout) => Some(r),
                () = self.stopped() => None,
            };
            let Some(attempt) = attempt else {
                return Ok(());
            };
            let err = match attempt.and_then(|a| a.json::<WorkerRegistered>()) {
                Ok(reg) => {
                    self.worker_id = Some(reg.worker_id);
                    self.heartbeat_every = Duration::from_millis(reg.heartbeat_ms.max(50));
                    self.backoff.reset();
                    self.stats.registrations += 1;
                    info!(
                        url = self.coord.url(),
                        worker_id = %reg.worker_id,
                        heartbeat_ms = reg.heartbeat_ms,
                        lease_ms = reg.lease_ms,
                        "registered"
                    );
                    return Ok(());
                }
                Err(e) => e,
            };
            match err {
                CallError::Refused { status, detail } if is_auth(status) => {
                    return Err(self.unauthorized(status, detail))
                }
                CallError::Refused { status, detail } => {
                    return Err(WorkerError::Registration {
                        url: self.coord.url().to_string(),
                        status,
                        detail,
                    })
                }
                CallError::Transient(m) => {
                    warn!("registration failed, will retry: {m}");
                    if self.pause_after_failure().await {
                        return Ok(());
                    }
                }
            }
        }
    }

    /// Heartbeats, extending `leases`.
    async fn heartbeat(
        &mut self,
        worker_id: Uuid,
        leases: Vec<Uuid>,
    ) -> Result<HeartbeatOutcome, WorkerError> {
        let body = Heartbeat {
            lease_ids: leases.clone(),
        };
        let path = format!("/workers/{worker_id}/heartbeat");
        let timeout = self
            .heartbeat_every
            .clamp(Duration::from_secs(1), Duration::from_secs(10));
        match self
            .coord
            .post(&path, &body, timeout)
            .await
            .and_then(|a| a.json::<HeartbeatAck>())
        {
            Ok(ack) => {
                self.stats.heartbeats += 1;
                let lost = leases
                    .into_iter()
                    .filter(|l| !ack.extended.contains(l))
                    .collect();
                Ok(HeartbeatOutcome::Answered(lost))
            }
            Err(CallError::Refused { status: 404, .. }) => Ok(HeartbeatOutcome::Unknown),
            Err(CallError::Refused { status, detail }) if is_auth(status) => {
                Err(self.unauthorized(status, detail))
            }
            Err(e) => {
                warn!("heartbeat failed: {e}");
                self.fail_over();
                Ok(HeartbeatOutcome::Failed)
            }
        }
    }

    /// Hands a lease back (best effort, a few quick tries).
    async fn release(&mut self, worker_id: Uuid, lease_id: Uuid) {
        let body = ReleaseRequest { worker_id };
        let path = format!("/leases/{lease_id}/release");
        for _ in 0..3 {
            match self.coord.post(&path, &body, Duration::from_secs(2)).await {
                Ok(_) => {
                    self.stats.releases += 1;
                    info!(%lease_id, "lease released");
                    return;
                }
                Err(CallError::Refused { status, detail }) => {
                    info!(%lease_id, "release refused (HTTP {status}: {detail})");
                    return;
                }
                Err(CallError::Transient(m)) => {
                    warn!(%lease_id, "release failed: {m}");
                    self.fail_over();
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    }
}

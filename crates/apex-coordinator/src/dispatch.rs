//! Lease requests of many workers, served together.
//!
//! When a generation is written, every long-polling worker wakes at once. One
//! write transaction per worker would serialise them on the database (on
//! SQLite, one writer): the thousandth worker of a herd would wait for 999
//! transactions. Instead each lease request hands its ask to this
//! dispatcher, which takes every ask waiting at that moment and serves them
//! with one [`Store::lease_many`] call: one transaction, a few statements,
//! one commit. While one call runs, the next asks queue up and go together
//! in the following one, so the batch grows with the load by itself. On
//! PostgreSQL a second call may run beside the first
//! ([`Store::lease_calls_at_once`]): there one lease transaction is several
//! round trips to the server, and a worker with two lease requests in flight
//! would otherwise wait for one call after the other.

use std::sync::Arc;

use apex_store::{Lease, LeaseAsk, ReportAsk, ReportOutcome, Store, StoreError};
use tokio::sync::{mpsc, oneshot, Semaphore};

/// Most asks served by one store call.
const MAX_ASKS_PER_CALL: usize = 4096;

type Reply = oneshot::Sender<Result<Option<Lease>, StoreError>>;

/// Handle of the dispatcher task; cheap to clone. The task ends when the
/// last handle is dropped.
#[derive(Clone)]
pub struct LeaseDispatcher {
    tx: mpsc::UnboundedSender<(LeaseAsk, Reply)>,
}

impl LeaseDispatcher {
    /// Starts the dispatcher on the current tokio runtime.
    pub fn start(store: Store, lease_ms: i64) -> LeaseDispatcher {
        let (tx, rx) = mpsc::unbounded_channel();
        tokio::spawn(run(store, lease_ms, rx));
        LeaseDispatcher { tx }
    }

    /// What [`Store::lease_batch_for`] would answer, served together with
    /// whatever other asks are waiting.
    pub async fn lease(&self, ask: LeaseAsk) -> Result<Option<Lease>, StoreError> {
        let (reply, answer) = oneshot::channel();
        self.tx.send((ask, reply)).map_err(|_| stopped())?;
        answer.await.map_err(|_| stopped())?
    }
}

/// The dispatcher stops only with the server.
fn stopped() -> StoreError {
    StoreError::closed()
}

async fn run(store: Store, lease_ms: i64, mut rx: mpsc::UnboundedReceiver<(LeaseAsk, Reply)>) {
    // Calls in progress at most: one on SQLite, a few on PostgreSQL
    // (`Store::lease_calls_at_once`). The next call takes its asks only once
    // it may start, so asks that come while every call runs go together.
    let calls = Arc::new(Semaphore::new(store.lease_calls_at_once().max(1)));
    while let Some(first) = rx.recv().await {
        let Ok(call) = calls.clone().acquire_owned().await else {
            return;
        };
        let batch = with_waiting(first, &mut rx);
        let store = store.clone();
        tokio::spawn(async move {
            serve(&store, lease_ms, batch).await;
            drop(call);
        });
    }
}

/// `first` and whatever else is waiting in `rx` right now, at most
/// [`MAX_ASKS_PER_CALL`] in all.
fn with_waiting<T>(first: T, rx: &mut mpsc::UnboundedReceiver<T>) -> Vec<T> {
    let mut batch = vec![first];
    while batch.len() < MAX_ASKS_PER_CALL {
        match rx.try_recv() {
            Ok(next) => batch.push(next),
            Err(_) => break,
        }
    }
    batch
}

/// Each answer to its ask's request (a request that went away is not told).
fn send_each<T>(replies: Vec<oneshot::Sender<T>>, answers: Vec<T>) {
    for (reply, answer) in replies.into_iter().zip(answers) {
        let _ = reply.send(answer);
    }
}

/// Serves one batch of asks with one store call.
async fn serve(store: &Store, lease_ms: i64, mut batch: Vec<(LeaseAsk, Reply)>) {
    // Asks whose request has gone away (client disconnected) are dropped
    // before they take candidates nobody would evaluate.
    batch.retain(|(_, reply)| !reply.is_closed());
    if batch.is_empty() {
        return;
    }
    let (asks, replies): (Vec<LeaseAsk>, Vec<Reply>) = batch.into_iter().unzip();
    match store.lease_many(&asks, lease_ms, crate::now_ms()).await {
        Ok(answers) => send_each(replies, answers),
        // The call as a whole failed (database unavailable, a bad ask):
        // serve each alone, so that each gets its own answer.
        Err(_) => {
            for (ask, reply) in asks.into_iter().zip(replies) {
                let answer = store
                    .lease_batch_for(
                        ask.worker,
                        ask.team,
                        ask.max_n,
                        lease_ms,
                        &ask.problems,
                        crate::now_ms(),
                    )
                    .await;
                let _ = reply.send(answer);
            }
        }
    }
}

type ReportReply = oneshot::Sender<Result<ReportOutcome, StoreError>>;

/// The same for reports: every report waiting at that moment goes into one
/// transaction ([`Store::report_many`]: the reports decided one by one, the
/// accepted ones written with a statement per table). On SQLite that spares
/// the single writer a transaction per report; on PostgreSQL it spares a
/// herd's reports of one job from queueing, one commit after another, on
/// the job row's lock.
#[derive(Clone)]
pub struct ReportDispatcher {
    tx: mpsc::UnboundedSender<(ReportAsk, ReportReply)>,
}

impl ReportDispatcher {
    pub fn start(store: Store) -> ReportDispatcher {
        let (tx, rx) = mpsc::unbounded_channel();
        tokio::spawn(run_reports(store, rx));
        ReportDispatcher { tx }
    }

    /// What [`Store::report`] would answer.
    pub async fn report(&self, ask: ReportAsk) -> Result<ReportOutcome, StoreError> {
        let (reply, answer) = oneshot::channel();
        self.tx.send((ask, reply)).map_err(|_| stopped())?;
        answer.await.map_err(|_| stopped())?
    }
}

async fn run_reports(store: Store, mut rx: mpsc::UnboundedReceiver<(ReportAsk, ReportReply)>) {
    while let Some(first) = rx.recv().await {
        let batch = with_waiting(first, &mut rx);
        let (asks, replies): (Vec<ReportAsk>, Vec<ReportReply>) = batch.into_iter().unzip();
        match store.report_many(&asks, crate::now_ms()).await {
            Ok(answers) => send_each(replies, answers),
            Err(_) => {
                for (ask, reply) in asks.into_iter().zip(replies) {
                    let answer = store
                        .report(ask.lease, ask.worker, &ask.results, crate::now_ms())
                        .await;
                    let _ = reply.send(answer);
                }
            }
        }
    }
}

//! # apex-worker — evaluates candidates for an Apex coordinator
//!
//! A worker registers with a coordinator (REST API v1, see `apex-proto`),
//! then loops: lease a batch of candidates (long-polling), evaluate them in
//! parallel on its own rayon pool, report the results, repeat. While a batch
//! runs it heartbeats on the interval the coordinator gave, which extends the
//! lease. The loop is pipelined (`control.rs`): the next lease is asked for
//! while the last is evaluated, and reports travel while the threads go on.
//!
//! Failures it rides out:
//! - **Unreachable coordinator or a 5xx answer**: retried with exponential
//!   backoff and jitter (100 ms → 5 s by default), moving on to the next
//!   coordinator URL each time when several are given. A coordinator that does
//!   not know the worker (404 on lease or heartbeat) gets a new registration.
//! - **A finished batch is never lost to a transient failure**: its results are
//!   kept and the report retried until it is accepted or refused. A refusal
//!   (409: the lease expired, is not held, or was already reported; or 404: the
//!   lease is unknown) drops the results — the coordinator has handed, or will
//!   hand, the candidates to another worker. A lease is evaluated at most once.
//! - **A lease the coordinator no longer extends** (heartbeat answer without it):
//!   the batch is abandoned at once.
//! - **Shutdown** (the `shutdown` future of [`run`] completes): no new lease is
//!   asked for; the leases in hand are finished and reported if that fits in
//!   the grace period, otherwise each one's finished part is reported and the
//!   lease released (`POST /leases/{id}/release`) so its candidates go back at once.
//!   A lease request in flight gets up to 2 s more to answer; a lease it
//!   brings is released unevaluated.
//!
//! The same [`run`] serves the `apex worker` process and workers running
//! inside another program (`apex up`).

mod backoff;
mod batches;
mod control;
mod eval;
#[cfg(feature = "fake-coordinator")]
pub mod fake;
mod http;
mod report;

use std::future::Future;
use std::sync::Arc;
use std::time::Duration;

use apex_proto::MAX_LEASE_BATCH;
use tokio::sync::watch;
use tracing::info;
use uuid::Uuid;

use backoff::Backoff;
use control::Worker;
use eval::ProblemCache;
use http::Coordinators;

pub use eval::Registry;
pub use http::api_base;

/// On shutdown, how long an in-flight lease request may still take to answer.
pub(crate) const STOP_LEASE_PATIENCE: Duration = Duration::from_secs(2);

/// How a worker runs. [`WorkerConfig::new`] gives the defaults.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// Coordinator base URLs (`http://host:port`), tried in order; the next is
    /// used when one is unreachable.
    pub coordinators: Vec<String>,
    /// Bearer token (role `worker`).
    pub token: String,
    /// Name shown by `GET /workers`.
    pub name: String,
    /// Evaluation threads (the rayon pool's size).
    pub threads: usize,
    /// Most candidates per lease: with `batch_time`, the cap of the time-sized
    /// leases; without, the size of every lease request.
    pub batch: u32,
    /// Size each lease request to about this much evaluation on the worker's
    /// threads, from the time its last batches took per candidate (at least
    /// `threads`, at most `batch` candidates; the first request, before any
    /// measurement, asks for twice the threads). A few round trips per
    /// generation instead of dozens: the coordinator's work is per request.
    /// When several workers wait for a generation, the coordinator shares it
    /// between them (see the coordinator's waiting room). `None`: fixed `batch`.
    pub batch_time: Option<Duration>,
    /// Long-poll wait of a lease request.
    pub lease_wait: Duration,
    /// On shutdown, how long the batch in hand may take to finish and be reported.
    pub shutdown_grace: Duration,
    /// First and largest delay between retries.
    pub backoff_min: Duration,
    pub backoff_max: Duration,
    /// Timeout of one request (a lease request gets its wait on top).
    pub request_timeout: Duration,
    /// The problems this worker evaluates.
    pub registry: Registry,
    /// A file the worker rewrites with the current Unix time [s] each time
    /// its control loop turns — every lease request, backoff and heartbeat,
    /// including while a batch is evaluated — for a liveness check that
    /// has no HTTP port to ask (`apex worker --alive-file`).
    pub alive_file: Option<std::path::PathBuf>,
    /// The id to register under, kept across restarts (`None`: the
    /// coordinator picks one at each registration).
    pub worker_id: Option<Uuid>,
}

impl WorkerConfig {
    /// Defaults: all cores, a batch of twice the threads, 10 s long-poll,
    /// 10 s grace, backoff 100 ms → 5 s, 30 s request timeout, the built-in problems.
    pub fn new(coordinators: Vec<String>, token: impl Into<String>) -> Self {
        let threads = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        WorkerConfig {
            coordinators,
            token: token.into(),
            name: default_name(),
            threads,
            batch: (2 * threads).min(MAX_LEASE_BATCH as usize) as u32,
            batch_time: None,
            lease_wait: Duration::from_secs(10),
            shutdown_grace: Duration::from_secs(10),
            backoff_min: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            request_timeout: Duration::from_secs(30),
            registry: Registry::builtin(),
            alive_file: None,
            worker_id: None,
        }
    }

    fn validate(&self) -> Result<(), WorkerError> {
        let bad = |m: &str| Err(WorkerError::Config(m.to_string()));
        if self.coordinators.is_empty() {
            return bad("no coordinator URL given");
        }
        if let Some(u) = self.coordinators.iter().find(|u| u.trim().is_empty()) {
            return Err(WorkerError::Config(format!("empty coordinator URL `{u}`")));
        }
        if self.token.trim().is_empty() {
            return bad("no token given");
        }
        if self.threads == 0 {
            return bad("threads must be at least 1");
        }
        if self.batch == 0 || self.batch > MAX_LEASE_BATCH {
            return Err(WorkerError::Config(format!(
                "batch must be between 1 and {MAX_LEASE_BATCH}, not {}",
                self.batch
            )));
        }
        if let Some(t) = self.batch_time {
            if t.is_zero() || t > Duration::from_secs(60) {
                return Err(WorkerError::Config(format!(
                    "batch time must be between 1 ms and 60 s, not {t:?}"
                )));
            }
        }
        if self.registry.names().is_empty() {
            return bad("the worker can evaluate no problem");
        }
        Ok(())
    }
}

/// Candidates to ask for: about `target` of evaluation on `threads` threads
/// at `seconds_per_candidate` each, at least `threads` and at most `most`;
/// twice the threads before anything was measured.
pub(crate) fn lease_size(
    target: Duration,
    threads: usize,
    seconds_per_candidate: Option<f64>,
    most: u32,
) -> u32 {
    let threads = threads.max(1) as f64;
    let wanted = match seconds_per_candidate {
        Some(s) if s > 0.0 && s.is_finite() => {
            (target.as_secs_f64() * threads / s).ceil().max(threads)
        }
        _ => 2.0 * threads,
    };
    (wanted.min(f64::from(most)) as u32).max(1)
}

/// Most lease requests a worker keeps in flight. Two are enough to stop
/// one round trip after another from pacing a worker whose leases are
/// evaluated faster than they arrive; more would let one worker take a
/// larger share of a generation's tail (a judgement).
pub(crate) const MAX_LEASE_REQUESTS_IN_FLIGHT: usize = 2;

/// Lease requests to keep in flight: two when a lease of `size` candidates
/// at `seconds_per_candidate` each on `threads` threads takes less time
/// than a lease request takes to be answered (`lease_round_trip_s`), so
/// the threads would otherwise wait for the next lease; one otherwise, and
/// before both were measured.
pub(crate) fn lease_requests_wanted(
    size: u32,
    threads: usize,
    seconds_per_candidate: Option<f64>,
    lease_round_trip_s: Option<f64>,
) -> usize {
    match (seconds_per_candidate, lease_round_trip_s) {
        (Some(per_candidate), Some(round_trip))
            if per_candidate.is_finite()
                && round_trip.is_finite()
                && per_candidate * f64::from(size) / (threads.max(1) as f64) < round_trip =>
        {
            MAX_LEASE_REQUESTS_IN_FLIGHT
        }
        _ => 1,
    }
}

/// The lease round trip's estimate after a grant that took `took`: it falls
/// to a faster sample at once and rises by a quarter of the way to a slower
/// one, each sample counted at most twice the estimate. A grant can include
/// a long-poll's wait for work (a generation's barrier, an idle queue): that
/// is not the network's pace, and counting it in full would send a second
/// request where none is needed (a judgement).
pub(crate) fn next_lease_round_trip(estimate_s: Option<f64>, took: Duration) -> f64 {
    let sample = took.as_secs_f64();
    match estimate_s {
        Some(e) if sample < e => sample,
        Some(e) => e + 0.25 * (sample.min(2.0 * e) - e),
        None => sample,
    }
}

fn default_name() -> String {
    let host = std::env::var("HOSTNAME")
        .ok()
        .filter(|h| !h.is_empty())
        .or_else(|| {
            std::fs::read_to_string("/etc/hostname")
                .ok()
                .map(|h| h.trim().to_string())
        })
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".to_string());
    format!("{host}-{}", std::process::id())
}

/// What a worker did, returned when it stops.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct WorkerStats {
    /// Successful registrations (more than one after a coordinator forgot the worker).
    pub registrations: u64,
    /// Leases received.
    pub leases: u64,
    /// Candidates evaluated.
    pub evaluations: u64,
    /// Reports the coordinator accepted.
    pub reports_accepted: u64,
    /// Candidates in accepted reports.
    pub results_accepted: u64,
    /// Reports refused (409/404: dropped).
    pub reports_refused: u64,
    /// Report attempts that failed transiently and were retried.
    pub report_retries: u64,
    /// Leases released (at shutdown).
    pub releases: u64,
    /// Leases the coordinator stopped extending while the batch ran.
    pub leases_lost: u64,
    /// Heartbeats the coordinator answered.
    pub heartbeats: u64,
    /// Switches to another coordinator URL.
    pub failovers: u64,
    /// The coordinator removed this worker from its list on the clean stop.
    pub deregistered: bool,
}

/// Why a worker stopped with an error (transient trouble is retried, not returned).
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error("invalid worker configuration: {0}")]
    Config(String),
    #[error("the coordinator at {url} refused the token (HTTP {status}): {detail}")]
    Unauthorized {
        url: String,
        status: u16,
        detail: String,
    },
    #[error(
        "the coordinator at {url} gives this worker no work: it evaluates with another \
         evaluation version ({detail}); run a worker of the coordinator's release"
    )]
    EvaluationVersion { url: String, detail: String },
    #[error("the coordinator at {url} refused the registration (HTTP {status}): {detail}")]
    Registration {
        url: String,
        status: u16,
        detail: String,
    },
    #[error("cannot start the evaluation threads: {0}")]
    ThreadPool(String),
    #[error("cannot set up the HTTP client: {0}")]
    Http(String),
}

/// Runs a worker until `shutdown` completes (then it winds down as described
/// in the crate docs and returns its statistics) or a fatal error (bad
/// configuration, a refused token or registration).
pub async fn run(
    config: WorkerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<WorkerStats, WorkerError> {
    config.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .thread_name(|i| format!("apex-eval-{i}"))
        .build()
        .map_err(|e| WorkerError::ThreadPool(e.to_string()))?;
    let coord =
        Coordinators::new(&config.coordinators, &config.token).map_err(WorkerError::Http)?;
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut worker = Worker {
        backoff: Backoff::new(config.backoff_min, config.backoff_max),
        cache: Arc::new(ProblemCache::new(config.registry.clone())),
        pool: Arc::new(pool),
        cfg: config,
        coord: Arc::new(coord),
        worker_id: None,
        heartbeat_every: Duration::from_secs(5),
        stats: WorkerStats::default(),
        seconds_per_candidate: None,
        lease_round_trip_s: None,
        stop: stop_rx,
    };
    let result = {
        let main = worker.run_loop();
        tokio::pin!(main);
        tokio::pin!(shutdown);
        tokio::select! {
            r = &mut main => r,
            () = &mut shutdown => {
                info!("shutdown requested: no new leases");
                let _ = stop_tx.send(true);
                main.await
            }
        }
    };
    if result.is_ok() {
        worker.deregister().await;
    }
    result.map(|()| {
        info!(stats = ?worker.stats, "worker stopped");
        worker.stats
    })
}

pub(crate) fn is_auth(status: u16) -> bool {
    status == 401 || status == 403
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lease_request_goes_out_only_when_leases_are_evaluated_faster_than_they_arrive() {
        // Not measured yet: one.
        assert_eq!(lease_requests_wanted(4, 2, None, Some(0.002)), 1);
        assert_eq!(lease_requests_wanted(4, 2, Some(1e-6), None), 1);
        // ZDT1 (microseconds) against a 2-ms round trip: two.
        assert_eq!(lease_requests_wanted(2, 2, Some(1e-6), Some(0.002)), 2);
        // The corner (2.2 ms a candidate, 4 on 2 threads = 4.4 ms) against 2 ms: one.
        assert_eq!(lease_requests_wanted(4, 2, Some(0.0022), Some(0.002)), 1);
        // Non-finite measurements never ask for more.
        assert_eq!(lease_requests_wanted(2, 2, Some(f64::NAN), Some(0.002)), 1);
        assert_eq!(
            lease_requests_wanted(2, 2, Some(1e-6), Some(f64::INFINITY)),
            1
        );
    }

    #[test]
    fn the_lease_round_trip_falls_at_once_and_rises_slowly() {
        let ms = Duration::from_millis;
        assert_eq!(next_lease_round_trip(None, ms(8)), 0.008);
        assert_eq!(next_lease_round_trip(Some(0.008), ms(2)), 0.002);
        // A long-poll's 10 s counts as twice the estimate: 2 ms + 0.25 × 2 ms.
        let e = next_lease_round_trip(Some(0.002), ms(10_000));
        assert!((e - 0.0025).abs() < 1e-12, "{e}");
        // A slightly slower sample: a quarter of the way.
        let e = next_lease_round_trip(Some(0.002), ms(3));
        assert!((e - 0.00225).abs() < 1e-12, "{e}");
    }

    #[test]
    fn leases_are_sized_by_time_within_their_bounds() {
        let t = Duration::from_millis(200);
        // Nothing measured yet: twice the threads, within the cap.
        assert_eq!(lease_size(t, 2, None, 1000), 4);
        assert_eq!(lease_size(t, 8, None, 10), 10);
        // 3 ms a candidate on 2 threads: 200 ms is 134 candidates.
        assert_eq!(lease_size(t, 2, Some(0.003), 1000), 134);
        // Cheap candidates hit the cap, dear ones get one per thread.
        assert_eq!(lease_size(t, 2, Some(1e-6), 1000), 1000);
        assert_eq!(lease_size(t, 4, Some(5.0), 1000), 4);
        // A cap below the threads is kept; a nonsense measurement is ignored.
        assert_eq!(lease_size(t, 4, Some(5.0), 2), 2);
        assert_eq!(lease_size(t, 2, Some(f64::NAN), 1000), 4);
    }

    #[test]
    fn a_batch_time_outside_1_ms_to_60_s_is_refused() {
        let mut cfg = WorkerConfig::new(vec!["http://127.0.0.1:1".into()], "token");
        for (ms, ok) in [(0, false), (1, true), (60_000, true), (60_001, false)] {
            cfg.batch_time = Some(Duration::from_millis(ms));
            assert_eq!(cfg.validate().is_ok(), ok, "{ms} ms");
        }
        cfg.batch_time = None;
        assert!(cfg.validate().is_ok());
    }
}

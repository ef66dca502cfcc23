//! Reporting a finished lease, as a task of its own: the evaluation threads
//! go on with the next candidates while the results travel, and a report
//! that must be retried across an outage holds nothing else up.

use std::sync::Arc;
use std::time::Duration;

use apex_proto::{ReportItem, ReportRequest};
use tokio::sync::watch;
use tokio::time::Instant;
use tracing::{debug, error, info, warn};
use uuid::Uuid;

use crate::backoff::Backoff;
use crate::http::{CallError, Coordinators};
use crate::is_auth;

/// What to report and by when.
pub(crate) struct ReportJob {
    pub lease_id: Uuid,
    pub worker_id: Uuid,
    pub results: Vec<ReportItem>,
    /// Give up (results dropped) past this instant; `None`: retry until
    /// accepted or refused, unless shutdown sets one.
    pub deadline: Option<Instant>,
}

/// How a report ended.
pub(crate) enum Reported {
    Accepted,
    /// 4xx other than an auth failure: results dropped (the coordinator hands
    /// the candidates to another worker, or already has).
    Refused,
    /// The deadline passed before the coordinator could be reached.
    TimedOut,
    /// The token was refused: fatal for the worker.
    Unauthorized {
        url: String,
        status: u16,
        detail: String,
    },
}

pub(crate) struct ReportDone {
    pub results: u64,
    pub how: Reported,
    /// Attempts that failed transiently.
    pub retries: u64,
    /// Switches to another coordinator URL.
    pub failovers: u64,
}

/// How the report task retries.
#[derive(Clone)]
pub(crate) struct ReportPolicy {
    pub backoff: Backoff,
    pub request_timeout: Duration,
    /// The deadline a report in retry gets once shutdown is requested.
    pub shutdown_grace: Duration,
}

/// Reports `job`, retrying transient failures (with backoff, failing over to
/// the next coordinator) until accepted, refused or the deadline passes.
pub(crate) async fn report(
    coord: Arc<Coordinators>,
    job: ReportJob,
    policy: ReportPolicy,
    stop: watch::Receiver<bool>,
) -> ReportDone {
    let ReportJob {
        lease_id,
        worker_id,
        results,
        mut deadline,
    } = job;
    let n = results.len() as u64;
    let body = ReportRequest { worker_id, results };
    let path = format!("/leases/{lease_id}/report");
    let mut backoff = policy.backoff;
    let mut done = ReportDone {
        results: n,
        how: Reported::Accepted,
        retries: 0,
        failovers: 0,
    };
    loop {
        let timeout = match deadline {
            Some(d) => d
                .saturating_duration_since(Instant::now())
                .clamp(Duration::from_millis(100), policy.request_timeout),
            None => policy.request_timeout,
        };
        match coord.post(&path, &body, timeout).await {
            Ok(_) => {
                debug!(%lease_id, results = n, "reported");
                return done;
            }
            Err(CallError::Refused { status, detail }) if is_auth(status) => {
                done.how = Reported::Unauthorized {
                    url: coord.url().to_string(),
                    status,
                    detail,
                };
                return done;
            }
            Err(CallError::Refused { status, detail }) => {
                if status == 409 || status == 404 || status == 410 {
                    info!(%lease_id, "report refused (HTTP {status}: {detail}): results dropped");
                } else {
                    error!(%lease_id, "report refused (HTTP {status}: {detail}): results dropped");
                }
                done.how = Reported::Refused;
                return done;
            }
            Err(CallError::Transient(m)) => {
                done.retries += 1;
                warn!(%lease_id, "report failed, will retry: {m}");
                if deadline.is_none() && *stop.borrow() {
                    deadline = Some(Instant::now() + policy.shutdown_grace);
                }
                if coord.fail_over() {
                    done.failovers += 1;
                }
                let mut delay = backoff.next_delay();
                if let Some(d) = deadline {
                    let left = d.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        warn!(%lease_id, "could not report before the grace period ended: results dropped");
                        done.how = Reported::TimedOut;
                        return done;
                    }
                    delay = delay.min(left);
                }
                tokio::time::sleep(delay).await;
            }
        }
    }
}

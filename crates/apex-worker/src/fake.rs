//! A small in-memory coordinator speaking the worker half of REST API v1
//! (register, lease, heartbeat, report, release), for tests. Feature
//! `fake-coordinator`. It keeps everything it saw in [`FakeState`], can be
//! stopped and started again on the same port, and can be told to misbehave
//! (refuse or fail reports, stop right after granting a lease).

use std::collections::{BTreeMap, VecDeque};
use std::net::SocketAddr;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use apex_proto::{
    Heartbeat, HeartbeatAck, LeaseGrant, LeaseItem, LeaseRequest, ProblemDetails, ReleaseAck,
    ReleaseRequest, ReportAck, ReportRequest, WorkerRegistered, WorkerRegistration,
};
use axum::extract::{Path, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::{Json, Router};
use tokio::sync::Notify;
use uuid::Uuid;

/// A lease as the fake keeps it.
#[derive(Clone, Debug)]
pub struct FakeLease {
    pub worker_id: Uuid,
    pub items: Vec<LeaseItem>,
    pub expires_at: Instant,
    pub reported: bool,
    pub released: bool,
}

/// Everything the fake knows and saw.
#[derive(Debug)]
pub struct FakeState {
    pub token: String,
    pub lease_ms: u64,
    pub heartbeat_ms: u64,
    /// Candidates waiting for a worker.
    pub pending: VecDeque<LeaseItem>,
    pub workers: Vec<(Uuid, WorkerRegistration)>,
    pub leases: BTreeMap<Uuid, FakeLease>,
    /// Lease ids in the order granted.
    pub grants: Vec<Uuid>,
    /// Accepted reports.
    pub reports: Vec<(Uuid, ReportRequest)>,
    /// Every report request that reached the fake (lease id).
    pub report_attempts: Vec<Uuid>,
    /// Answer 409 to this many next reports.
    pub refuse_reports: u32,
    /// Answer 503 to this many next reports.
    pub fail_reports: u32,
    /// Answer every lease with 409, as a coordinator of another evaluation
    /// version does.
    pub other_evaluation_version: bool,
    pub heartbeats: Vec<(Uuid, Heartbeat)>,
    pub releases: Vec<Uuid>,
    /// Stop the server right after the next grant (the answer still goes out).
    pub stop_after_grant: bool,
    /// Hold every report this long before answering it.
    pub report_delay: Duration,
    /// For each report attempt, how many leases had been granted when it came.
    pub grants_before_report: Vec<usize>,
    /// Hold every lease request this long before looking for work.
    pub lease_delay: Duration,
    /// Lease requests being answered right now, and the most seen at once.
    pub leases_in_flight: usize,
    pub most_leases_in_flight: usize,
    /// Reports being held (see `report_delay`) right now.
    pub reports_in_flight: usize,
    /// Report attempts that came while another report was being held.
    pub overlapping_reports: usize,
}

impl FakeState {
    pub fn new(token: &str) -> Self {
        FakeState {
            token: token.into(),
            lease_ms: 30_000,
            heartbeat_ms: 1_000,
            pending: VecDeque::new(),
            workers: Vec::new(),
            leases: BTreeMap::new(),
            grants: Vec::new(),
            reports: Vec::new(),
            report_attempts: Vec::new(),
            refuse_reports: 0,
            fail_reports: 0,
            other_evaluation_version: false,
            heartbeats: Vec::new(),
            releases: Vec::new(),
            stop_after_grant: false,
            report_delay: Duration::ZERO,
            grants_before_report: Vec::new(),
            lease_delay: Duration::ZERO,
            leases_in_flight: 0,
            most_leases_in_flight: 0,
            reports_in_flight: 0,
            overlapping_reports: 0,
        }
    }

    /// Results accepted so far.
    pub fn results(&self) -> usize {
        self.reports.iter().map(|(_, r)| r.results.len()).sum()
    }
}

#[derive(Clone)]
struct Shared {
    state: Arc<Mutex<FakeState>>,
    stop: Arc<Notify>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, FakeState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// A running (or stopped) fake coordinator.
pub struct FakeCoordinator {
    pub state: Arc<Mutex<FakeState>>,
    addr: SocketAddr,
    stop: Arc<Notify>,
    task: Option<tokio::task::JoinHandle<()>>,
}

impl FakeCoordinator {
    /// Starts on a free loopback port.
    pub async fn start(state: FakeState) -> std::io::Result<Self> {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
        let addr = listener.local_addr()?;
        let mut fake = FakeCoordinator {
            state: Arc::new(Mutex::new(state)),
            addr,
            stop: Arc::new(Notify::new()),
            task: None,
        };
        fake.serve(listener);
        Ok(fake)
    }

    fn serve(&mut self, listener: tokio::net::TcpListener) {
        self.stop = Arc::new(Notify::new());
        let shared = Shared {
            state: self.state.clone(),
            stop: self.stop.clone(),
        };
        let stop = self.stop.clone();
        let app = router(shared);
        self.task = Some(tokio::spawn(async move {
            let _ = axum::serve(listener, app)
                .with_graceful_shutdown(async move { stop.notified().await })
                .await;
        }));
    }

    /// `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    pub fn lock(&self) -> MutexGuard<'_, FakeState> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Stops serving (connections closed, port free) and waits until it has.
    pub async fn stop(&mut self) {
        self.stop.notify_one();
        self.wait_stopped().await;
    }

    /// Waits until the server has stopped (e.g. after `stop_after_grant`).
    pub async fn wait_stopped(&mut self) {
        if let Some(t) = self.task.take() {
            let _ = t.await;
        }
    }

    /// Serves again on the same port with the same state.
    pub async fn restart(&mut self) -> std::io::Result<()> {
        self.wait_stopped().await;
        let mut tries = 0;
        let listener = loop {
            match tokio::net::TcpListener::bind(self.addr).await {
                Ok(l) => break l,
                Err(e) if tries < 50 => {
                    tries += 1;
                    let _ = e;
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                Err(e) => return Err(e),
            }
        };
        self.serve(listener);
        Ok(())
    }
}

impl Drop for FakeCoordinator {
    fn drop(&mut self) {
        if let Some(t) = self.task.take() {
            t.abort();
        }
    }
}

fn router(shared: Shared) -> Router {
    Router::new()
        .route("/api/v1/workers", post(register))
        .route("/api/v1/workers/{id}/lease", post(lease))
        .route("/api/v1/workers/{id}/heartbeat", post(heartbeat))
        .route("/api/v1/leases/{id}/report", post(report))
        .route("/api/v1/leases/{id}/release", post(release))
        .with_state(shared)
}

/// A problem+json answer.
pub fn problem(status: StatusCode, title: &str, detail: &str) -> Response {
    let body = ProblemDetails::new(
        format!("/problems/{}", title.to_lowercase().replace(' ', "-")),
        title,
        status.as_u16(),
        detail,
    );
    (
        status,
        [(header::CONTENT_TYPE, "application/problem+json")],
        serde_json::to_string(&body).unwrap_or_default(),
    )
        .into_response()
}

fn authorised(shared: &Shared, headers: &HeaderMap) -> Result<(), Response> {
    let want = format!("Bearer {}", shared.lock().token);
    let got = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    if got == Some(want.as_str()) {
        Ok(())
    } else {
        Err(problem(
            StatusCode::UNAUTHORIZED,
            "Unauthorized",
            "missing or unknown bearer token",
        ))
    }
}

fn known_worker(state: &FakeState, id: Uuid) -> bool {
    state.workers.iter().any(|(w, _)| *w == id)
}

async fn register(
    State(shared): State<Shared>,
    headers: HeaderMap,
    Json(body): Json<WorkerRegistration>,
) -> Response {
    if let Err(r) = authorised(&shared, &headers) {
        return r;
    }
    let mut s = shared.lock();
    let id = Uuid::new_v4();
    s.workers.push((id, body));
    Json(WorkerRegistered {
        worker_id: id,
        lease_ms: s.lease_ms,
        heartbeat_ms: s.heartbeat_ms,
    })
    .into_response()
}

/// Counts a lease request in flight while it lives.
struct LeaseInFlight(Shared);

impl LeaseInFlight {
    fn enter(shared: &Shared) -> LeaseInFlight {
        let mut s = shared.lock();
        s.leases_in_flight += 1;
        s.most_leases_in_flight = s.most_leases_in_flight.max(s.leases_in_flight);
        LeaseInFlight(shared.clone())
    }
}

impl Drop for LeaseInFlight {
    fn drop(&mut self) {
        self.0.lock().leases_in_flight -= 1;
    }
}

async fn lease(
    State(shared): State<Shared>,
    Path(id): Path<Uuid>,
    headers: HeaderMap,
    Json(body): Json<LeaseRequest>,
) -> Response {
    if let Err(r) = authorised(&shared, &headers) {
        return r;
    }
    let _in_flight = LeaseInFlight::enter(&shared);
    let delay = shared.lock().lease_delay;
    if !delay.is_zero() {
        tokio::time::sleep(delay).await;
    }
    let until = Instant::now() + Duration::from_millis(body.wait_ms.min(60_000));
    loop {
        {
            let mut s = shared.lock();
            if !known_worker(&s, id) {
                return problem(StatusCode::NOT_FOUND, "Not Found", "unknown worker");
            }
            if s.other_evaluation_version {
                return problem(
                    StatusCode::CONFLICT,
                    "Evaluation version mismatch",
                    "evaluation_version: this worker evaluates with version 1, this coordinator's jobs with version 2",
                );
            }
            if !s.pending.is_empty() {
                let n = (body.max_candidates as usize).min(s.pending.len());
                let items: Vec<LeaseItem> = s.pending.drain(..n).collect();
                let lease_id = Uuid::new_v4();
                let expires_at = Instant::now() + Duration::from_millis(s.lease_ms);
                s.leases.insert(
                    lease_id,
                    FakeLease {
                        worker_id: id,
                        items: items.clone(),
                        expires_at,
                        reported: false,
                        released: false,
                    },
                );
                s.grants.push(lease_id);
                if s.stop_after_grant {
                    s.stop_after_grant = false;
                    shared.stop.notify_one();
                }
                return Json(LeaseGrant {
                    lease_id,
                    expires_at_ms: 0,
                    items,
                })
                .into_response();
            }
        }
        if Instant::now() >= until {
            return StatusCode::NO_CONTENT.into_response();
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn heartbeat(
    State(shared): State<Shared>,
    Path(id): Path<Uuid>,
    headers: HeaderMap,
    Json(body): Json<Heartbeat>,
) -> Response {
    if let Err(r) = authorised(&shared, &headers) {
        return r;
    }
    let mut s = shared.lock();
    if !known_worker(&s, id) {
        return problem(StatusCode::NOT_FOUND, "Not Found", "unknown worker");
    }
    let now = Instant::now();
    let lease_ms = s.lease_ms;
    let mut extended = Vec::new();
    for l in &body.lease_ids {
        if let Some(lease) = s.leases.get_mut(l) {
            if lease.worker_id == id && !lease.reported && !lease.released && lease.expires_at > now
            {
                lease.expires_at = now + Duration::from_millis(lease_ms);
                extended.push(*l);
            }
        }
    }
    s.heartbeats.push((id, body));
    Json(HeartbeatAck { extended }).into_response()
}

async fn report(
    State(shared): State<Shared>,
    Path(id): Path<Uuid>,
    headers: HeaderMap,
    Json(body): Json<ReportRequest>,
) -> Response {
    if let Err(r) = authorised(&shared, &headers) {
        return r;
    }
    let delay = {
        let mut s = shared.lock();
        s.report_attempts.push(id);
        let granted = s.grants.len();
        s.grants_before_report.push(granted);
        if s.reports_in_flight > 0 {
            s.overlapping_reports += 1;
        }
        s.reports_in_flight += 1;
        s.report_delay
    };
    if !delay.is_zero() {
        tokio::time::sleep(delay).await;
    }
    let mut s = shared.lock();
    s.reports_in_flight -= 1;
    if s.fail_reports > 0 {
        s.fail_reports -= 1;
        return problem(
            StatusCode::SERVICE_UNAVAILABLE,
            "Service Unavailable",
            "try again",
        );
    }
    if s.refuse_reports > 0 {
        s.refuse_reports -= 1;
        return problem(StatusCode::CONFLICT, "Conflict", "lease expired");
    }
    let now = Instant::now();
    let Some(lease) = s.leases.get_mut(&id) else {
        return problem(StatusCode::NOT_FOUND, "Not Found", "unknown lease");
    };
    if lease.worker_id != body.worker_id {
        return problem(StatusCode::CONFLICT, "Conflict", "lease not held");
    }
    if lease.reported || lease.released || lease.expires_at <= now {
        return problem(
            StatusCode::CONFLICT,
            "Conflict",
            "lease expired, released or already reported",
        );
    }
    let known: Vec<(Uuid, u64)> = lease
        .items
        .iter()
        .map(|i| (i.job_id, i.candidate_id))
        .collect();
    if body
        .results
        .iter()
        .any(|r| !known.contains(&(r.job_id, r.candidate_id)))
    {
        return problem(
            StatusCode::UNPROCESSABLE_ENTITY,
            "Invalid report",
            "a result names a candidate not in the lease",
        );
    }
    let remaining = known.len() - body.results.len().min(known.len());
    lease.reported = true;
    let accepted = body.results.len();
    s.reports.push((id, body));
    Json(ReportAck {
        accepted,
        remaining,
    })
    .into_response()
}

async fn release(
    State(shared): State<Shared>,
    Path(id): Path<Uuid>,
    headers: HeaderMap,
    Json(body): Json<ReleaseRequest>,
) -> Response {
    if let Err(r) = authorised(&shared, &headers) {
        return r;
    }
    let mut s = shared.lock();
    let Some(lease) = s.leases.get_mut(&id) else {
        return problem(StatusCode::NOT_FOUND, "Not Found", "unknown lease");
    };
    if lease.worker_id != body.worker_id || lease.released {
        return problem(StatusCode::CONFLICT, "Conflict", "lease not held");
    }
    lease.released = true;
    let items = lease.items.clone();
    let released = items.len() as u64;
    s.pending.extend(items);
    s.releases.push(id);
    Json(ReleaseAck { released }).into_response()
}

//! The handlers of REST API v1 (see `apex_proto` for the table).

use std::convert::Infallible;
use std::time::{Duration, Instant};

use apex_proto::{
    EvaluationView, FrontPoint, FrontView, GenerationView, Heartbeat, HeartbeatAck, JobStatus,
    JobSubmission, JobView, LeaseRequest, ProblemRef, ProgressEvent, ReleaseAck, ReleaseRequest,
    ReportAck, ReportRequest, TeamLimitsUpdate, TeamView, TokenCreated, TokenRequest, TokenView,
    WorkerRegistered, WorkerRegistration, WorkerView, MAX_LEASE_BATCH, MAX_LEASE_WAIT_MS,
    MAX_TOKEN_LIFETIME_S, MAX_WORKER_THREADS, MIN_TOKEN_LIFETIME_S,
};
use apex_store::{Job, JobAction, JobId, LeaseId, StoreError, TeamId, TokenId, WorkerId};
use axum::extract::{Path, RawQuery, State};
use axum::http::{header, StatusCode};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::Json;
use futures_util::stream::Stream;

use crate::auth::{ensure_team, from_store_role, to_store_role, Caller, ADMIN_TEAM};
use crate::built_problem::BuiltProblem;
use crate::error::{ApiError, ApiResult};
use crate::extract::{parse_candidate, parse_id, ApiJson};
use crate::jobs::{create_job, find_candidate, job_id, problem_of, team_job};
use crate::now_ms;
use crate::state::{AppState, WorkerEntry};
use crate::submission::{best_objectives, job_view, store_status};

// ---- jobs ---------------------------------------------------------------

/// The API's view of a job (its best objectives from the cached state
/// digest; a simulated problem's in seconds and km/h against the baseline).
async fn view_of(state: &AppState, job: &Job) -> ApiResult<JobView> {
    let mut view = job_view(
        job,
        best_objectives(&state.store, &state.objectives, job).await,
    )?;
    crate::problems::add_drive(state, job, &mut view, true).await;
    Ok(view)
}

pub async fn submit_job(
    State(state): State<AppState>,
    caller: Caller,
    ApiJson(sub): ApiJson<JobSubmission>,
) -> ApiResult<(StatusCode, Json<JobView>)> {
    caller.require_submitter()?;
    let job = create_job(&state, caller.team, &sub).await?;
    Ok((StatusCode::CREATED, Json(view_of(&state, &job).await?)))
}

/// `?status=running,paused`.
fn status_filter(query: Option<&str>) -> ApiResult<Vec<apex_store::JobStatus>> {
    let mut out = Vec::new();
    for pair in query
        .unwrap_or_default()
        .split('&')
        .filter(|p| !p.is_empty())
    {
        let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
        if key != "status" {
            return Err(ApiError::bad_request(
                "invalid-query",
                format!(
                    "unknown query parameter `{}`",
                    key.chars().take(64).collect::<String>()
                ),
            ));
        }
        for s in value.replace("%2C", ",").replace("%2c", ",").split(',') {
            if s.is_empty() {
                continue;
            }
            let status: JobStatus = serde_json::from_value(serde_json::Value::String(s.into()))
                .map_err(|_| {
                    ApiError::bad_request(
                        "invalid-query",
                        format!(
                            "unknown status `{}` (queued, running, paused, completed, cancelled, failed)",
                            s.chars().take(64).collect::<String>()
                        ),
                    )
                })?;
            out.push(store_status(status));
        }
    }
    Ok(out)
}

pub async fn list_jobs(
    State(state): State<AppState>,
    caller: Caller,
    RawQuery(query): RawQuery,
) -> ApiResult<Json<Vec<JobView>>> {
    caller.require_viewer()?;
    let statuses = status_filter(query.as_deref())?;
    let mut views = Vec::new();
    for summary in state.store.list_jobs(caller.team, &statuses).await? {
        match state.store.get_job(caller.team, summary.id).await {
            Ok(job) => {
                // A list does not wait for a baseline to be simulated.
                let mut view = job_view(
                    &job,
                    best_objectives(&state.store, &state.objectives, &job).await,
                )?;
                crate::problems::add_drive(&state, &job, &mut view, false).await;
                views.push(view);
            }
            Err(StoreError::NotFound { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(Json(views))
}

pub async fn show_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<JobView>> {
    caller.require_viewer()?;
    let job = team_job(&state, &caller, &id).await?;
    Ok(Json(view_of(&state, &job).await?))
}

async fn act(
    state: AppState,
    caller: Caller,
    id: String,
    action: JobAction,
) -> ApiResult<Json<JobView>> {
    caller.require_submitter()?;
    let id = job_id(&id)?;
    state
        .store
        .apply_action(caller.team, id, action, now_ms())
        .await?;
    state.driver.work.notify_waiters();
    state.driver.poke.notify_one();
    let job = state.store.get_job(caller.team, id).await?;
    Ok(Json(view_of(&state, &job).await?))
}

/// `DELETE /jobs/{id}`: a finished job with its candidates and history,
/// which frees its share of the team's stored evaluations.
pub async fn delete_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<StatusCode> {
    caller.require_submitter()?;
    state.store.delete_job(caller.team, job_id(&id)?).await?;
    Ok(StatusCode::NO_CONTENT)
}

pub async fn cancel_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<JobView>> {
    act(state, caller, id, JobAction::Cancel).await
}

pub async fn pause_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<JobView>> {
    act(state, caller, id, JobAction::Pause).await
}

pub async fn resume_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<JobView>> {
    act(state, caller, id, JobAction::Resume).await
}

fn front_points(value: serde_json::Value) -> ApiResult<Vec<FrontPoint>> {
    serde_json::from_value(value).map_err(|e| ApiError::internal(&format!("stored front: {e}")))
}

pub async fn job_front(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<FrontView>> {
    caller.require_viewer()?;
    let job = team_job(&state, &caller, &id).await?;
    let latest = state.store.latest_generation(caller.team, job.id).await?;
    let problem = problem_of(&state, &job).await?;
    let spec = problem.problem().spec();
    let (generation, points) = match latest {
        Some(row) => (
            u64::try_from(row.generation).unwrap_or(0),
            front_points(row.front)?,
        ),
        None => (0, Vec::new()),
    };
    Ok(Json(FrontView {
        job_id: job.id.0,
        generation,
        objective_names: spec.objective_names.clone(),
        metric_names: spec.metric_names.clone(),
        variable_names: spec.variables.iter().map(|v| v.name().to_owned()).collect(),
        points,
    }))
}

/// `?since=G`: only the generations from G on (a live page asks for the
/// rows it has not seen).
fn since_filter(query: Option<&str>) -> ApiResult<u64> {
    let mut since = 0;
    for pair in query
        .unwrap_or_default()
        .split('&')
        .filter(|p| !p.is_empty())
    {
        let (key, value) = pair.split_once('=').unwrap_or((pair, ""));
        if key != "since" {
            return Err(ApiError::bad_request(
                "invalid-query",
                format!(
                    "unknown query parameter `{}`",
                    key.chars().take(64).collect::<String>()
                ),
            ));
        }
        since = value.parse().map_err(|_| {
            ApiError::bad_request(
                "invalid-query",
                format!(
                    "since must be a whole number ≥ 0 (a generation), not `{}`",
                    value.chars().take(64).collect::<String>()
                ),
            )
        })?;
    }
    Ok(since)
}

pub async fn job_history(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    RawQuery(query): RawQuery,
) -> ApiResult<Json<Vec<GenerationView>>> {
    caller.require_viewer()?;
    let id = job_id(&id)?;
    let since = since_filter(query.as_deref())?;
    let rows = state.store.history_summary(caller.team, id).await?;
    Ok(Json(
        rows.into_iter()
            .filter(|r| u64::try_from(r.generation).is_ok_and(|g| g >= since))
            .map(|r| GenerationView {
                generation: u64::try_from(r.generation).unwrap_or(0),
                evaluations: u64::try_from(r.evaluations).unwrap_or(0),
                hypervolume: r.hypervolume,
                feasible_share: r.feasible_share,
                front_size: usize::try_from(r.front_size).unwrap_or(0),
            })
            .collect(),
    ))
}

pub async fn job_evaluation(
    State(state): State<AppState>,
    caller: Caller,
    Path((id, candidate)): Path<(String, String)>,
) -> ApiResult<Json<EvaluationView>> {
    caller.require_viewer()?;
    let job = team_job(&state, &caller, &id).await?;
    let candidate = parse_candidate(&candidate)?;
    Ok(Json(find_candidate(&state, &job, candidate).await?))
}

pub async fn job_timeseries(
    State(state): State<AppState>,
    caller: Caller,
    Path((id, candidate)): Path<(String, String)>,
) -> ApiResult<Response> {
    caller.require_viewer()?;
    let (_, simulation, _, x) =
        crate::plots::simulated_solution(&state, &caller, &id, &candidate).await?;
    let csv = tokio::task::spawn_blocking(move || {
        simulation
            .run(&x, 0.01)
            .map(|r| apex_sim::timeseries_csv(&r.trace))
    })
    .await
    .map_err(|e| ApiError::internal(&e))?
    .map_err(|e| ApiError::invalid("simulation-failed", e))?;
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], csv).into_response())
}

fn progress_of(job: &Job) -> ApiResult<ProgressEvent> {
    // A progress event carries no objectives: the state is not needed.
    let v = job_view(job, Vec::new())?;
    Ok(ProgressEvent {
        job_id: v.id,
        status: v.status,
        generation: v.generation,
        evaluations: v.evaluations,
        budget_evaluations: v.budget_evaluations,
        hypervolume: v.hypervolume,
    })
}

/// SSE `progress` events: one at once, then one whenever the job changes,
/// until it is finished. Polls the database, so it sees the work of every
/// coordinator.
pub async fn job_events(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    caller.require_viewer()?;
    let job = team_job(&state, &caller, &id).await?;
    let first = progress_of(&job)?;
    let team = caller.team;
    // Held by the stream: its place is freed when the stream ends or the
    // client goes away.
    let slot = state.streams.take(caller.credential)?;
    let init = (
        state,
        team,
        job.id,
        Some(first),
        None::<ProgressEvent>,
        (false, slot),
    );
    let stream = futures_util::stream::unfold(
        init,
        |(state, team, id, next, last, (ended, slot))| async move {
            if ended {
                return None;
            }
            let mut next = next;
            let mut shutdown = state.shutdown.clone();
            loop {
                if let Some(ev) = next.take() {
                    if last.as_ref() != Some(&ev) {
                        let terminal = matches!(
                            ev.status,
                            JobStatus::Completed | JobStatus::Cancelled | JobStatus::Failed
                        );
                        let event = Event::default()
                            .event("progress")
                            .json_data(&ev)
                            .unwrap_or_else(|_| Event::default().event("progress"));
                        return Some((
                            Ok::<Event, Infallible>(event),
                            (state, team, id, None, Some(ev), (terminal, slot)),
                        ));
                    }
                }
                tokio::select! {
                    _ = tokio::time::sleep(Duration::from_millis(250)) => {}
                    _ = shutdown.changed() => return None,
                }
                if *state.shutdown.borrow() {
                    return None;
                }
                match state.store.get_job(team, id).await {
                    Ok(job) => next = progress_of(&job).ok(),
                    Err(_) => return None,
                }
            }
        },
    );
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

// ---- workers ------------------------------------------------------------

fn worker_id(text: &str) -> ApiResult<WorkerId> {
    parse_id("worker", text).map(WorkerId)
}

pub async fn register_worker(
    State(state): State<AppState>,
    caller: Caller,
    ApiJson(reg): ApiJson<WorkerRegistration>,
) -> ApiResult<(StatusCode, Json<WorkerRegistered>)> {
    caller.require_worker()?;
    if reg.problems.is_empty() || reg.problems.len() > 100 {
        return Err(ApiError::invalid(
            "invalid-worker",
            "problems must list 1 to 100 problem names",
        ));
    }
    if reg.threads == 0 || reg.threads > MAX_WORKER_THREADS {
        return Err(ApiError::invalid(
            "invalid-worker",
            format!("threads must lie in [1, {MAX_WORKER_THREADS}]"),
        ));
    }
    let version = reg.evaluation_version.unwrap_or(1);
    if version == 0 {
        return Err(ApiError::invalid(
            "invalid-worker",
            "evaluation_version must be at least 1",
        ));
    }
    if version != apex_problems::EVALUATION_VERSION {
        return Err(version_mismatch(version));
    }
    let problems: Vec<String> = reg
        .problems
        .iter()
        .map(|p| p.to_ascii_lowercase())
        .collect();
    // The worker belongs to the credential that registers it: only the
    // same credential may lease, heartbeat, report or release as it.
    let owner = caller.worker_owner();
    let id = match reg.worker_id {
        // A restarted worker keeping its identity (see `WorkerRegistration`).
        Some(id) => {
            state
                .store
                .register_worker_as(
                    WorkerId(id),
                    &reg.name,
                    &problems,
                    reg.threads,
                    version,
                    &owner,
                    now_ms(),
                )
                .await?
        }
        None => {
            state
                .store
                .register_worker(&reg.name, &problems, reg.threads, version, &owner, now_ms())
                .await?
        }
    };
    if let Ok(mut m) = state.workers.lock() {
        m.insert(
            id,
            WorkerEntry {
                problems,
                owner: Some(owner),
                evaluation_version: version,
            },
        );
    }
    Ok((
        StatusCode::CREATED,
        Json(WorkerRegistered {
            worker_id: id.0,
            lease_ms: u64::try_from(state.config.lease_ms()).unwrap_or(0),
            heartbeat_ms: state.config.heartbeat_ms(),
        }),
    ))
}

/// `DELETE /workers/{id}`: a cleanly stopped worker of the caller's
/// credential goes from the list at once (not "lost" for a minute).
pub async fn deregister_worker(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<StatusCode> {
    caller.require_worker()?;
    let worker = worker_id(&id)?;
    own_worker(&state, &caller, worker).await?;
    state
        .store
        .deregister_worker(worker, &caller.worker_owner(), now_ms())
        .await?;
    if let Ok(mut m) = state.workers.lock() {
        m.remove(&worker);
    }
    Ok(StatusCode::NO_CONTENT)
}

/// 409 for a worker whose evaluations are of another version than this
/// coordinator's jobs (`apex_problems::EVALUATION_VERSION`): its results
/// would mix two versions of the physics in a job, and in the cache.
fn version_mismatch(worker_version: u32) -> ApiError {
    ApiError::conflict(
        "evaluation-version-mismatch",
        format!(
            "evaluation_version: this worker evaluates with version {worker_version}, this \
             coordinator's jobs with version {}: run a worker of the coordinator's release",
            apex_problems::EVALUATION_VERSION
        ),
    )
}

/// One of the caller's own workers. A worker another
/// credential registered is 403; an unknown one, or one registered before
/// workers had owners, is 404 (a worker then registers again).
async fn own_worker(state: &AppState, caller: &Caller, worker: WorkerId) -> ApiResult<WorkerEntry> {
    let cached = state
        .workers
        .lock()
        .ok()
        .and_then(|m| m.get(&worker).cloned());
    let entry = match cached {
        Some(entry) => entry,
        None => {
            let found = state
                .store
                .worker(worker, now_ms(), state.config.alive_window_ms())
                .await?
                .ok_or_else(|| ApiError::not_found("worker"))?;
            let entry = WorkerEntry {
                problems: found.problems,
                owner: found.owner,
                evaluation_version: found.evaluation_version,
            };
            if let Ok(mut m) = state.workers.lock() {
                m.insert(worker, entry.clone());
            }
            entry
        }
    };
    match &entry.owner {
        Some(owner) if owner.credential == caller.credential.key() => Ok(entry),
        Some(_) => Err(ApiError::forbidden(
            "this worker was registered with another token; register your own",
        )),
        None => Err(ApiError::not_found(
            "worker (registered before workers were bound to tokens: register again)",
        )),
    }
}

pub async fn lease(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    ApiJson(req): ApiJson<LeaseRequest>,
) -> ApiResult<Response> {
    caller.require_worker()?;
    let worker = worker_id(&id)?;
    if req.max_candidates == 0 || req.max_candidates > MAX_LEASE_BATCH {
        return Err(ApiError::invalid(
            "invalid-lease-request",
            format!("max_candidates must lie in [1, {MAX_LEASE_BATCH}]"),
        ));
    }
    if req.wait_ms > MAX_LEASE_WAIT_MS {
        return Err(ApiError::invalid(
            "invalid-lease-request",
            format!("wait_ms must be at most {MAX_LEASE_WAIT_MS}"),
        ));
    }
    let entry = own_worker(&state, &caller, worker).await?;
    // A worker of another version may still report, release and
    // deregister what it holds; it gets no new work.
    if entry.evaluation_version != apex_problems::EVALUATION_VERSION {
        return Err(version_mismatch(entry.evaluation_version));
    }
    let problems = entry.problems;
    // A team's own worker tokens serve only that team's jobs; the admin
    // team's (and `APEX_WORKER_TOKEN`, the fleet-wide one) serve every team.
    let team = (caller.team != state.admin_team).then_some(caller.team);
    let ask = apex_store::LeaseAsk {
        worker,
        team,
        max_n: req.max_candidates as usize,
        problems,
    };
    let deadline =
        Instant::now() + Duration::from_millis(req.wait_ms).min(state.config.max_lease_wait);
    let mut shutdown = state.shutdown.clone();
    loop {
        // Register interest before looking, so a wake-up between the look
        // and the wait is not lost.
        let notified = state.driver.work.notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        if let Some(lease) = state.leases.lease(ask.clone()).await? {
            return grant_of(lease, None);
        }
        let now = Instant::now();
        if now >= deadline || *state.shutdown.borrow() {
            return Ok(StatusCode::NO_CONTENT.into_response());
        }
        // Park in the waiting room: a generation this coordinator writes is
        // leased to parked requests as it is written. Also look again now
        // and then: another coordinator's work does not wake this process.
        let (ticket, mut handed) = state.driver.waiting.wait(ask.clone());
        let nap = (deadline - now).min(Duration::from_millis(500));
        tokio::select! {
            answer = &mut handed => {
                if let Ok(Some(handed)) = answer {
                    return grant_of(handed.lease, Some(handed.delivery));
                }
                // Taken but nothing left for it: look again.
                continue;
            }
            _ = notified => {}
            _ = tokio::time::sleep(nap) => {}
            _ = shutdown.changed() => {}
        }
        if !state.driver.waiting.leave(ticket) {
            // A generation write took this request just now: its answer
            // comes (a lease, or nothing), and no second look may run first.
            if let Ok(Some(handed)) = handed.await {
                return grant_of(handed.lease, Some(handed.delivery));
            }
        }
    }
}

/// The JSON body of a grant, [`apex_proto::LeaseGrant`] written by hand: the
/// decision vectors go out as the JSON text the store holds (exact, never
/// parsed or re-checked: the store wrote that text itself), and each job's
/// problem is serialised once, not once per item. A herd's grants carry tens
/// of thousands of vectors, so this is the coordinator's part of a herd's
/// latency. The field names are those of `LeaseGrant` and `LeaseItem`; the
/// API tests read grants back as a `LeaseGrant`.
///
/// A grant handed out by a generation write keeps its `delivery` in the
/// body until the body is sent (reports wait for that: see `waiting.rs`).
fn grant_of(
    lease: apex_store::Lease,
    delivery: Option<crate::waiting::Delivery>,
) -> ApiResult<Response> {
    use std::fmt::Write as _;
    let mut problems: Vec<(JobId, String)> = Vec::new();
    let size: usize = lease.items.iter().map(|c| c.x_json.len() + 128).sum();
    let mut body = String::with_capacity(size + 96);
    let _ = write!(
        body,
        "{{\"lease_id\":\"{}\",\"expires_at_ms\":{},\"items\":[",
        lease.id.0, lease.expires_at
    );
    for (k, c) in lease.items.into_iter().enumerate() {
        let problem = match problems.iter().position(|(j, _)| *j == c.job_id) {
            Some(i) => i,
            None => {
                let p: ProblemRef =
                    serde_json::from_value(c.problem_spec).map_err(|e| ApiError::internal(&e))?;
                let text = serde_json::to_string(&p).map_err(|e| ApiError::internal(&e))?;
                problems.push((c.job_id, text));
                problems.len() - 1
            }
        };
        if k > 0 {
            body.push(',');
        }
        let _ = write!(
            body,
            "{{\"job_id\":\"{}\",\"candidate_id\":{},\"generation\":{},\"problem\":{},\"x\":{}}}",
            c.job_id.0,
            c.candidate_id,
            u64::try_from(c.generation).unwrap_or(0),
            problems[problem].1,
            c.x_json
        );
    }
    body.push_str("]}");
    Ok((
        [(axum::http::header::CONTENT_TYPE, "application/json")],
        axum::body::Body::new(GrantBody {
            data: Some(body.into()),
            _delivery: delivery,
        }),
    )
        .into_response())
}

/// A grant's body: one chunk, and the grant's [`crate::waiting::Delivery`],
/// dropped with the body once the server has sent it.
struct GrantBody {
    data: Option<axum::body::Bytes>,
    _delivery: Option<crate::waiting::Delivery>,
}

impl http_body::Body for GrantBody {
    type Data = axum::body::Bytes;
    type Error = std::convert::Infallible;

    fn poll_frame(
        mut self: std::pin::Pin<&mut Self>,
        _: &mut std::task::Context<'_>,
    ) -> std::task::Poll<Option<Result<http_body::Frame<Self::Data>, Self::Error>>> {
        std::task::Poll::Ready(self.data.take().map(|d| Ok(http_body::Frame::data(d))))
    }

    fn is_end_stream(&self) -> bool {
        self.data.is_none()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        http_body::SizeHint::with_exact(self.data.as_ref().map_or(0, |d| d.len() as u64))
    }
}

pub async fn heartbeat(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    ApiJson(hb): ApiJson<Heartbeat>,
) -> ApiResult<Json<HeartbeatAck>> {
    caller.require_worker()?;
    let worker = worker_id(&id)?;
    if hb.lease_ids.len() > MAX_LEASE_BATCH as usize {
        return Err(ApiError::invalid("invalid-heartbeat", "too many lease ids"));
    }
    own_worker(&state, &caller, worker).await?;
    let now = now_ms();
    state.store.heartbeat(worker, now).await?;
    let mut extended = Vec::new();
    for lease in hb.lease_ids {
        match state
            .store
            .extend_lease(LeaseId(lease), worker, state.config.lease_ms(), now)
            .await
        {
            Ok(_) => extended.push(lease),
            Err(
                StoreError::LeaseExpired | StoreError::LeaseNotHeld | StoreError::NotFound { .. },
            ) => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(Json(HeartbeatAck { extended }))
}

pub async fn report(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    ApiJson(req): ApiJson<ReportRequest>,
) -> ApiResult<Json<ReportAck>> {
    caller.require_worker()?;
    let lease = LeaseId(parse_id("lease", &id)?);
    if req.results.is_empty() || req.results.len() > MAX_LEASE_BATCH as usize {
        return Err(ApiError::invalid(
            "invalid-report",
            format!("results must hold 1 to {MAX_LEASE_BATCH} items"),
        ));
    }
    own_worker(&state, &caller, WorkerId(req.worker_id)).await?;
    // Every evaluation is checked against its job's problem before anything
    // is stored (`apex_opt::check_reported`: counts, finite numbers, the
    // declared objective range): a report is input from the network, and a
    // single forged `-1e308` would otherwise become a job's whole front. A
    // refused report leaves the lease held and changes nothing.
    let mut problems: Vec<(uuid::Uuid, BuiltProblem)> = Vec::new();
    let mut items = Vec::with_capacity(req.results.len());
    for r in req.results {
        let problem = match problems.iter().find(|p| p.0 == r.job_id) {
            Some(p) => p.1.clone(),
            None => {
                // The built problem is cached by job; only a cold cache reads
                // the job row (without its large optimiser state).
                let p = match state.problems.cached(JobId(r.job_id)) {
                    Some(p) => p,
                    None => {
                        let job = match state.store.load_job(JobId(r.job_id)).await {
                            Ok(j) => j,
                            Err(StoreError::NotFound { .. }) => {
                                return Err(StoreError::LeaseNotHeld.into());
                            }
                            Err(e) => return Err(e.into()),
                        };
                        problem_of(&state, &job).await?
                    }
                };
                problems.push((r.job_id, p.clone()));
                p
            }
        };
        if let Err(why) = apex_opt::check_reported(problem.problem(), &r.evaluation) {
            return Err(ApiError::invalid(
                "invalid-evaluation",
                format!(
                    "candidate {} of job {}: {why}; nothing was stored and the lease is still held",
                    r.candidate_id, r.job_id
                ),
            ));
        }
        items.push(apex_store::ReportItem {
            job_id: JobId(r.job_id),
            candidate_id: r.candidate_id,
            result: serde_json::to_value(&r.evaluation).map_err(|e| ApiError::internal(&e))?,
        });
    }
    let outcome = state
        .reports
        .report(apex_store::ReportAsk {
            lease,
            worker: WorkerId(req.worker_id),
            results: items,
        })
        .await?;
    if !outcome.completed_generations.is_empty() {
        state.driver.poke.notify_one();
    }
    Ok(Json(ReportAck {
        accepted: outcome.accepted,
        remaining: outcome.remaining,
    }))
}

pub async fn release(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    ApiJson(req): ApiJson<ReleaseRequest>,
) -> ApiResult<Json<ReleaseAck>> {
    caller.require_worker()?;
    let lease = LeaseId(parse_id("lease", &id)?);
    own_worker(&state, &caller, WorkerId(req.worker_id)).await?;
    let released = state
        .store
        .release_lease(lease, WorkerId(req.worker_id), now_ms())
        .await?;
    if released > 0 {
        state.driver.work.notify_waiters();
    }
    Ok(Json(ReleaseAck { released }))
}

/// A worker's average rate between registering and its last heartbeat or
/// report (the store keeps counts, not a time series); 0 before a second has
/// passed.
fn evaluations_per_s(evaluations: i64, registered_ms: i64, last_seen_ms: i64) -> f64 {
    let seconds = (last_seen_ms.saturating_sub(registered_ms)) as f64 / 1000.0;
    if seconds >= 1.0 {
        evaluations.max(0) as f64 / seconds
    } else {
        0.0
    }
}

/// `GET /workers`: the admin team sees every worker; another team sees its
/// own workers, and the fleet's (the admin team's, serving everyone) as
/// anonymous capacity — named `fleet`, without counts that would tell one
/// team how busy the others keep the fleet. Other teams' workers are not
/// shown.
pub async fn list_workers(
    State(state): State<AppState>,
    caller: Caller,
) -> ApiResult<Json<Vec<WorkerView>>> {
    caller.require_viewer()?;
    let workers = state
        .store
        .list_workers(now_ms(), state.config.alive_window_ms())
        .await?;
    let sees_all = caller.team == state.admin_team;
    Ok(Json(
        workers
            .into_iter()
            .filter_map(|w| {
                let team = w.owner.as_ref().map(|o| o.team);
                let fleet = team == Some(state.admin_team);
                let anonymous = fleet && !sees_all;
                if !(sees_all || fleet || team == Some(caller.team)) {
                    return None;
                }
                Some(WorkerView {
                    id: w.id.0,
                    name: if anonymous { "fleet".into() } else { w.name },
                    fleet,
                    problems: w.problems,
                    threads: u32::try_from(w.threads).unwrap_or(0),
                    alive: w.alive,
                    evaluations: if anonymous {
                        0
                    } else {
                        u64::try_from(w.evaluations).unwrap_or(0)
                    },
                    // A lost worker evaluates nothing now, whatever its average was.
                    evaluations_per_s: if anonymous || !w.alive {
                        0.0
                    } else {
                        evaluations_per_s(w.evaluations, w.registered_at, w.last_seen_at)
                    },
                    last_seen_ms: w.last_seen_at,
                    evaluation_version: w.evaluation_version,
                })
            })
            .collect(),
    ))
}

// ---- tokens ---------------------------------------------------------------

pub async fn create_token(
    State(state): State<AppState>,
    caller: Caller,
    ApiJson(req): ApiJson<TokenRequest>,
) -> ApiResult<(StatusCode, Json<TokenCreated>)> {
    caller.require_admin()?;
    let now = now_ms();
    let expires_at = match req.expires_in_s {
        None => None,
        Some(s) if (MIN_TOKEN_LIFETIME_S..=MAX_TOKEN_LIFETIME_S).contains(&s) => {
            Some(now.saturating_add(i64::try_from(s).unwrap_or(i64::MAX / 1000) * 1000))
        }
        Some(s) => {
            return Err(ApiError::invalid(
                "invalid-token-request",
                format!(
                    "expires_in_s must lie in [{MIN_TOKEN_LIFETIME_S}, {MAX_TOKEN_LIFETIME_S}] s, got {s}"
                ),
            ))
        }
    };
    let team = if caller.super_admin {
        ensure_team(&state.store, &req.team).await?
    } else {
        let own = state.store.get_team(caller.team).await?;
        if own.name != req.team || own.name == ADMIN_TEAM {
            return Err(ApiError::forbidden(
                "a team admin may create tokens for its own team only",
            ));
        }
        own.id
    };
    let spec = apex_store::TokenSpec {
        role: to_store_role(req.role),
        label: req.label.clone().unwrap_or_else(|| "api".into()),
        expires_at,
    };
    let token = state.store.create_token(team, &spec, now).await?;
    Ok((
        StatusCode::CREATED,
        Json(TokenCreated {
            id: token.id.0,
            token: token.secret,
            team: req.team,
            team_id: team.0,
            role: req.role,
            expires_at_ms: expires_at,
        }),
    ))
}

/// The teams a caller may manage: every team for the operator, its own for
/// a team admin.
fn managed_team(caller: &Caller) -> ApiResult<Option<TeamId>> {
    caller.require_admin()?;
    Ok((!caller.super_admin).then_some(caller.team))
}

async fn team_names(state: &AppState) -> ApiResult<std::collections::HashMap<TeamId, String>> {
    Ok(state
        .store
        .list_teams()
        .await?
        .into_iter()
        .map(|t| (t.id, t.name))
        .collect())
}

fn token_view(
    t: apex_store::TokenRecord,
    names: &std::collections::HashMap<TeamId, String>,
) -> TokenView {
    TokenView {
        id: t.id.0,
        team: names.get(&t.team_id).cloned().unwrap_or_default(),
        team_id: t.team_id.0,
        role: from_store_role(t.role),
        label: t.label,
        created_at_ms: t.created_at,
        expires_at_ms: t.expires_at,
        last_used_at_ms: t.last_used_at,
        revoked: t.revoked,
        revoked_at_ms: t.revoked_at,
    }
}

/// `GET /tokens`: the team's tokens (every team's for the operator), oldest
/// first, never their secrets.
pub async fn list_tokens(
    State(state): State<AppState>,
    caller: Caller,
) -> ApiResult<Json<Vec<TokenView>>> {
    let scope = managed_team(&caller)?;
    let names = team_names(&state).await?;
    let tokens = state.store.list_tokens(scope).await?;
    Ok(Json(
        tokens.into_iter().map(|t| token_view(t, &names)).collect(),
    ))
}

/// `DELETE /tokens/{id}`: revokes a token at once on this coordinator (and
/// within the token cache's lifetime, 2 s by default, on the others).
pub async fn revoke_token(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> ApiResult<Json<TokenView>> {
    let scope = managed_team(&caller)?;
    let token = TokenId(parse_id("token", &id)?);
    let revoked = state.store.revoke_token(scope, token, now_ms()).await?;
    state.gate.forget(token);
    let names = team_names(&state).await?;
    Ok(Json(token_view(revoked, &names)))
}

fn team_view(t: apex_store::TeamRecord) -> TeamView {
    TeamView {
        id: t.id.0,
        name: t.name,
        fleet: t.fleet,
        limits: apex_proto::TeamLimits {
            weight: t.limits.weight,
            max_active_jobs: t.limits.max_active_jobs,
            max_queued_evaluations: t.limits.max_queued_evaluations,
            max_stored_evaluations: t.limits.max_stored_evaluations,
            max_job_cost: t.limits.max_job_cost,
        },
        usage: apex_proto::TeamUsage {
            active_jobs: t.usage.active_jobs,
            queued_evaluations: t.usage.queued_evaluations,
            stored_evaluations: t.usage.stored_evaluations,
        },
    }
}

/// `GET /teams`: weight, limits and usage of every team (the operator) or of
/// the caller's own (a team admin).
pub async fn list_teams(
    State(state): State<AppState>,
    caller: Caller,
) -> ApiResult<Json<Vec<TeamView>>> {
    let ids: Vec<TeamId> = match managed_team(&caller)? {
        Some(own) => vec![own],
        None => state
            .store
            .list_teams()
            .await?
            .into_iter()
            .map(|t| t.id)
            .collect(),
    };
    let mut views = Vec::with_capacity(ids.len());
    for id in ids {
        views.push(team_view(state.store.team_record(id).await?));
    }
    Ok(Json(views))
}

/// `PATCH /teams/{id}`: the operator sets a team's weight and limits.
pub async fn update_team(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    ApiJson(req): ApiJson<TeamLimitsUpdate>,
) -> ApiResult<Json<TeamView>> {
    caller.require_super_admin()?;
    let team = TeamId(parse_id("team", &id)?);
    let update = apex_store::LimitsUpdate {
        weight: req.weight,
        max_active_jobs: req.max_active_jobs,
        max_queued_evaluations: req.max_queued_evaluations,
        max_stored_evaluations: req.max_stored_evaluations,
        max_job_cost: req.max_job_cost,
    };
    Ok(Json(team_view(
        state.store.set_team_limits(team, &update).await?,
    )))
}

// ---- operations -----------------------------------------------------------

pub async fn healthz() -> &'static str {
    "ok\n"
}

pub async fn readyz(State(state): State<AppState>) -> ApiResult<&'static str> {
    state
        .store
        .queue_depth()
        .await
        .map_err(|_| ApiError::unavailable("the database is not reachable"))?;
    Ok("ready\n")
}

/// `/metrics`: this coordinator's own figures, and — from the holder of
/// the fleet's `metrics` role only — those read from the database (see
/// `metrics.rs`).
pub async fn metrics(State(state): State<AppState>) -> ApiResult<Response> {
    use crate::metrics::{Exposition, METRICS_ROLE, ROLE_TTL_MS};
    let unavailable = |_| ApiError::unavailable("the database is not reachable");
    let now = now_ms();
    let telemetry = &state.driver.telemetry;
    let holder = state
        .store
        .claim_role(METRICS_ROLE, &telemetry.instance, ROLE_TTL_MS, now)
        .await
        .map_err(unavailable)?;
    let mut out = Exposition::default();
    out.single(
        "apex_metrics_role_holder",
        "1 when this coordinator holds the fleet's metrics role and so exports the figures read from the database; 0 otherwise.",
        "gauge",
        if holder { 1.0 } else { 0.0 },
    );
    telemetry.write(&mut out);
    out.single(
        "apex_leases_handed_out_total",
        "Leases this coordinator gave parked lease requests as it wrote a generation.",
        "counter",
        state.driver.waiting.handed_out() as f64,
    );
    out.single(
        "apex_lease_requests_parked",
        "Lease requests waiting at this coordinator for work.",
        "gauge",
        state.driver.waiting.len() as f64,
    );
    if holder {
        database_metrics(&state, &mut out, now)
            .await
            .map_err(unavailable)?;
    }
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        out.into_text(),
    )
        .into_response())
}

/// The fleet's figures, read from the database (exported by the holder of
/// the metrics role only).
async fn database_metrics(
    state: &AppState,
    out: &mut crate::metrics::Exposition,
    now: i64,
) -> Result<(), StoreError> {
    let m = state
        .store
        .metrics(now, state.config.alive_window_ms())
        .await?;
    out.single(
        "apex_evaluations_total",
        "Results accepted from workers, fleet-wide (take rates with rate(), e.g. rate(apex_evaluations_total[5m])).",
        "counter",
        m.evaluations_total as f64,
    );
    out.single(
        "apex_queue_depth",
        "Pending candidates of running jobs.",
        "gauge",
        m.queue_depth as f64,
    );
    out.single(
        "apex_candidates_leased",
        "Candidates currently leased.",
        "gauge",
        m.leased as f64,
    );
    out.single(
        "apex_leases_expired_total",
        "Leases that ran out before being reported or released.",
        "counter",
        m.leases_expired_total as f64,
    );
    out.single(
        "apex_workers_alive",
        "Workers seen recently.",
        "gauge",
        m.workers_alive as f64,
    );
    out.family("apex_jobs", "Jobs of every team by status.", "gauge");
    for (status, n) in state.store.jobs_by_status().await? {
        out.sample("apex_jobs", &[("status", status.as_str())], n as f64);
    }
    // Unfinished jobs only: their number is bounded by the teams'
    // `max_active_jobs`, so the series stay few.
    let unfinished = state
        .store
        .list_all_jobs(&[
            apex_store::JobStatus::Queued,
            apex_store::JobStatus::Running,
            apex_store::JobStatus::Paused,
        ])
        .await?;
    let teams: std::collections::HashMap<TeamId, String> = state
        .store
        .list_teams()
        .await?
        .into_iter()
        .map(|t| (t.id, t.name))
        .collect();
    let mut progress = Vec::with_capacity(unfinished.len());
    for summary in unfinished {
        let job = match state.store.get_job(summary.team_id, summary.id).await {
            Ok(job) => job,
            Err(StoreError::NotFound { .. }) => continue,
            Err(e) => return Err(e),
        };
        if let Ok(view) = job_view(&job, Vec::new()) {
            progress.push((view, teams.get(&job.team_id).cloned().unwrap_or_default()));
        }
    }
    // One label set per job, for both families.
    let labelled: Vec<(&JobView, [String; 4])> = progress
        .iter()
        .map(|(view, team)| {
            let labels = [
                view.id.to_string(),
                view.name.clone(),
                team.clone(),
                store_status(view.status).as_str().to_owned(),
            ];
            (view, labels)
        })
        .collect();
    type Family = (&'static str, &'static str, fn(&JobView) -> f64);
    let families: [Family; 2] = [
        (
            "apex_job_progress",
            "Share of an unfinished job's evaluation budget done, [0, 1].",
            |v| v.progress,
        ),
        (
            "apex_job_evaluations",
            "Evaluations told to an unfinished job's optimiser so far.",
            |v| v.evaluations as f64,
        ),
    ];
    for (name, help, value) in families {
        out.family(name, help, "gauge");
        for (view, [id, job, team, status]) in &labelled {
            let labels = [
                ("job_id", id.as_str()),
                ("job", job.as_str()),
                ("team", team.as_str()),
                ("status", status.as_str()),
            ];
            out.sample(name, &labels, value(view));
        }
    }
    Ok(())
}

pub async fn not_found() -> ApiError {
    ApiError::not_found("route")
}

pub async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method-not-allowed",
        "Method not allowed",
        "this path does not take that method",
    )
}

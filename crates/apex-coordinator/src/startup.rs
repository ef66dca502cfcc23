//! Building and running the server (zero-to-production's `startup.rs`).

use std::collections::HashMap;
use std::future::Future;
use std::future::IntoFuture;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use apex_store::{Store, StoreError};
use axum::extract::DefaultBodyLimit;
use axum::routing::{get, patch, post};
use axum::Router;
use tokio::net::TcpListener;
use tokio::sync::{watch, Notify};
use tower_http::request_id::{PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::trace::TraceLayer;

use crate::auth::ADMIN_TEAM;
use crate::caches::ProblemCache;
use crate::config::Config;
use crate::driver::{self, DriverHandles};
use crate::plots;
use crate::routes;
use crate::state::AppState;

/// Why the coordinator could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum StartupError {
    #[error("opening the database")]
    Store(#[from] StoreError),
    #[error("listening on {addr}")]
    Bind {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("serving HTTP")]
    Serve(#[source] std::io::Error),
    /// A weak `APEX_ADMIN_TOKEN` or `APEX_WORKER_TOKEN`: bad input.
    #[error("{0}")]
    WeakCredential(String),
}

/// Every route of API v1 and the operational ones.
pub fn router(state: AppState) -> Router {
    let v1 = Router::new()
        .route("/jobs", post(routes::submit_job).get(routes::list_jobs))
        .route(
            "/jobs/{id}",
            get(routes::show_job).delete(routes::delete_job),
        )
        .route("/jobs/{id}/cancel", post(routes::cancel_job))
        .route("/jobs/{id}/pause", post(routes::pause_job))
        .route("/jobs/{id}/resume", post(routes::resume_job))
        .route("/jobs/{id}/front", get(routes::job_front))
        .route("/jobs/{id}/history", get(routes::job_history))
        .route("/problems", get(crate::problems::list_problems))
        .route(
            "/jobs/{id}/evaluations/{candidate}",
            get(routes::job_evaluation),
        )
        .route(
            "/jobs/{id}/solutions/{candidate}/timeseries",
            get(routes::job_timeseries),
        )
        .route("/jobs/{id}/events", get(routes::job_events))
        .route("/jobs/{id}/plots/front.svg", get(plots::front_svg))
        .route(
            "/jobs/{id}/plots/hypervolume.svg",
            get(plots::hypervolume_svg),
        )
        .route(
            "/jobs/{id}/solutions/{candidate}/plots/track_map.svg",
            get(plots::track_map_svg),
        )
        .route(
            "/jobs/{id}/solutions/{candidate}/plots/time_histories.svg",
            get(plots::time_histories_svg),
        )
        .route(
            "/jobs/{id}/solutions/{candidate}/plots/gg_diagram.svg",
            get(plots::gg_diagram_svg),
        )
        .route(
            "/jobs/{id}/solutions/{candidate}/variables",
            get(plots::solution_variables),
        )
        .route(
            "/workers",
            post(routes::register_worker).get(routes::list_workers),
        )
        .route(
            "/workers/{id}",
            axum::routing::delete(routes::deregister_worker),
        )
        .route("/workers/{id}/lease", post(routes::lease))
        .route("/workers/{id}/heartbeat", post(routes::heartbeat))
        .route(
            "/leases/{id}/report",
            post(routes::report).route_layer(axum::middleware::from_fn_with_state(
                state.clone(),
                grants_first,
            )),
        )
        .route("/leases/{id}/release", post(routes::release))
        .route(
            "/tokens",
            post(routes::create_token).get(routes::list_tokens),
        )
        .route("/tokens/{id}", axum::routing::delete(routes::revoke_token))
        .route(
            "/laps",
            post(crate::laps::submit_lap).get(crate::laps::list_laps),
        )
        .route("/laps/{id}", get(crate::laps::get_lap))
        .route("/laps/{id}/result", get(crate::laps::lap_result))
        .route("/laps/{id}/pause", post(crate::laps::pause_lap))
        .route("/laps/{id}/resume", post(crate::laps::resume_lap))
        .route("/laps/{id}/cancel", post(crate::laps::cancel_lap))
        .route("/laps/{id}/plots/{name}", get(crate::laps::lap_plot))
        .route("/teams", get(routes::list_teams))
        .route("/teams/{id}", patch(routes::update_team))
        .layer(axum::middleware::from_fn(run_to_completion));
    // The dashboard's page and assets: static, no state; the API and the
    // operational routes below are matched first, and anything else still
    // gets the problem+json 404.
    Router::new()
        .nest("/api/v1", v1)
        .merge(apex_dashboard::router())
        .route("/healthz", get(routes::healthz))
        .route("/readyz", get(routes::readyz))
        .route(
            "/metrics",
            get(routes::metrics).route_layer(axum::middleware::from_fn_with_state(
                state.clone(),
                metrics_token,
            )),
        )
        .fallback(routes::not_found)
        .method_not_allowed_fallback(routes::method_not_allowed)
        .layer(DefaultBodyLimit::max(apex_proto::MAX_BODY_BYTES))
        .layer(compression())
        // Each route's layers run after routing, so the matched route
        // template is known to the metrics and to the request's span.
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            http_metrics,
        ))
        .layer(PropagateRequestIdLayer::new(REQUEST_ID.clone()))
        .layer(TraceLayer::new_for_http().make_span_with(request_span))
        .layer(SetRequestIdLayer::new(REQUEST_ID.clone(), MakeRequestUuid))
        .layer(axum::middleware::map_request(drop_unusable_request_id))
        .with_state(state)
}

/// The header that carries a request's id: a client's own (kept when it
/// sends one of at most [`MAX_REQUEST_ID_CHARS`] visible characters), else
/// a fresh UUID; sent back on the response, and a field of the request's
/// span, so every log line of the request carries it.
pub const REQUEST_ID: axum::http::HeaderName = axum::http::HeaderName::from_static("x-request-id");

/// The longest request id taken from a client.
pub const MAX_REQUEST_ID_CHARS: usize = 128;

/// A fresh UUID for a request that brings no usable id of its own.
#[derive(Clone, Copy, Debug, Default)]
struct MakeRequestUuid;

impl tower_http::request_id::MakeRequestId for MakeRequestUuid {
    fn make_request_id<B>(
        &mut self,
        _request: &axum::http::Request<B>,
    ) -> Option<tower_http::request_id::RequestId> {
        axum::http::HeaderValue::from_str(&uuid::Uuid::new_v4().to_string())
            .ok()
            .map(tower_http::request_id::RequestId::new)
    }
}

/// The span of one request: `request{id=… method=… route=…}`, the route
/// being the matched template (`/api/v1/jobs/{id}`), never the raw path.
fn request_span<B>(request: &axum::http::Request<B>) -> tracing::Span {
    let id = request
        .headers()
        .get(&REQUEST_ID)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("-");
    let route = request
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map_or(crate::metrics::UNMATCHED_ROUTE, |m| m.as_str());
    tracing::info_span!("request", id = %id, method = %request.method(), route = %route)
}

/// A client's request id that is empty, too long or not visible ASCII is
/// dropped, so that a fresh one is made: ids go into every log line.
async fn drop_unusable_request_id(mut request: axum::extract::Request) -> axum::extract::Request {
    let usable = request.headers().get(&REQUEST_ID).map(|v| {
        let b = v.as_bytes();
        !b.is_empty() && b.len() <= MAX_REQUEST_ID_CHARS && b.iter().all(|c| c.is_ascii_graphic())
    });
    if usable == Some(false) {
        request.headers_mut().remove(&REQUEST_ID);
    }
    request
}

/// Counts and times every answered request by matched route template,
/// method and status (see `metrics.rs`).
async fn http_metrics(
    axum::extract::State(state): axum::extract::State<AppState>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    let started = std::time::Instant::now();
    let method = request.method().clone();
    let route = request
        .extensions()
        .get::<axum::extract::MatchedPath>()
        .map(|m| m.as_str().to_owned());
    let response = next.run(request).await;
    state.driver.telemetry.observe_request(
        route.as_deref().unwrap_or(crate::metrics::UNMATCHED_ROUTE),
        &method,
        response.status().as_u16(),
        started.elapsed(),
    );
    response
}

/// Responses compressed (brotli or gzip) where the client says it accepts
/// them: the dashboard's fronts, histories and SVG figures shrink 5–10×.
/// Not the event stream (each event must reach the browser as it is sent),
/// not bodies under 1 kB. Workers do not ask for it, so leases and reports
/// cost no compression.
fn compression(
) -> tower_http::compression::CompressionLayer<impl tower_http::compression::Predicate> {
    use tower_http::compression::predicate::{NotForContentType, Predicate, SizeAbove};
    tower_http::compression::CompressionLayer::new()
        .no_deflate()
        .no_zstd()
        .compress_when(
            SizeAbove::new(1024)
                .and(NotForContentType::GRPC)
                .and(NotForContentType::SSE),
        )
}

/// Runs each API request on its own task, so that a client that goes away
/// mid-request (a worker `kill -9`ed while reporting) does not cancel the
/// handler half-way through a database transaction: the write either
/// completes or fails as a whole, and the connection is returned clean.
async fn run_to_completion(
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    use tracing::Instrument as _;
    // In the request's span: the handler's log lines carry its id.
    match tokio::spawn(next.run(request).instrument(tracing::Span::current())).await {
        Ok(response) => response,
        Err(e) => crate::ApiError::internal(&e).into_response(),
    }
}

/// Holds a report back, before its body is read, while grants that a
/// generation write handed out are still being sent (see `waiting.rs`):
/// the herd gets its work first.
async fn grants_first(
    axum::extract::State(state): axum::extract::State<AppState>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    state
        .driver
        .waiting
        .grants_first(crate::waiting::GRANTS_FIRST_MAX)
        .await;
    next.run(request).await
}

/// With `APEX_METRICS_TOKEN` set, `/metrics` answers only a request that
/// presents it as a bearer token: 401 problem+json otherwise.
async fn metrics_token(
    axum::extract::State(state): axum::extract::State<AppState>,
    request: axum::extract::Request,
    next: axum::middleware::Next,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    if let Some(expected) = &state.config.metrics_token {
        let presented = request
            .headers()
            .get(axum::http::header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(crate::auth::bearer_secret);
        let ok = presented
            .is_some_and(|p| crate::auth::constant_time_eq(p.as_bytes(), expected.as_bytes()));
        if !ok {
            let mut response = crate::ApiError::unauthorized(
                "/metrics needs the metrics token (APEX_METRICS_TOKEN) as a bearer token",
            )
            .into_response();
            response.headers_mut().insert(
                axum::http::header::WWW_AUTHENTICATE,
                axum::http::HeaderValue::from_static("Bearer realm=\"apex metrics\""),
            );
            return response;
        }
    }
    next.run(request).await
}

/// A bound, not yet running coordinator.
///
/// Holds nothing the database does not also hold: dropping it (or killing
/// the process) loses no job, and a new `Application` on the same database
/// carries on where this one stopped.
pub struct Application {
    /// The real port (the configured one may be 0).
    port: u16,
    /// Bound in `build`, so a test knows the port before the server runs.
    listener: TcpListener,
    /// Store, configuration, admin team, the driver's wake-ups.
    state: AppState,
    /// Sending `true` stops the driver and ends long-polls and event streams.
    shutdown_tx: watch::Sender<bool>,
}

impl Application {
    /// Refuses weak credentials ([`Config::check_credentials`]), opens the
    /// database (applying migrations), makes sure the admin team exists,
    /// and binds the listener.
    pub async fn build(config: Config) -> Result<Application, StartupError> {
        config
            .check_credentials()
            .map_err(StartupError::WeakCredential)?;
        let store = Store::connect(&config.database_url).await?;
        Self::build_with_store(config, store).await
    }

    /// [`Application::build`] on an already open store.
    pub async fn build_with_store(
        config: Config,
        store: Store,
    ) -> Result<Application, StartupError> {
        config
            .check_credentials()
            .map_err(StartupError::WeakCredential)?;
        let listener = bind(&config.bind).await?;
        let port = local_port(&listener, &config.bind)?;
        let (shutdown_tx, shutdown_rx) = watch::channel(false);
        let state = app_state(config, store, shutdown_rx).await?;
        Ok(Application {
            port,
            listener,
            state,
            shutdown_tx,
        })
    }

    pub fn port(&self) -> u16 {
        self.port
    }

    /// The handlers' state (for tests that drive the router directly).
    pub fn state(&self) -> AppState {
        self.state.clone()
    }

    /// Serves until `shutdown` resolves, then stops taking connections,
    /// lets requests in flight finish (long-polls end at once), stops the
    /// driver and closes the database.
    pub async fn run_until_stopped(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), StartupError> {
        let Application {
            listener,
            state,
            shutdown_tx,
            ..
        } = self;
        let (driver, laps) = spawn_background(&state);
        let store = state.store.clone();
        let tx = shutdown_tx.clone();
        // `axum::serve` backs off by itself when `accept` fails (e.g. out of
        // file descriptors) instead of spinning; a graceful shutdown stops
        // accepting, then waits for the requests in flight — long-polls and
        // event streams watch the same signal and end at once.
        // With each connection's peer address: the brake on failed
        // authentications counts per client address.
        let served = axum::serve(
            listener,
            router(state).into_make_service_with_connect_info::<std::net::SocketAddr>(),
        )
        .with_graceful_shutdown(async move {
            shutdown.await;
            tracing::info!("shutting down");
            let _ = tx.send(true);
        })
        .await;
        let _ = shutdown_tx.send(true);
        if let Err(e) = driver.await {
            tracing::warn!(error = %e, "the driver task ended abnormally");
        }
        if let Err(e) = laps.await {
            tracing::warn!(error = %e, "the lap driver task ended abnormally");
        }
        store.close().await;
        served.map_err(StartupError::Serve)
    }
}

async fn bind(addr: &str) -> Result<TcpListener, StartupError> {
    TcpListener::bind(addr)
        .await
        .map_err(|source| StartupError::Bind {
            addr: addr.to_owned(),
            source,
        })
}

fn local_port(listener: &TcpListener, addr: &str) -> Result<u16, StartupError> {
    Ok(listener
        .local_addr()
        .map_err(|source| StartupError::Bind {
            addr: addr.to_owned(),
            source,
        })?
        .port())
}

/// The handlers' state on an open store: makes sure the admin team exists
/// and starts the dispatchers. `shutdown` turns true when the server stops.
async fn app_state(
    config: Config,
    store: Store,
    shutdown: watch::Receiver<bool>,
) -> Result<AppState, StartupError> {
    let admin_team = crate::auth::ensure_team(&store, ADMIN_TEAM).await?;
    // Results its workers report may serve every team from the cache.
    store.set_fleet_team(admin_team).await?;
    let lease_ms = config.lease_ms();
    let leases = crate::dispatch::LeaseDispatcher::start(store.clone(), lease_ms);
    let reports = crate::dispatch::ReportDispatcher::start(store.clone());
    Ok(AppState {
        store,
        leases,
        reports,
        gate: Arc::new(crate::auth::Gatekeeper::new(
            config.auth_failures_per_minute,
            config.token_cache_ttl,
        )),
        streams: crate::slots::StreamSlots::new(config.event_streams_per_token),
        setups: crate::slots::SetupSlots::new(config.setup_slots, config.setup_timeout),
        config: Arc::new(config),
        admin_team,
        problems: ProblemCache::default(),
        driver: DriverHandles {
            poke: Arc::new(Notify::new()),
            work: Arc::new(Notify::new()),
            waiting: crate::waiting::WaitingRoom::new(lease_ms),
            telemetry: Arc::new(crate::metrics::Telemetry::default()),
        },
        shutdown,
        workers: Arc::new(Mutex::new(HashMap::new())),
        figures: Default::default(),
        objectives: Default::default(),
        baselines: Default::default(),
        laps: Arc::new(Notify::new()),
    })
}

/// The background tasks: the optimiser driver and the lap driver.
fn spawn_background(
    state: &AppState,
) -> (tokio::task::JoinHandle<()>, tokio::task::JoinHandle<()>) {
    let driver = tokio::spawn(driver::run(
        state.store.clone(),
        state.problems.clone(),
        state.driver.clone(),
        state.config.driver_tick,
        state.shutdown.clone(),
    ));
    let laps = tokio::spawn(crate::laps::run(
        state.clone(),
        crate::laps::TICK,
        state.shutdown.clone(),
    ));
    (driver, laps)
}

// ---- listening before the database is ready -----------------------------------

/// The first wait between two attempts to open the database.
pub const CONNECT_RETRY_FIRST: Duration = Duration::from_millis(500);
/// The longest wait between two attempts (the backoff doubles up to it).
pub const CONNECT_RETRY_MAX: Duration = Duration::from_secs(30);

/// A coordinator that listens at once and opens the database behind it
/// (`apex serve`): while the store is not connected and migrated, `/healthz`
/// answers 200, `/readyz` and every other path 503 problem+json with
/// `Retry-After`; then the whole [`router`] serves on the same socket.
///
/// Opening the database is retried with exponential backoff
/// ([`CONNECT_RETRY_FIRST`] doubling to [`CONNECT_RETRY_MAX`], each failure
/// logged) for as long as the failure is one that may pass — the database
/// unreachable, starting, or shutting down ([`StoreError::is_transient`]);
/// any other failure (an unsupported URL, a refused password, a schema it
/// cannot run on) ends [`Launch::run_until_stopped`] with the error.
pub struct Launch {
    port: u16,
    listener: TcpListener,
    config: Config,
}

impl Launch {
    /// Refuses weak credentials and binds the listener; opens nothing yet.
    pub async fn bind(config: Config) -> Result<Launch, StartupError> {
        config
            .check_credentials()
            .map_err(StartupError::WeakCredential)?;
        let listener = bind(&config.bind).await?;
        let port = local_port(&listener, &config.bind)?;
        Ok(Launch {
            port,
            listener,
            config,
        })
    }

    /// The real port (the configured one may be 0).
    pub fn port(&self) -> u16 {
        self.port
    }

    /// Serves at once, opens the database (retrying), then serves the API
    /// until `shutdown` resolves — which also ends the retries.
    pub async fn run_until_stopped(
        self,
        shutdown: impl Future<Output = ()> + Send + 'static,
    ) -> Result<(), StartupError> {
        let Launch {
            listener, config, ..
        } = self;
        let (stop_tx, stop_rx) = watch::channel(false);
        tokio::spawn(async move {
            shutdown.await;
            tracing::info!("shutting down");
            let _ = stop_tx.send(true);
        });
        let ready: Arc<OnceLock<Router>> = Arc::new(OnceLock::new());
        let front = Router::new()
            .fallback(until_ready)
            .with_state(ready.clone());
        let mut stopped = stop_rx.clone();
        let server = tokio::spawn(
            axum::serve(
                listener,
                front.into_make_service_with_connect_info::<std::net::SocketAddr>(),
            )
            .with_graceful_shutdown(async move {
                let _ = stopped.wait_for(|s| *s).await;
            })
            .into_future(),
        );
        let mut stopping = stop_rx.clone();
        let opened = tokio::select! {
            opened = open_with_retry(&config, stop_rx.clone()) => opened,
            _ = stopping.wait_for(|s| *s) => None,
        };
        let (state, driver) = match opened {
            Some(Ok(state)) => {
                let driver = spawn_background(&state);
                let _ = ready.set(router(state.clone()));
                tracing::info!("the database is ready: serving the API");
                (Some(state), Some(driver))
            }
            None => (None, None),
            Some(Err(e)) => {
                server.abort();
                return Err(e);
            }
        };
        let served = match server.await {
            Ok(served) => served.map_err(StartupError::Serve),
            Err(e) => Err(StartupError::Serve(std::io::Error::other(e))),
        };
        if let Some((driver, laps)) = driver {
            if let Err(e) = driver.await {
                tracing::warn!(error = %e, "the driver task ended abnormally");
            }
            if let Err(e) = laps.await {
                tracing::warn!(error = %e, "the lap driver task ended abnormally");
            }
        }
        if let Some(state) = state {
            state.store.close().await;
        }
        served
    }
}

/// Opens the store and builds the handlers' state, retrying what may pass.
/// `None` when `stop` turned true first.
async fn open_with_retry(
    config: &Config,
    stop: watch::Receiver<bool>,
) -> Option<Result<AppState, StartupError>> {
    let mut delay = CONNECT_RETRY_FIRST;
    let mut attempt = 1u32;
    loop {
        let opened = match Store::connect(&config.database_url).await {
            Ok(store) => match app_state(config.clone(), store.clone(), stop.clone()).await {
                Ok(state) => Ok(state),
                Err(e) => {
                    store.close().await;
                    Err(e)
                }
            },
            Err(e) => Err(StartupError::Store(e)),
        };
        match opened {
            Ok(state) => return Some(Ok(state)),
            Err(StartupError::Store(e)) if e.is_transient() || e.is_unavailable() => {
                tracing::warn!(
                    attempt,
                    retry_in_ms = delay.as_millis() as u64,
                    error = %error_chain(&e),
                    "the database is not ready; trying again"
                );
            }
            Err(e) => {
                tracing::error!(error = %error_chain(&e), "cannot open the database");
                return Some(Err(e));
            }
        }
        if *stop.borrow() {
            return None;
        }
        tokio::time::sleep(delay).await;
        delay = (delay * 2).min(CONNECT_RETRY_MAX);
        attempt = attempt.saturating_add(1);
    }
}

/// An error and its causes, `: `-separated.
fn error_chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        out.push_str(": ");
        out.push_str(&c.to_string());
        cause = c.source();
    }
    out
}

/// Every request while the store is not ready (and, once it is, the
/// hand-over to the real router on the same connection).
async fn until_ready(
    axum::extract::State(ready): axum::extract::State<Arc<OnceLock<Router>>>,
    request: axum::extract::Request,
) -> axum::response::Response {
    use axum::response::IntoResponse;
    use tower::ServiceExt;
    if let Some(router) = ready.get() {
        return match router.clone().oneshot(request).await {
            Ok(response) => response,
            Err(never) => match never {},
        };
    }
    match request.uri().path() {
        "/healthz" => routes::healthz().await.into_response(),
        _ => crate::ApiError::unavailable(
            "the coordinator is starting: the database is not connected and migrated yet",
        )
        .into_response(),
    }
}

/// Resolves on Ctrl-C or, on Unix, SIGTERM (what `docker stop` and
/// Kubernetes send) — the one shutdown signal threaded through the server.
///
/// The handlers are installed when this is called (inside a runtime), not
/// when the future is first polled: a process that has said it is up (the
/// banner of `apex up`) and is then sent Ctrl-C stops in order, instead of
/// dying of the signal's default action because the task that waits for it
/// had not run yet.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> + Send + 'static {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, Signal, SignalKind};
        let interrupt = signal(SignalKind::interrupt());
        let terminate = signal(SignalKind::terminate());
        async fn received(signal: std::io::Result<Signal>) {
            match signal {
                Ok(mut s) => {
                    s.recv().await;
                }
                Err(_) => std::future::pending::<()>().await,
            }
        }
        async move {
            tokio::select! {
                () = received(interrupt) => {}
                () = received(terminate) => {}
            }
        }
    }
    #[cfg(not(unix))]
    {
        async {
            if tokio::signal::ctrl_c().await.is_err() {
                std::future::pending::<()>().await;
            }
        }
    }
}

//! `apex serve`: the HTTP coordinator (REST API v1) on SQLite or PostgreSQL.

use std::io::IsTerminal;
use std::time::Duration;

use anyhow::Context;
use apex_coordinator::{shutdown_signal, Config, Launch, StartupError};
use clap::Args;

use crate::cli_error::{CliResult, InputContext, RuntimeContext};

#[derive(Args)]
#[command(after_help = "Environment:\n  \
    APEX_ADMIN_TOKEN   the admin token (never taken from the command line; at least 32\n                     characters, not an example value: `openssl rand -hex 32`)\n  \
    APEX_WORKER_TOKEN  a fleet-wide worker token: role worker, serves every team's jobs\n                     (the same rules)\n  \
    APEX_METRICS_TOKEN when set, GET /metrics needs it as a bearer token (the same rules);\n                     unset, /metrics is open\n  \
    APEX_DATABASE_URL  default of --database\n  \
    APEX_BIND          default of --bind\n  \
    PGPASSWORD         the PostgreSQL password when the URL has none (so that `@`, `/`\n                     or `:` in it cannot break the URL); also PGUSER, PGHOST, PGSSLMODE…")]
pub struct ServeArgs {
    /// Database URL: `sqlite://apex.db?mode=rwc` (one file) or `postgres://user@host/db`.
    #[arg(
        long,
        env = "APEX_DATABASE_URL",
        default_value = "sqlite://apex.db?mode=rwc"
    )]
    pub database: String,
    /// Address to listen on.
    #[arg(long, env = "APEX_BIND", default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// How long a lease lasts unless a heartbeat extends it [ms].
    #[arg(long, default_value_t = 60_000)]
    pub lease_ms: u64,
    /// How often workers heartbeat [ms].
    #[arg(long, default_value_t = 10_000)]
    pub heartbeat_ms: u64,
    /// Failed authentications one client address may make per minute before
    /// its requests with unknown tokens get 429 for the rest of the minute
    /// (docs/security.md).
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u32).range(1..))]
    pub auth_failures_per_minute: u32,
    /// Longest a lease long-poll is held [ms], whatever the worker's
    /// `wait_ms` asks (1 to 60000): lower it behind a proxy that cuts idle
    /// connections sooner.
    #[arg(long, default_value_t = apex_proto::MAX_LEASE_WAIT_MS, value_parser = clap::value_parser!(u64).range(1..=apex_proto::MAX_LEASE_WAIT_MS))]
    pub max_lease_wait_ms: u64,
}

pub fn run(args: ServeArgs) -> CliResult {
    // The admin token is read from the environment only, never from the
    // command line (where `ps` would show it), and never printed.
    let admin_token = std::env::var("APEX_ADMIN_TOKEN")
        .ok()
        .filter(|t| !t.trim().is_empty());
    let worker_token = std::env::var("APEX_WORKER_TOKEN")
        .ok()
        .filter(|t| !t.trim().is_empty());
    let metrics_token = std::env::var("APEX_METRICS_TOKEN")
        .ok()
        .filter(|t| !t.trim().is_empty());
    if args.lease_ms == 0 || args.heartbeat_ms == 0 {
        return Err(anyhow::anyhow!(
            "--lease-ms and --heartbeat-ms must be positive"
        ))
        .input_err();
    }
    let config = Config {
        database_url: args.database,
        bind: args.bind,
        admin_token,
        worker_token,
        metrics_token,
        lease_duration: Duration::from_millis(args.lease_ms),
        heartbeat_interval: Duration::from_millis(args.heartbeat_ms),
        auth_failures_per_minute: args.auth_failures_per_minute,
        max_lease_wait: Duration::from_millis(args.max_lease_wait_ms),
        ..Config::default()
    };
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")
        .runtime_err()?;
    runtime.block_on(async move {
        let has_admin = config.admin_token.is_some();
        // Listens at once: /healthz answers while the database is opened
        // (retried with backoff), /readyz turns 200 when it is ready.
        let app = match Launch::bind(config).await {
            Ok(app) => app,
            // A weak credential is bad input: exit 2 with the reason.
            Err(StartupError::WeakCredential(why)) => {
                return Err(anyhow::anyhow!("{why}")).input_err()
            }
            Err(e) => return Err(e).context("starting the coordinator").runtime_err(),
        };
        let stop = shutdown_signal();
        eprintln!("apex coordinator listening on port {}", app.port());
        if !has_admin {
            eprintln!("note: APEX_ADMIN_TOKEN is not set: no token can be created over the API");
        }
        app.run_until_stopped(stop)
            .await
            .context("serving")
            .runtime_err()
    })
}

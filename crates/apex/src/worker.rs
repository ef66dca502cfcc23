//! `apex worker`: evaluate candidates for one or more coordinators until
//! SIGTERM or Ctrl-C (see the `apex-worker` crate for the behaviour).

use std::time::Duration;

use anyhow::anyhow;
use apex_coordinator::shutdown_signal;
use apex_worker::{WorkerConfig, WorkerError};
use clap::Args;

use crate::cli_error::{CliError, CliResult, RuntimeContext};

#[derive(Args)]
pub struct WorkerArgs {
    /// Coordinator URL(s), comma-separated; the next is tried when one is unreachable.
    #[arg(long, env = "APEX_URL", value_delimiter = ',', required = true)]
    pub coordinator: Vec<String>,
    /// A file holding the worker token (role `worker`), e.g. a mounted
    /// secret. Give the token this way or in APEX_TOKEN: not as `--token`.
    #[arg(long, conflicts_with = "token")]
    pub token_file: Option<std::path::PathBuf>,
    /// The worker token itself. Discouraged: every user of the machine sees
    /// a command line (`ps`); use APEX_TOKEN or --token-file.
    #[arg(long, env = "APEX_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// Evaluation threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Candidates per lease, fixed [default: sized by --batch-time-ms].
    #[arg(long, conflicts_with = "batch_time_ms")]
    pub batch: Option<u32>,
    /// Size each lease to about this much evaluation on the threads [ms],
    /// from the time the last batches took (at most 1000 candidates).
    #[arg(long, default_value_t = DEFAULT_BATCH_TIME_MS)]
    pub batch_time_ms: u64,
    /// Name shown by the coordinator [default: host name and process id].
    #[arg(long)]
    pub name: Option<String>,
    /// On SIGTERM/Ctrl-C, how long the batch in hand may take to finish and be reported [s].
    #[arg(long, default_value_t = 10.0)]
    pub grace_s: f64,
    /// Long-poll wait of a lease request [ms].
    #[arg(long, default_value_t = 10_000)]
    pub lease_wait_ms: u64,
    /// Rewrite FILE with the current Unix time [s] whenever the worker's
    /// control loop turns (each lease request, retry and heartbeat, also
    /// while a batch is evaluated): a liveness check reads it, e.g.
    /// `test $(( $(date +%s) - $(cat FILE) )) -lt 120`.
    #[arg(long, value_name = "FILE")]
    pub alive_file: Option<std::path::PathBuf>,
}

/// A worker's default lease size: about this much evaluation [ms].
pub const DEFAULT_BATCH_TIME_MS: u64 = 200;

/// Leases sized to about `ms` of evaluation, at most the API's largest.
pub fn time_sized(config: &mut WorkerConfig, ms: u64) {
    config.batch = apex_proto::MAX_LEASE_BATCH;
    config.batch_time = Some(Duration::from_millis(ms));
}

pub fn run(args: WorkerArgs) -> CliResult {
    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .try_init();

    if !(args.grace_s.is_finite() && args.grace_s >= 0.0) {
        return Err(CliError::Input(anyhow!(
            "--grace-s must be a non-negative number of seconds, not {}",
            args.grace_s
        )));
    }
    let token = worker_token(args.token_file.as_deref(), args.token)?;
    let mut config = WorkerConfig::new(args.coordinator, token);
    if let Some(t) = args.threads {
        config.threads = t;
    }
    match args.batch {
        Some(b) => config.batch = b,
        None => time_sized(&mut config, args.batch_time_ms),
    }
    if let Some(n) = args.name {
        config.name = n;
    }
    config.shutdown_grace = Duration::from_secs_f64(args.grace_s);
    config.lease_wait = Duration::from_millis(args.lease_wait_ms);
    if let Some(path) = args.alive_file {
        // Bad input now rather than a warning per loop later.
        std::fs::write(&path, "0\n").map_err(|e| {
            CliError::Input(anyhow!(
                "--alive-file {}: cannot write it: {e}",
                path.display()
            ))
        })?;
        config.alive_file = Some(path);
    }

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .runtime_err()?;
    let stats = runtime
        .block_on(async { apex_worker::run(config, shutdown_signal()).await })
        .map_err(|e| match e {
            WorkerError::Config(_) | WorkerError::Unauthorized { .. } => {
                CliError::Input(anyhow!(e))
            }
            other => CliError::Runtime(anyhow!(other)),
        })?;
    eprintln!(
        "worker stopped: {} leases, {} evaluations, {} results accepted, {} reports refused, {} leases released, {} leases lost",
        stats.leases,
        stats.evaluations,
        stats.results_accepted,
        stats.reports_refused,
        stats.releases,
        stats.leases_lost
    );
    Ok(())
}

/// The token from `--token-file`, else `APEX_TOKEN` or `--token` (clap
/// reads both into `token`); a token on the command line itself is warned
/// about, since `ps` shows it to every user of the machine.
fn worker_token(file: Option<&std::path::Path>, token: Option<String>) -> CliResult<String> {
    if let Some(path) = file {
        let text = std::fs::read_to_string(path)
            .map_err(|e| CliError::Input(anyhow!("--token-file {}: {e}", path.display())))?;
        let token = text.trim();
        if token.is_empty() || token.lines().count() != 1 {
            return Err(CliError::Input(anyhow!(
                "--token-file {}: the file must hold the token alone, on one line",
                path.display()
            )));
        }
        return Ok(token.to_owned());
    }
    let from_env = std::env::var("APEX_TOKEN").ok();
    match token.filter(|t| !t.trim().is_empty()) {
        Some(t) => {
            if from_env.as_deref() != Some(t.as_str()) {
                eprintln!(
                    "warning: --token puts the token on the command line, where `ps` shows it; \
                     use APEX_TOKEN or --token-file"
                );
            }
            Ok(t)
        }
        None => Err(CliError::Input(anyhow!(
            "no worker token: set APEX_TOKEN or pass --token-file FILE"
        ))),
    }
}

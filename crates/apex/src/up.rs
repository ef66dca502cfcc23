//! `apex up`: everything on one machine in one process — the coordinator on
//! an SQLite file, workers on all cores, and the team dashboard — so a new
//! user watches an optimisation with one command.

use std::io::IsTerminal;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{anyhow, Context};
use apex_coordinator::{shutdown_signal, Application, Config};
use apex_proto::{JobSubmission, JobView};
use apex_worker::WorkerConfig;
use clap::Args;
use tokio::sync::watch;

use crate::cli_error::{CliError, CliResult, InputContext, RuntimeContext};

/// The demo jobs, by name: submitted by `--demo` unless a job of that name
/// is already in the database (a restart resumes them instead).
const DEMO_CORNER: &str = "paper-corner";
const DEMO_ZDT1: &str = "zdt1-demo";

/// The long help of `apex up` (set on the subcommand in `main.rs`, where
/// clap takes a subcommand's help from).
pub const LONG_ABOUT: &str =
    "Runs the coordinator (REST API v1 and the team dashboard) on an SQLite \
file in DIR, with in-process workers on all cores, until Ctrl-C or SIGTERM.\n\n\
It prints the dashboard's URL with a one-click sign-in (`#token=…`: the fragment \
never reaches the server) and the admin token. The token is APEX_ADMIN_TOKEN when \
set, otherwise one generated on the first start and kept in DIR/admin-token \
(mode 0600), so a restart keeps it.\n\n\
Ctrl-C/SIGTERM stops cleanly: the workers finish or hand back their batch, then \
the coordinator shuts down. Starting again on the same DIR resumes unfinished jobs.";

#[derive(Args)]
#[command(
    after_help = "Pages: #/jobs (list, progress, submit), #/jobs/ID (front, convergence, \
pause/resume/cancel, downloads), #/jobs/ID/solutions/CAND (track map, time histories, \
gg-diagram, variables), #/workers.\n\n\
Environment:\n  \
    APEX_ADMIN_TOKEN   the admin token (else DIR/admin-token)\n  \
    APEX_BIND          default of --bind\n  \
    RUST_LOG           log filter (default: warn)"
)]
pub struct UpArgs {
    /// Data folder (created if missing): the SQLite database and the admin token.
    #[arg(long, value_name = "DIR", default_value = "apex-data")]
    pub data: PathBuf,
    /// Address to listen on (the dashboard and the API).
    #[arg(long, env = "APEX_BIND", default_value = "127.0.0.1:8080")]
    pub bind: String,
    /// Evaluation threads of the in-process workers [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also submit the paper's corner job (population 100, 100 generations,
    /// gamultiobj preset, seed 1) and a small ZDT1 job, unless jobs of those
    /// names exist already.
    #[arg(long)]
    pub demo: bool,
}

pub fn run(args: UpArgs) -> CliResult {
    if args.threads == Some(0) {
        return Err(CliError::Input(anyhow!("--threads must be at least 1")));
    }
    let bind: SocketAddr = args
        .bind
        .parse()
        .with_context(|| {
            format!(
                "--bind `{}` is not an address like 127.0.0.1:8080",
                args.bind
            )
        })
        .input_err()?;
    std::fs::create_dir_all(&args.data)
        .with_context(|| format!("creating the data folder {}", args.data.display()))
        .input_err()?;
    let data = args
        .data
        .canonicalize()
        .with_context(|| format!("opening the data folder {}", args.data.display()))
        .input_err()?;
    // One `apex up` per data folder: the lock is held until this returns.
    let _lock = lock_data_folder(&data)?;
    let worker_id = worker_identity(&data).runtime_err()?;
    let token = admin_token(&data).runtime_err()?;
    let database_url = format!("sqlite://{}?mode=rwc", data.join("apex.db").display());

    let _ = tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();

    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
        .runtime_err()?;
    runtime.block_on(serve(Up {
        data,
        database_url,
        bind: args.bind,
        local: local_address(bind),
        token,
        threads,
        demo: args.demo,
        worker_id,
    }))
}

struct Up {
    data: PathBuf,
    database_url: String,
    bind: String,
    /// Where this process reaches its own server (and the URL printed).
    local: SocketAddr,
    token: String,
    threads: usize,
    demo: bool,
    /// The in-process workers' id, kept in `DIR/worker-id`.
    worker_id: uuid::Uuid,
}

async fn serve(up: Up) -> CliResult {
    let config = Config {
        database_url: up.database_url.clone(),
        bind: up.bind.clone(),
        admin_token: Some(up.token.clone()),
        // The in-process workers use the admin token, which may act as a worker.
        worker_token: None,
        ..Config::default()
    };
    let app = match Application::build(config).await {
        Ok(app) => app,
        // A weak APEX_ADMIN_TOKEN is bad input: exit 2 with the reason.
        Err(apex_coordinator::StartupError::WeakCredential(why)) => {
            return Err(CliError::Input(anyhow!("{why}")))
        }
        Err(e) => return Err(e).context("starting the coordinator").runtime_err(),
    };
    let base = format!("http://{}:{}", host_for_url(up.local.ip()), app.port());

    // One signal stops everything, in order: the workers first (they finish
    // or release their batch while the coordinator still answers), then the
    // coordinator.
    let (stop_tx, stop_rx) = watch::channel(false);
    let signal = shutdown_signal();
    tokio::spawn(async move {
        signal.await;
        let _ = stop_tx.send(true);
    });
    let (workers_done_tx, workers_done_rx) = tokio::sync::oneshot::channel::<()>();
    let mut coordinator_stop = stop_rx.clone();
    let server = tokio::spawn(app.run_until_stopped(async move {
        let _ = coordinator_stop.wait_for(|s| *s).await;
        let _ = workers_done_rx.await;
    }));

    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .context("setting up the HTTP client")
        .runtime_err()?;
    let submitted = if up.demo {
        submit_demo(&http, &base, &up.token).await?
    } else {
        Vec::new()
    };

    // The banner goes to stdout, the stop lines to stderr; neither panics
    // when the reader has gone (Ctrl-C also ends a `| tee`): the stop still
    // runs to the end.
    let mut banner = vec![
        "Apex is up.".to_owned(),
        String::new(),
        format!("  Dashboard  {base}/#token={}", up.token),
        format!("  API        {base}/api/v1   (Authorization: Bearer <token>)"),
        format!("  Token      {}", up.token),
        format!("  Data       {}", up.data.display()),
        format!(
            "  Workers    {} evaluation thread{} in this process",
            up.threads,
            if up.threads == 1 { "" } else { "s" }
        ),
    ];
    for line in &submitted {
        banner.push(format!("  Demo       {line}"));
    }
    banner.push(String::new());
    banner.push(
        "Open the dashboard link to sign in. Ctrl-C stops; starting again resumes.".to_owned(),
    );
    say_out(&banner.join("\n"));

    let mut worker_config = WorkerConfig::new(vec![base.clone()], up.token.clone());
    worker_config.threads = up.threads;
    crate::worker::time_sized(&mut worker_config, crate::worker::DEFAULT_BATCH_TIME_MS);
    worker_config.name = "apex up (in-process)".into();
    // One identity across restarts: the same row, not a new one each time.
    worker_config.worker_id = Some(up.worker_id);
    // Short long-polls: on Ctrl-C the coordinator waits for the workers, and
    // a worker notices the stop between two lease requests.
    worker_config.lease_wait = Duration::from_secs(2);
    let mut worker_stop = stop_rx.clone();
    let worker = apex_worker::run(worker_config, async move {
        let _ = worker_stop.wait_for(|s| *s).await;
    })
    .await;
    match &worker {
        Ok(stats) => say_err(&format!(
            "workers stopped: {} evaluations, {} results accepted, {} leases released{}",
            stats.evaluations,
            stats.results_accepted,
            stats.releases,
            if stats.deregistered {
                ", deregistered"
            } else {
                ""
            }
        )),
        Err(e) => say_err(&format!("error: the in-process workers stopped: {e}")),
    }
    let _ = workers_done_tx.send(());
    // The workers may have ended on an error before any signal: keep serving
    // the dashboard until asked to stop.
    let mut wait_stop = stop_rx;
    let _ = wait_stop.wait_for(|s| *s).await;
    server
        .await
        .context("the coordinator task")
        .runtime_err()?
        .context("serving")
        .runtime_err()?;
    say_err("apex up stopped (database checkpointed)");
    Ok(())
}

/// A line on stdout; a closed pipe (the reader is gone) is not an error.
fn say_out(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = writeln!(out, "{text}").and_then(|()| out.flush());
}

/// A line on stderr; a closed pipe is not an error.
fn say_err(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{text}");
}

/// Holds an exclusive OS lock on `DIR/apex.lock` (released when the process
/// ends, however it ends): a second `apex up` on the folder is bad input.
fn lock_data_folder(data: &Path) -> CliResult<std::fs::File> {
    use std::io::{Read, Seek, Write};
    let path = data.join("apex.lock");
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))
        .runtime_err()?;
    match file.try_lock() {
        Ok(()) => {
            // The holder's process id, for the message of the next one.
            let _ = file
                .set_len(0)
                .and_then(|()| file.rewind())
                .and_then(|()| writeln!(file, "{}", std::process::id()));
            Ok(file)
        }
        Err(std::fs::TryLockError::WouldBlock) => {
            let mut pid = String::new();
            let _ = file.read_to_string(&mut pid);
            let pid = pid.trim();
            Err(CliError::Input(anyhow!(
                "the data folder {} is in use by another `apex up`{}: stop it first, or give \
                 this one another --data",
                data.display(),
                if pid.is_empty() {
                    String::new()
                } else {
                    format!(" (process {pid})")
                }
            )))
        }
        Err(std::fs::TryLockError::Error(e)) => Err(e)
            .with_context(|| format!("locking {}", path.display()))
            .runtime_err(),
    }
}

/// The in-process workers' id, generated on the first start and kept in
/// `DIR/worker-id`, so that a restart is the same worker, not a new row.
fn worker_identity(data: &Path) -> anyhow::Result<uuid::Uuid> {
    let path = data.join("worker-id");
    match std::fs::read_to_string(&path) {
        Ok(text) if !text.trim().is_empty() => {
            return text.trim().parse().with_context(|| {
                format!(
                    "{} does not hold a worker id (delete it to get a new one)",
                    path.display()
                )
            })
        }
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    }
    let id = uuid::Uuid::new_v4();
    std::fs::write(&path, format!("{id}\n"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(id)
}

/// Submits the demo jobs that are not in the database yet; returns one line
/// per demo job for the banner.
async fn submit_demo(http: &reqwest::Client, base: &str, token: &str) -> CliResult<Vec<String>> {
    let existing: Vec<JobView> = http
        .get(format!("{base}/api/v1/jobs"))
        .bearer_auth(token)
        .send()
        .await
        .and_then(|r| r.error_for_status())
        .context("listing the jobs")
        .runtime_err()?
        .json()
        .await
        .context("reading the job list")
        .runtime_err()?;
    let demos: [JobSubmission; 2] = [
        serde_json::from_value(serde_json::json!({
            "name": DEMO_CORNER,
            "problem": {"name": "corner"},
            "algorithm": {"population": 100, "generations": 100, "seed": 1, "preset": "gamultiobj"}
        }))
        .runtime_err()?,
        serde_json::from_value(serde_json::json!({
            "name": DEMO_ZDT1,
            "problem": {"name": "zdt1"},
            "algorithm": {"population": 40, "generations": 60, "seed": 1, "preset": "gamultiobj"}
        }))
        .runtime_err()?,
    ];
    let mut lines = Vec::new();
    for demo in demos {
        if let Some(job) = existing.iter().find(|j| j.name == demo.name) {
            lines.push(format!(
                "{} ({}) already there: {:?}, {} of {} evaluations",
                job.name, job.problem.name, job.status, job.evaluations, job.budget_evaluations
            ));
            continue;
        }
        let r = http
            .post(format!("{base}/api/v1/jobs"))
            .bearer_auth(token)
            .json(&demo)
            .send()
            .await
            .with_context(|| format!("submitting the demo job {}", demo.name))
            .runtime_err()?;
        if !r.status().is_success() {
            let status = r.status();
            let body = r.text().await.unwrap_or_default();
            return Err(CliError::Runtime(anyhow!(
                "submitting the demo job {}: {status}: {body}",
                demo.name
            )));
        }
        let job: JobView = r.json().await.runtime_err()?;
        lines.push(format!(
            "{} ({}) submitted: {} evaluations",
            job.name, job.problem.name, job.budget_evaluations
        ));
    }
    Ok(lines)
}

/// `APEX_ADMIN_TOKEN` if set; else the token kept in `DIR/admin-token`,
/// created (random, mode 0600) on the first start.
fn admin_token(data: &Path) -> anyhow::Result<String> {
    if let Some(t) = std::env::var("APEX_ADMIN_TOKEN")
        .ok()
        .map(|t| t.trim().to_owned())
        .filter(|t| !t.is_empty())
    {
        return Ok(t);
    }
    let path = data.join("admin-token");
    match std::fs::read_to_string(&path) {
        Ok(text) if !text.trim().is_empty() => return Ok(text.trim().to_owned()),
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    }
    // Two v4 UUIDs: 244 random bits from the operating system's generator.
    let token = format!(
        "apex_{}{}",
        uuid::Uuid::new_v4().simple(),
        uuid::Uuid::new_v4().simple()
    );
    write_private(&path, &(token.clone() + "\n"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(token)
}

/// Writes a file only its owner may read.
fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.mode(0o600);
    }
    let mut f = options.open(path)?;
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        f.set_permissions(std::fs::Permissions::from_mode(0o600))?;
    }
    f.write_all(text.as_bytes())
}

/// The address this process uses to reach its own server: a wildcard bind
/// (`0.0.0.0`, `::`) is reached on loopback.
fn local_address(bind: SocketAddr) -> SocketAddr {
    let ip = match bind.ip() {
        IpAddr::V4(v4) if v4.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(v6) if v6.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        ip => ip,
    };
    SocketAddr::new(ip, bind.port())
}

fn host_for_url(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generated_token_is_kept_private_and_reused() {
        if std::env::var_os("APEX_ADMIN_TOKEN").is_some() {
            return;
        }
        let dir = tempfile::tempdir().expect("tempdir");
        let first = admin_token(dir.path()).expect("token");
        assert!(first.starts_with("apex_") && first.len() > 60, "{first}");
        assert_eq!(admin_token(dir.path()).expect("again"), first);
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(dir.path().join("admin-token"))
                .expect("file")
                .permissions()
                .mode();
            assert_eq!(mode & 0o777, 0o600);
        }
        let other = tempfile::tempdir().expect("tempdir");
        assert_ne!(admin_token(other.path()).expect("token"), first);
    }

    #[test]
    fn a_wildcard_bind_is_reached_on_loopback() {
        let a = local_address("0.0.0.0:8080".parse().expect("addr"));
        assert_eq!(a.to_string(), "127.0.0.1:8080");
        let b = local_address("192.168.1.5:9000".parse().expect("addr"));
        assert_eq!(b.to_string(), "192.168.1.5:9000");
    }
}

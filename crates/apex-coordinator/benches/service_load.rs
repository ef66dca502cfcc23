//! The coordinator under load, through real HTTP on loopback.
//!
//! ```sh
//! cargo bench -p apex-coordinator --bench service_load            # both parts, both engines
//! cargo bench -p apex-coordinator --bench service_load -- throughput sqlite
//! cargo bench -p apex-coordinator --bench service_load -- long-poll postgres
//! ```
//!
//! The coordinator runs in this process on its own two-thread tokio runtime
//! (as `apex serve` does on this 2-core machine), on SQLite (a temporary
//! file) or PostgreSQL (a fresh database on `APEX_TEST_POSTGRES_URL`, default
//! `postgres://postgres@127.0.0.1:5432/test`, dropped afterwards). The
//! simulated workers are HTTP clients on a second runtime of the same
//! process; they evaluate ZDT1 (a few hundred nanoseconds: the "zero-cost
//! problem"), so what is measured is the coordinator: HTTP, JSON, auth, the
//! store's lease and report transactions, and the optimiser's generation
//! advances.
//!
//! **throughput** — `APEX_BENCH_CLIENTS` workers each loop lease (batches of
//! 100) → evaluate → report on one ZDT1 job of population 1000; the figure
//! is evaluations leased *and* reported per second over the whole job,
//! generation advances included. The default is as many workers as a
//! generation has batches (population / batch, 10), so that a generation
//! goes out in one round and the figure is what the coordinator sustains:
//! with 4 workers (the default until 2026-12-15) a generation takes three
//! rounds of lease and report round trips, and the figure is partly the
//! workers' own waiting.
//!
//! **long-poll** — 1000 workers hold a long-poll lease request each on an
//! empty queue; then a job of population 10 000 is submitted, so that every
//! worker gets a batch of 10 in each generation. Every generation is a herd:
//! all 1000 wake at once. The latency of a grant is the time from the moment
//! the generation's work became available (taken as the first grant of that
//! generation any worker saw) — or from the request, if it came later — to
//! the arrival of this worker's grant (its headers). The simulated workers
//! stand in for machines of their own but share the coordinator's two
//! cores, so each one lets the others see their answers (one
//! `yield_now`) before it parses its batch. `APEX_BENCH_EVAL_MS` makes each
//! worker take that long over a batch before reporting (default 0: at once).
//! Reported: p50, p99 and max over all grants of all generations, each
//! generation's own percentiles, and the number of requests that found
//! nothing. `APEX_BENCH_TRACE=1` also prints when each generation's first
//! grant arrived (CLOCK_MONOTONIC, as `perf record -k CLOCK_MONOTONIC`).
//!
//! The process allocates with mimalloc, as the `apex` binary does.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use apex_coordinator::{Application, Config};
use apex_proto::{
    Evaluation, JobView, LeaseGrant, LeaseRequest, ReportItem, ReportRequest, WorkerRegistered,
    WorkerRegistration,
};
use serde_json::json;
use tokio::sync::watch;

/// As in the `apex` binary (`crates/apex/src/main.rs`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

const ADMIN: &str = "bench-admin-token-0123456789abcdef0123456789";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    Sqlite,
    Postgres,
}

/// A database for one measurement, removed afterwards.
struct Database {
    url: String,
    _dir: Option<tempfile::TempDir>,
    drop_pg: Option<(String, String)>,
}

impl Database {
    fn sqlite() -> Database {
        let dir = tempfile::tempdir().expect("temp dir");
        let url = format!(
            "sqlite://{}?mode=rwc",
            dir.path().join("bench.db").display()
        );
        Database {
            url,
            _dir: Some(dir),
            drop_pg: None,
        }
    }

    async fn postgres() -> Option<Database> {
        use sqlx::Connection;
        let base = std::env::var("APEX_TEST_POSTGRES_URL")
            .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".to_owned());
        let mut admin = match sqlx::PgConnection::connect(&base).await {
            Ok(c) => c,
            Err(e) => {
                println!("postgres: unreachable at {base} ({e}), skipped");
                return None;
            }
        };
        let name = format!("apex_bench_{}", uuid::Uuid::new_v4().simple());
        sqlx::query(&format!("CREATE DATABASE {name}"))
            .execute(&mut admin)
            .await
            .expect("create database");
        let root = base.rsplit_once('/').map_or(base.as_str(), |(r, _)| r);
        Some(Database {
            url: format!("{root}/{name}"),
            _dir: None,
            drop_pg: Some((base.clone(), name)),
        })
    }

    async fn open(engine: Engine) -> Option<Database> {
        match engine {
            Engine::Sqlite => Some(Database::sqlite()),
            Engine::Postgres => Database::postgres().await,
        }
    }

    async fn remove(self) {
        use sqlx::Connection;
        if let Some((base, name)) = self.drop_pg {
            if let Ok(mut c) = sqlx::PgConnection::connect(&base).await {
                let _ = sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
                    .execute(&mut c)
                    .await;
            }
        }
    }
}

/// A coordinator on its own runtime and thread.
struct Server {
    base: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    fn start(database_url: &str) -> Server {
        let config = Config {
            database_url: database_url.to_owned(),
            bind: "127.0.0.1:0".into(),
            admin_token: Some(ADMIN.into()),
            ..Config::default()
        };
        let (port_tx, port_rx) = std::sync::mpsc::channel();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(env_or("APEX_BENCH_SERVER_THREADS", 2))
                // Named apart from the clients' threads, for profilers.
                .thread_name("coordinator")
                .enable_all()
                .build()
                .expect("server runtime");
            rt.block_on(async move {
                let app = Application::build(config).await.expect("coordinator");
                port_tx.send(app.port()).expect("port");
                app.run_until_stopped(async {
                    let _ = stop_rx.await;
                })
                .await
                .expect("serving");
            });
        });
        let port = port_rx
            .recv_timeout(Duration::from_secs(30))
            .expect("coordinator started");
        Server {
            base: format!("http://127.0.0.1:{port}/api/v1"),
            stop: Some(stop_tx),
            thread: Some(thread),
        }
    }

    fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// ZDT1 (Zitzler, Deb & Thiele 2000): f1 = x1, g = 1 + 9 Σ_{i≥2} xi / (n − 1),
/// f2 = g (1 − √(f1/g)).
fn zdt1(x: &[f64]) -> Evaluation {
    let f1 = x[0];
    let g = 1.0 + 9.0 * x[1..].iter().sum::<f64>() / (x.len() - 1) as f64;
    Evaluation {
        objectives: vec![f1, g * (1.0 - (f1 / g).sqrt())],
        violation: 0.0,
        metrics: Vec::new(),
        failure: None,
    }
}

struct Client {
    http: reqwest::Client,
    base: String,
    /// A stored worker token (as real workers have: hashed, looked up per request).
    worker_token: String,
}

impl Client {
    async fn new(base: &str) -> Client {
        let http = reqwest::Client::builder()
            .pool_max_idle_per_host(2000)
            .timeout(Duration::from_secs(120))
            .build()
            .expect("http client");
        let created: apex_proto::TokenCreated = http
            .post(format!("{base}/tokens"))
            .bearer_auth(ADMIN)
            .json(&json!({"team": "admin", "role": "worker"}))
            .send()
            .await
            .expect("create token")
            .json()
            .await
            .expect("token");
        Client {
            http,
            base: base.to_owned(),
            worker_token: created.token,
        }
    }

    async fn submit(&self, population: usize, generations: u32) -> JobView {
        let r = self
            .http
            .post(format!("{}/jobs", self.base))
            .bearer_auth(ADMIN)
            .json(&json!({
                "name": "bench",
                "problem": {"name": "zdt1"},
                "algorithm": {"population": population, "generations": generations, "seed": 1, "preset": "deb"},
            }))
            .send()
            .await
            .expect("submit");
        assert!(r.status().is_success(), "submit: {}", r.status());
        r.json().await.expect("job view")
    }

    async fn job(&self, id: uuid::Uuid) -> JobView {
        self.http
            .get(format!("{}/jobs/{id}", self.base))
            .bearer_auth(ADMIN)
            .send()
            .await
            .expect("show job")
            .json()
            .await
            .expect("job view")
    }

    async fn register(&self, name: &str) -> uuid::Uuid {
        let r: WorkerRegistered = self
            .http
            .post(format!("{}/workers", self.base))
            .bearer_auth(&self.worker_token)
            .json(&WorkerRegistration {
                name: name.to_owned(),
                problems: vec!["zdt1".into()],
                threads: 1,
                worker_id: None,
                evaluation_version: None,
            })
            .send()
            .await
            .expect("register")
            .json()
            .await
            .expect("registered");
        r.worker_id
    }

    /// `None` on 204 (nothing within the wait).
    async fn lease(&self, worker: uuid::Uuid, max: u32, wait_ms: u64) -> Option<LeaseGrant> {
        self.lease_timed(worker, max, wait_ms).await.0
    }

    /// [`Client::lease`], and when the answer's headers arrived (the
    /// coordinator's latency, without this client's parsing of the body).
    async fn lease_timed(
        &self,
        worker: uuid::Uuid,
        max: u32,
        wait_ms: u64,
    ) -> (Option<LeaseGrant>, Instant) {
        let r = self
            .http
            .post(format!("{}/workers/{worker}/lease", self.base))
            .bearer_auth(&self.worker_token)
            .json(&LeaseRequest {
                max_candidates: max,
                wait_ms,
            })
            .send()
            .await
            .expect("lease");
        let answered = Instant::now();
        // The simulated workers stand in for machines of their own: let
        // every other worker whose answer has arrived see it too before
        // this one parses its batch on the shared cores.
        tokio::task::yield_now().await;
        match r.status() {
            reqwest::StatusCode::OK => (Some(r.json().await.expect("grant")), answered),
            reqwest::StatusCode::NO_CONTENT => (None, answered),
            s => panic!("lease: {s}: {}", r.text().await.unwrap_or_default()),
        }
    }

    async fn report(&self, worker: uuid::Uuid, grant: &LeaseGrant) {
        let results = grant
            .items
            .iter()
            .map(|i| ReportItem {
                job_id: i.job_id,
                candidate_id: i.candidate_id,
                evaluation: zdt1(&i.x),
            })
            .collect();
        let r = self
            .http
            .post(format!("{}/leases/{}/report", self.base, grant.lease_id))
            .bearer_auth(&self.worker_token)
            .json(&ReportRequest {
                worker_id: worker,
                results,
            })
            .send()
            .await
            .expect("report");
        assert!(r.status().is_success(), "report: {}", r.status());
    }
}

async fn wait_completed(client: &Client, id: uuid::Uuid, timeout: Duration) -> JobView {
    let start = Instant::now();
    loop {
        let job = client.job(id).await;
        if job.status == apex_proto::JobStatus::Completed {
            return job;
        }
        assert!(
            start.elapsed() < timeout,
            "job not completed after {timeout:?}: {job:?}"
        );
        // Not too often: showing a job reads its optimiser state.
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
}

fn client_runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(env_or("APEX_BENCH_CLIENT_THREADS", 2))
        .enable_all()
        .build()
        .expect("client runtime")
}

fn throughput(engine: Engine) {
    let batch: u32 = env_or("APEX_BENCH_BATCH", 100);
    let population: usize = env_or("APEX_BENCH_POPULATION", 1000);
    let generations: u32 = env_or("APEX_BENCH_GENERATIONS", 40);
    let clients: usize = env_or(
        "APEX_BENCH_CLIENTS",
        population.div_ceil(batch.max(1) as usize).max(1),
    );
    let rt = client_runtime();
    let Some(db) = rt.block_on(Database::open(engine)) else {
        return;
    };
    let server = Server::start(&db.url);
    let client = Arc::new(rt.block_on(Client::new(&server.base)));
    let reported = Arc::new(AtomicU64::new(0));
    // Per generation: (first grant received, last report done).
    let spans: Arc<Mutex<std::collections::BTreeMap<u64, (Instant, Instant)>>> = Arc::default();
    // Sums of lease and report round trips [s], and their count.
    let timings: Arc<Mutex<(f64, f64, u64)>> = Arc::default();
    let (job, elapsed) = rt.block_on(async {
        let mut ids = Vec::new();
        for i in 0..clients {
            ids.push(client.register(&format!("bench-{i}")).await);
        }
        let (stop_tx, stop_rx) = watch::channel(false);
        let start = Instant::now();
        let job = client.submit(population, generations).await;
        let mut tasks = Vec::new();
        for worker in ids {
            let client = client.clone();
            let reported = reported.clone();
            let spans = spans.clone();
            let timings = timings.clone();
            let stop = stop_rx.clone();
            tasks.push(tokio::spawn(async move {
                while !*stop.borrow() {
                    let asked = Instant::now();
                    if let Some(grant) = client.lease(worker, batch, 200).await {
                        let leased = Instant::now();
                        client.report(worker, &grant).await;
                        let done = Instant::now();
                        if let Ok(mut t) = timings.lock() {
                            t.0 += (leased - asked).as_secs_f64();
                            t.1 += (done - leased).as_secs_f64();
                            t.2 += 1;
                        }
                        reported.fetch_add(grant.items.len() as u64, Ordering::Relaxed);
                        let generation = grant.items.first().map_or(0, |i| i.generation);
                        if let Ok(mut m) = spans.lock() {
                            // From the first grant (not the request, which may
                            // have waited for the generation) to the last report.
                            let span = m.entry(generation).or_insert((leased, done));
                            span.0 = span.0.min(leased);
                            span.1 = span.1.max(done);
                        }
                    }
                }
            }));
        }
        let done = wait_completed(&client, job.id, Duration::from_secs(600)).await;
        let elapsed = start.elapsed();
        let _ = stop_tx.send(true);
        for t in tasks {
            let _ = t.await;
        }
        (done, elapsed)
    });
    let evaluations = job.evaluations;
    // Time with work in the queue: from each generation's first grant to its
    // last report. The rest is the optimiser's advance between generations.
    let leasing_s: f64 = spans
        .lock()
        .map(|m| m.values().map(|(a, b)| (*b - *a).as_secs_f64()).sum())
        .unwrap_or(f64::NAN);
    let reported = reported.load(Ordering::Relaxed);
    println!(
        "throughput {engine:?}: {clients} workers, batches of {batch}, population {population}, \
         {generations} generations: {evaluations} evaluations (job) / {reported} reported in \
         {:.2} s = {:.0} evaluations/s overall; {:.0} evaluations/s leased and reported while \
         the queue had work ({:.2} s), the rest advancing generations",
        elapsed.as_secs_f64(),
        evaluations as f64 / elapsed.as_secs_f64(),
        reported as f64 / leasing_s,
        leasing_s
    );
    if let Ok(t) = timings.lock() {
        let n = t.2.max(1) as f64;
        println!(
            "  per batch of {batch}: lease {:.2} ms, report {:.2} ms (client round trips)",
            t.0 / n * 1e3,
            t.1 / n * 1e3
        );
    }
    server.stop();
    rt.block_on(db.remove());
}

fn long_poll(engine: Engine) {
    const WORKERS: usize = 1000;
    const BATCH: u32 = 10;
    const POPULATION: usize = WORKERS * BATCH as usize;
    let generations: u32 = env_or("APEX_BENCH_LONG_POLL_GENERATIONS", 5);
    // How long a simulated worker takes over its batch before it reports
    // (0: report at once, the zero-cost problem).
    let evaluation = Duration::from_millis(env_or("APEX_BENCH_EVAL_MS", 0));
    let rt = client_runtime();
    let Some(db) = rt.block_on(Database::open(engine)) else {
        return;
    };
    let server = Server::start(&db.url);
    let client = Arc::new(rt.block_on(Client::new(&server.base)));
    // Per generation: when its first grant arrived.
    let first_grant: Arc<Mutex<Vec<Option<Instant>>>> =
        Arc::new(Mutex::new(vec![None; generations as usize + 2]));
    // (generation, request start, response time) of every grant.
    let grants: Arc<Mutex<Vec<(usize, Instant, Instant)>>> = Arc::new(Mutex::new(Vec::new()));
    let empty = Arc::new(AtomicU64::new(0));
    let summary = rt.block_on(async {
        let mut ids = Vec::new();
        for i in 0..WORKERS {
            ids.push(client.register(&format!("poller-{i}")).await);
        }
        let (stop_tx, stop_rx) = watch::channel(false);
        let mut tasks = Vec::new();
        for worker in ids {
            let client = client.clone();
            let stop = stop_rx.clone();
            let first_grant = first_grant.clone();
            let grants = grants.clone();
            let empty = empty.clone();
            tasks.push(tokio::spawn(async move {
                while !*stop.borrow() {
                    let asked = Instant::now();
                    match client.lease_timed(worker, BATCH, 20_000).await {
                        (Some(grant), got) => {
                            let generation = grant.items.first().map_or(0, |i| i.generation);
                            let generation = usize::try_from(generation).unwrap_or(0);
                            if let Ok(mut f) = first_grant.lock() {
                                if let Some(slot) = f.get_mut(generation) {
                                    slot.get_or_insert(got);
                                }
                            }
                            if let Ok(mut g) = grants.lock() {
                                g.push((generation, asked, got));
                            }
                            if !evaluation.is_zero() {
                                tokio::time::sleep(evaluation).await;
                            }
                            client.report(worker, &grant).await;
                        }
                        (None, _) => {
                            empty.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
            }));
        }
        // Let every worker's first long-poll reach the coordinator.
        tokio::time::sleep(Duration::from_secs(2)).await;
        let start = Instant::now();
        let job = client.submit(POPULATION, generations).await;
        let done = wait_completed(&client, job.id, Duration::from_secs(900)).await;
        let elapsed = start.elapsed();
        let _ = stop_tx.send(true);
        // The pollers are parked in 20-s long-polls; stopping the server ends them.
        (done, elapsed, tasks)
    });
    let (job, elapsed, tasks) = summary;
    server.stop();
    rt.block_on(async {
        for t in tasks {
            let _ = t.await;
        }
    });
    let first = first_grant.lock().map(|f| f.clone()).unwrap_or_default();
    let latencies: Vec<(usize, f64)> = grants
        .lock()
        .map(|g| g.clone())
        .unwrap_or_default()
        .into_iter()
        .filter_map(|(generation, asked, got)| {
            let available = first.get(generation).copied().flatten()?;
            let from = asked.max(available);
            Some((
                generation,
                got.saturating_duration_since(from).as_secs_f64() * 1e3,
            ))
        })
        .collect();
    // Per generation, to see which herd is slow.
    for (generation, first_at) in first.iter().enumerate() {
        let mut of: Vec<f64> = latencies
            .iter()
            .filter(|(g, _)| *g == generation)
            .map(|(_, ms)| *ms)
            .collect();
        if of.is_empty() {
            continue;
        }
        of.sort_by(f64::total_cmp);
        println!(
            "  generation {generation}: {} grants, p50 {:.1} ms, p90 {:.1} ms, p99 {:.1} ms, \
             max {:.1} ms",
            of.len(),
            of[of.len() / 2],
            of[of.len() * 9 / 10],
            of[of.len() * 99 / 100],
            of[of.len() - 1]
        );
        if std::env::var("APEX_BENCH_TRACE").is_ok() {
            // CLOCK_MONOTONIC: compare with `perf record -k CLOCK_MONOTONIC`.
            println!("    first grant at {first_at:?}");
        }
    }
    let mut latencies_ms: Vec<f64> = latencies.into_iter().map(|(_, ms)| ms).collect();
    latencies_ms.sort_by(f64::total_cmp);
    let pct = |p: f64| -> f64 {
        if latencies_ms.is_empty() {
            return f64::NAN;
        }
        let i = ((p / 100.0) * (latencies_ms.len() - 1) as f64).round() as usize;
        latencies_ms[i.min(latencies_ms.len() - 1)]
    };
    println!(
        "long-poll {engine:?}: {WORKERS} workers, batches of {BATCH}, population {POPULATION}, \
         {} generations in {:.2} s: {} grants, lease latency p50 {:.1} ms, p99 {:.1} ms, \
         max {:.1} ms; {} polls found nothing",
        job.generation,
        elapsed.as_secs_f64(),
        latencies_ms.len(),
        pct(50.0),
        pct(99.0),
        latencies_ms.last().copied().unwrap_or(f64::NAN),
        empty.load(Ordering::Relaxed)
    );
    rt.block_on(db.remove());
}

fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    // `cargo bench` passes `--bench`; anything else selects parts and engines.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let want = |k: &str, all: &[&str]| {
        args.iter().any(|a| a == k) || !args.iter().any(|a| all.contains(&a.as_str()))
    };
    let parts = ["throughput", "long-poll"];
    let engines = ["sqlite", "postgres"];
    for engine in [Engine::Sqlite, Engine::Postgres] {
        let name = if engine == Engine::Sqlite {
            "sqlite"
        } else {
            "postgres"
        };
        if !want(name, &engines) {
            continue;
        }
        if want("throughput", &parts) {
            throughput(engine);
        }
        if want("long-poll", &parts) {
            long_poll(engine);
        }
    }
}

//! Lease + report throughput of zero-cost candidates, in batches of 100.
//!
//! `cargo bench -p apex-store --bench lease_report` prints evaluations per
//! second leased and reported on SQLite (temporary file, WAL) and, when it is
//! reachable, PostgreSQL (`APEX_TEST_POSTGRES_URL`, default
//! `postgres://postgres@127.0.0.1:5432/test`, in a throw-away schema). Each
//! run also fills the evaluation cache, as real reports do.
//!
//! `APEX_BENCH_CANDIDATES` (default 20000) sets the candidates per run.

use std::time::{Duration, Instant};

use apex_store::{JobAction, NewCandidate, NewJob, ReportItem, Store, WorkerOwner};
use serde_json::json;

const BATCH: usize = 100;
const NOW: i64 = 1_700_000_000_000;

mod common;

fn main() {
    let total: u64 = std::env::var("APEX_BENCH_CANDIDATES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_000);
    common::each_engine(|engine, store| async move {
        for workers in [1, 4] {
            run(engine, &store, total, workers).await;
        }
    });
}

async fn run(engine: &str, store: &Store, total: u64, workers: usize) {
    let team = store
        .create_team(&format!("bench-{workers}"), NOW)
        .await
        .expect("team")
        .id;
    let job = NewJob {
        name: format!("bench {workers}"),
        problem: format!("zero-{workers}"),
        problem_spec: json!({"zero": workers}),
        algorithm: json!({}),
        seed: 1,
        budget: json!({}),
        state: "{}".into(),
        budget_evaluations: total,
        estimated_cost: total,
        evaluation_version: 1,
    };
    let candidates: Vec<NewCandidate> = (0..total)
        .map(|id| NewCandidate {
            id,
            x: json!([id as f64 * 1e-3, 0.5, -0.25, 1.0, 2.0]),
        })
        .collect();
    let started = Instant::now();
    let job = store
        .create_job(team, &job, &candidates, NOW)
        .await
        .expect("job");
    let created = started.elapsed();
    store
        .apply_action(team, job.id, JobAction::Start, NOW)
        .await
        .expect("start");

    let problems = vec![job.problem.clone()];
    let cpu_before = process_cpu_seconds();
    let started = Instant::now();
    let mut tasks = Vec::new();
    for w in 0..workers {
        let store = store.clone();
        let problems = problems.clone();
        tasks.push(tokio::spawn(async move {
            let owner = WorkerOwner {
                team,
                credential: "env:worker".into(),
            };
            let worker = store
                .register_worker(&format!("bench-{w}"), &problems, 1, 1, &owner, NOW)
                .await
                .expect("worker");
            let mut done = 0u64;
            let (mut leasing, mut reporting) = (Duration::ZERO, Duration::ZERO);
            loop {
                let t = Instant::now();
                let Some(lease) = store
                    .lease_batch(worker, BATCH, 60_000, &problems, NOW)
                    .await
                    .expect("lease")
                else {
                    break;
                };
                leasing += t.elapsed();
                let t = Instant::now();
                let results: Vec<ReportItem> = lease
                    .items
                    .iter()
                    .map(|i| ReportItem {
                        job_id: i.job_id,
                        candidate_id: i.candidate_id,
                        result: json!({"f": [i.candidate_id as f64, 1.0], "g": []}),
                    })
                    .collect();
                store
                    .report(lease.id, worker, &results, NOW + 1)
                    .await
                    .expect("report");
                reporting += t.elapsed();
                done += results.len() as u64;
            }
            (done, leasing, reporting)
        }));
    }
    let (mut done, mut leasing, mut reporting) = (0, Duration::ZERO, Duration::ZERO);
    for t in tasks {
        let (d, l, r) = t.await.expect("worker task");
        done += d;
        leasing += l;
        reporting += r;
    }
    let elapsed = started.elapsed();
    let cpu = process_cpu_seconds()
        .zip(cpu_before)
        .map(|(after, before)| after - before);
    assert_eq!(done, total, "every candidate evaluated exactly once");
    println!(
        "{engine:8} workers={workers} candidates={total} batch={BATCH}: \
         create_job {:.0} candidates/s, lease+report {:.0} evaluations/s ({:.2} s; \
         per batch: lease {:.2} ms, report {:.2} ms; {})",
        total as f64 / created.as_secs_f64(),
        done as f64 / elapsed.as_secs_f64(),
        elapsed.as_secs_f64(),
        leasing.as_secs_f64() * 1e3 * BATCH as f64 / done as f64,
        reporting.as_secs_f64() * 1e3 * BATCH as f64 / done as f64,
        match cpu {
            Some(cpu) if cpu > 0.0 => format!(
                "{:.0} evaluations per CPU-second of this process",
                done as f64 / cpu
            ),
            _ => "process CPU time unknown".to_owned(),
        },
    );
}

/// User + system CPU time of this process so far (Linux; `None` elsewhere).
/// With SQLite all the database work runs in this process, so evaluations per
/// CPU-second tell the cost apart from other load on the machine.
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the
    // 14th and 15th fields overall, in clock ticks (100 per second on Linux).
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

//! One herd of lease asks served by one `Store::lease_many` call.
//!
//! `cargo bench -p apex-store --bench herd` times the call that serves
//! `APEX_BENCH_ASKS` (default 1000) waiting workers asking for
//! `APEX_BENCH_BATCH` (default 10) candidates each, on a job whose current
//! generation holds exactly that many 30-variable candidates (ZDT1's size):
//! the work the coordinator does when a generation is written while 1000
//! workers long-poll. SQLite (temporary file) and, when reachable,
//! PostgreSQL (`APEX_TEST_POSTGRES_URL`, in a throw-away schema).

use std::time::Instant;

use apex_store::{JobAction, LeaseAsk, NewCandidate, NewJob, Store, WorkerOwner};

mod common;
use serde_json::json;

const NOW: i64 = 1_700_000_000_000;

fn env_or(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let asks = env_or("APEX_BENCH_ASKS", 1000);
    let batch = env_or("APEX_BENCH_BATCH", 10);
    let rounds = env_or("APEX_BENCH_ROUNDS", 5);
    common::each_engine(|engine, store| async move {
        run(engine, &store, asks, batch, rounds).await;
    });
}

async fn run(engine: &str, store: &Store, asks: usize, batch: usize, rounds: usize) {
    let problems = vec!["zdt1".to_owned()];
    let fleet = store.create_team("herd-fleet", NOW).await.expect("team").id;
    let owner = WorkerOwner {
        team: fleet,
        credential: "env:worker".into(),
    };
    let mut workers = Vec::with_capacity(asks);
    for w in 0..asks {
        workers.push(
            store
                .register_worker(&format!("herd-{w}"), &problems, 1, 1, &owner, NOW)
                .await
                .expect("worker"),
        );
    }
    let population = asks * batch;
    let mut times_ms = Vec::new();
    for round in 0..rounds {
        let team = store
            .create_team(&format!("herd-{round}"), NOW)
            .await
            .expect("team")
            .id;
        let job = NewJob {
            name: format!("herd {round}"),
            problem: "zdt1".into(),
            problem_spec: json!({"name": "zdt1"}),
            algorithm: json!({}),
            seed: 1,
            budget: json!({}),
            state: "{}".into(),
            budget_evaluations: population as u64,
            estimated_cost: population as u64,
            evaluation_version: 1,
        };
        let base = (round * population) as u64;
        let candidates: Vec<NewCandidate> = (0..population as u64)
            .map(|id| NewCandidate {
                id: base + id,
                x: json!((0..30)
                    .map(|k| ((id * 31 + k) as f64 * 0.618_033_988_7).fract())
                    .collect::<Vec<f64>>()),
            })
            .collect();
        let job = store
            .create_job(team, &job, &candidates, NOW)
            .await
            .expect("job");
        store
            .apply_action(team, job.id, JobAction::Start, NOW)
            .await
            .expect("start");
        let herd: Vec<LeaseAsk> = workers
            .iter()
            .map(|&worker| LeaseAsk {
                worker,
                team: None,
                max_n: batch,
                problems: problems.clone(),
            })
            .collect();
        let t = Instant::now();
        let answers = store
            .lease_many(&herd, 60_000, NOW)
            .await
            .expect("lease_many");
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let leased: usize = answers
            .iter()
            .map(|a| {
                a.as_ref()
                    .ok()
                    .and_then(|l| l.as_ref())
                    .map_or(0, |l| l.items.len())
            })
            .sum();
        assert_eq!(leased, population, "the herd takes the whole generation");
        times_ms.push(ms);
        // Leave nothing open for the next round's job.
        store
            .apply_action(team, job.id, JobAction::Cancel, NOW)
            .await
            .expect("cancel");
    }
    times_ms.sort_by(f64::total_cmp);
    println!(
        "{engine:8} herd of {asks} asks x {batch} ({population} candidates): lease_many \
         median {:.1} ms, min {:.1} ms, max {:.1} ms over {rounds} rounds",
        times_ms[times_ms.len() / 2],
        times_ms[0],
        times_ms[times_ms.len() - 1],
    );
}

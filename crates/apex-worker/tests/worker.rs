//! The worker against the fake coordinator: results, retries, fail-over,
//! refusals, shutdown and heartbeats.

use std::sync::Arc;
use std::time::Duration;

use apex_opt::{Evaluation, Problem, ProblemSpec};
use apex_proto::{LeaseItem, ProblemRef};
use apex_worker::fake::{FakeCoordinator, FakeState};
use apex_worker::{Registry, WorkerConfig, WorkerStats};
use uuid::Uuid;

const TOKEN: &str = "worker-secret";

fn items(problem: &str, n: usize, dim: usize) -> Vec<LeaseItem> {
    let job = Uuid::new_v4();
    (0..n)
        .map(|i| LeaseItem {
            job_id: job,
            candidate_id: i as u64,
            generation: 0,
            problem: ProblemRef {
                name: problem.into(),
                options: serde_json::Value::Null,
            },
            x: (0..dim)
                .map(|j| ((i * 7 + j * 3) % 11) as f64 / 10.0)
                .collect(),
        })
        .collect()
}

fn zdt1_dim() -> usize {
    apex_problems::build("zdt1", &serde_json::Value::Null)
        .unwrap()
        .spec()
        .variables
        .len()
}

fn config(urls: Vec<String>) -> WorkerConfig {
    let mut c = WorkerConfig::new(urls, TOKEN);
    c.name = "test-worker".into();
    c.threads = 2;
    c.batch = 4;
    c.lease_wait = Duration::from_millis(200);
    c.backoff_min = Duration::from_millis(20);
    c.backoff_max = Duration::from_millis(200);
    c.request_timeout = Duration::from_secs(5);
    c
}

/// A benchmark problem that takes `delay` per evaluation (name `slow-zdt1`).
struct Slow {
    inner: Box<dyn Problem>,
    delay: Duration,
}

impl Problem for Slow {
    fn name(&self) -> &str {
        "slow-zdt1"
    }
    fn spec(&self) -> &ProblemSpec {
        self.inner.spec()
    }
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        std::thread::sleep(self.delay);
        self.inner.evaluate(x)
    }
}

fn slow_registry(delay: Duration) -> Registry {
    Registry::custom(vec!["slow-zdt1".into()], move |name, _| {
        if name != "slow-zdt1" {
            return Err(format!("unknown problem {name}"));
        }
        Ok(Box::new(Slow {
            inner: apex_problems::build("zdt1", &serde_json::Value::Null)
                .map_err(|e| e.to_string())?,
            delay,
        }) as Box<dyn Problem>)
    })
}

/// A fake coordinator's state holding `n` candidates of `slow-zdt1`.
fn slow_work(n: usize) -> FakeState {
    let mut state = FakeState::new(TOKEN);
    state.pending.extend(items("slow-zdt1", n, zdt1_dim()));
    state
}

/// Completes once `cond` holds on the fake's state (or after `limit`).
async fn until(
    state: Arc<std::sync::Mutex<FakeState>>,
    limit: Duration,
    cond: impl Fn(&FakeState) -> bool,
) {
    let start = tokio::time::Instant::now();
    while start.elapsed() < limit {
        if cond(&state.lock().unwrap()) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

async fn run_until(
    cfg: WorkerConfig,
    state: Arc<std::sync::Mutex<FakeState>>,
    cond: impl Fn(&FakeState) -> bool,
) -> WorkerStats {
    tokio::time::timeout(
        Duration::from_secs(60),
        apex_worker::run(cfg, until(state, Duration::from_secs(30), cond)),
    )
    .await
    .expect("the worker stops")
    .expect("the worker runs")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_is_evaluated_and_reported_with_the_right_results() {
    let dim = zdt1_dim();
    let mut state = FakeState::new(TOKEN);
    let work = items("zdt1", 10, dim);
    state.pending.extend(work.clone());
    let fake = FakeCoordinator::start(state).await.unwrap();
    let stats = run_until(config(vec![fake.url()]), fake.state.clone(), |s| {
        s.results() == 10
    })
    .await;

    let s = fake.lock();
    assert_eq!(s.workers.len(), 1);
    let (_, reg) = &s.workers[0];
    assert_eq!(reg.name, "test-worker");
    assert_eq!(reg.threads, 2);
    assert!(reg.problems.iter().any(|p| p == "corner"));
    assert!(reg.problems.iter().any(|p| p == "zdt1"));
    // Batches of at most 4: 4 + 4 + 2.
    assert_eq!(s.grants.len(), 3);
    assert_eq!(s.report_attempts.len(), 3);
    let zdt1 = apex_problems::build("zdt1", &serde_json::Value::Null).unwrap();
    let mut seen = Vec::new();
    for (lease, report) in &s.reports {
        let leased = &s.leases[lease].items;
        assert_eq!(report.results.len(), leased.len());
        for r in &report.results {
            let item = work
                .iter()
                .find(|i| i.candidate_id == r.candidate_id)
                .unwrap();
            assert_eq!(r.job_id, item.job_id);
            assert_eq!(r.evaluation, zdt1.evaluate(&item.x));
            seen.push(r.candidate_id);
        }
    }
    seen.sort();
    assert_eq!(seen, (0..10).collect::<Vec<u64>>());
    assert_eq!(stats.leases, 3);
    assert_eq!(stats.evaluations, 10);
    assert_eq!(stats.reports_accepted, 3);
    assert_eq!(stats.results_accepted, 10);
    assert_eq!(stats.registrations, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_report_is_retried_across_an_outage_and_arrives_exactly_once() {
    let mut state = slow_work(2);
    // The coordinator goes away right after handing out the lease...
    state.stop_after_grant = true;
    // ...and answers 503 to the first report once it is back.
    state.fail_reports = 1;
    let mut fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.registry = slow_registry(Duration::from_millis(50));
    let state = fake.state.clone();
    let worker = tokio::spawn(apex_worker::run(
        cfg,
        until(state, Duration::from_secs(30), |s| s.results() == 2),
    ));

    fake.wait_stopped().await;
    // Down for a while: the worker's report attempts meet a closed port.
    tokio::time::sleep(Duration::from_millis(800)).await;
    assert!(fake.lock().report_attempts.is_empty());
    fake.restart().await.unwrap();

    let stats = tokio::time::timeout(Duration::from_secs(60), worker)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let s = fake.lock();
    assert_eq!(s.grants.len(), 1, "the lease is evaluated once");
    assert_eq!(s.reports.len(), 1, "accepted exactly once");
    assert_eq!(s.reports[0].0, s.grants[0]);
    assert_eq!(s.reports[0].1.results.len(), 2);
    assert_eq!(s.report_attempts.len(), 2, "one 503, then accepted");
    assert_eq!(stats.reports_accepted, 1);
    assert_eq!(stats.evaluations, 2);
    assert!(stats.report_retries >= 2, "{stats:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unreachable_first_url_fails_over_to_the_second() {
    // A port nobody listens on.
    let dead = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        format!("http://{}", l.local_addr().unwrap())
    };
    let mut state = FakeState::new(TOKEN);
    state.pending.extend(items("zdt1", 3, zdt1_dim()));
    let fake = FakeCoordinator::start(state).await.unwrap();
    let stats = run_until(config(vec![dead, fake.url()]), fake.state.clone(), |s| {
        s.results() == 3
    })
    .await;
    assert_eq!(fake.lock().results(), 3);
    assert!(stats.failovers >= 1);
    assert_eq!(stats.registrations, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn losing_a_coordinator_fails_over_and_registers_again() {
    let dim = zdt1_dim();
    let mut first = FakeCoordinator::start(FakeState::new(TOKEN)).await.unwrap();
    let mut state_b = FakeState::new(TOKEN);
    state_b.pending.extend(items("zdt1", 3, dim));
    let second = FakeCoordinator::start(state_b).await.unwrap();
    let worker = tokio::spawn(apex_worker::run(
        config(vec![first.url(), second.url()]),
        until(second.state.clone(), Duration::from_secs(30), |s| {
            s.results() == 3
        }),
    ));
    until(first.state.clone(), Duration::from_secs(10), |s| {
        !s.workers.is_empty()
    })
    .await;
    assert_eq!(first.lock().workers.len(), 1);
    first.stop().await;
    let stats = tokio::time::timeout(Duration::from_secs(60), worker)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    let s = second.lock();
    assert_eq!(s.workers.len(), 1, "registered at the second coordinator");
    assert_eq!(s.results(), 3);
    assert_eq!(stats.registrations, 2);
    assert!(stats.failovers >= 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_report_is_dropped_and_the_worker_goes_on() {
    let mut state = FakeState::new(TOKEN);
    state.pending.extend(items("zdt1", 8, zdt1_dim()));
    state.refuse_reports = 1;
    let fake = FakeCoordinator::start(state).await.unwrap();
    let stats = run_until(config(vec![fake.url()]), fake.state.clone(), |s| {
        s.results() == 4
    })
    .await;
    let s = fake.lock();
    assert_eq!(s.grants.len(), 2);
    assert_eq!(
        s.report_attempts.len(),
        2,
        "the refused report is not retried"
    );
    assert_eq!(s.reports.len(), 1);
    // The two reports travel side by side, so either may be the refused
    // one: the other lease's report is the one accepted.
    let refused: Vec<_> = s
        .report_attempts
        .iter()
        .filter(|l| **l != s.reports[0].0)
        .collect();
    assert_eq!(refused.len(), 1, "{:?}", s.report_attempts);
    assert!(s.grants.contains(refused[0]) && s.grants.contains(&s.reports[0].0));
    assert_eq!(stats.reports_refused, 1);
    assert_eq!(stats.reports_accepted, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_mid_batch_within_the_grace_period_reports_the_batch() {
    let state = slow_work(8);
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.registry = slow_registry(Duration::from_millis(150));
    cfg.shutdown_grace = Duration::from_secs(10);
    // Shut down as soon as the first lease is out.
    let stats = run_until(cfg, fake.state.clone(), |s| !s.grants.is_empty()).await;
    let s = fake.lock();
    assert_eq!(s.grants.len(), 1, "no new lease after shutdown");
    assert_eq!(s.reports.len(), 1);
    assert_eq!(s.reports[0].1.results.len(), 4);
    assert!(s.releases.is_empty());
    assert_eq!(stats.reports_accepted, 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_mid_batch_past_the_grace_period_releases_the_lease() {
    let state = slow_work(8);
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.threads = 1;
    cfg.batch = 8;
    cfg.registry = slow_registry(Duration::from_millis(400));
    cfg.shutdown_grace = Duration::from_millis(200);
    let started = std::time::Instant::now();
    let stats = run_until(cfg, fake.state.clone(), |s| !s.grants.is_empty()).await;
    assert!(
        started.elapsed() < Duration::from_secs(3),
        "{:?}",
        started.elapsed()
    );
    let s = fake.lock();
    assert_eq!(s.grants.len(), 1);
    assert_eq!(s.releases, vec![s.grants[0]]);
    assert_eq!(stats.releases, 1);
    // What was finished before the grace ran out was reported first.
    let done: usize = s.reports.iter().map(|(_, r)| r.results.len()).sum();
    assert!(done < 8, "{done}");
    assert_eq!(stats.results_accepted as usize, done);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn heartbeats_keep_a_long_batch_alive() {
    let mut state = slow_work(4);
    // The lease lasts 600 ms unless extended; the batch takes about 1.2 s.
    state.lease_ms = 600;
    state.heartbeat_ms = 100;
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.threads = 1;
    cfg.registry = slow_registry(Duration::from_millis(300));
    let stats = run_until(cfg, fake.state.clone(), |s| s.results() == 4).await;
    let s = fake.lock();
    let lease = s.grants[0];
    let beats = s
        .heartbeats
        .iter()
        .filter(|(_, h)| h.lease_ids.contains(&lease))
        .count();
    assert!(beats >= 5, "{beats} heartbeats");
    assert_eq!(s.reports.len(), 1, "accepted: the lease was still held");
    assert_eq!(stats.leases_lost, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lease_the_coordinator_stops_extending_is_abandoned() {
    let mut state = slow_work(6);
    state.lease_ms = 300;
    state.heartbeat_ms = 500; // too slow to keep the lease
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.threads = 1;
    cfg.batch = 6;
    cfg.registry = slow_registry(Duration::from_millis(300));
    let started = std::time::Instant::now();
    let stats = run_until(cfg, fake.state.clone(), |s| {
        s.heartbeats.iter().any(|(_, h)| !h.lease_ids.is_empty())
    })
    .await;
    assert_eq!(stats.leases_lost, 1, "{stats:?}");
    assert!(started.elapsed() < Duration::from_secs(3));
    assert!(fake.lock().reports.is_empty());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_token_is_a_clear_error() {
    let fake = FakeCoordinator::start(FakeState::new("other"))
        .await
        .unwrap();
    let err = apex_worker::run(config(vec![fake.url()]), std::future::pending())
        .await
        .unwrap_err();
    assert!(matches!(err, apex_worker::WorkerError::Unauthorized { .. }));
    assert!(err.to_string().contains("401"), "{err}");
}

/// A coordinator whose jobs are of another evaluation version (409 to every
/// lease): the worker stops with an error that says so, instead of asking
/// again for ever.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn another_evaluation_version_is_a_clear_error() {
    let mut state = FakeState::new(TOKEN);
    state.other_evaluation_version = true;
    let fake = FakeCoordinator::start(state).await.unwrap();
    let err = tokio::time::timeout(
        Duration::from_secs(10),
        apex_worker::run(config(vec![fake.url()]), std::future::pending()),
    )
    .await
    .expect("the worker stops")
    .unwrap_err();
    assert!(
        matches!(err, apex_worker::WorkerError::EvaluationVersion { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("evaluation version"), "{err}");
    let registered = &fake.lock().workers;
    assert_eq!(registered.len(), 1);
    assert_eq!(
        registered[0].1.evaluation_version,
        Some(apex_problems::EVALUATION_VERSION)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lease_granted_while_shutting_down_is_handed_back_unevaluated() {
    let fake = FakeCoordinator::start(FakeState::new(TOKEN)).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.lease_wait = Duration::from_secs(5);
    let state = fake.state.clone();
    let work = items("zdt1", 3, zdt1_dim());
    // Shutdown comes while the worker long-polls; the work appears right after,
    // so the coordinator grants it to a worker that is stopping.
    let shutdown = async move {
        until(state.clone(), Duration::from_secs(10), |s| {
            !s.workers.is_empty()
        })
        .await;
        tokio::time::sleep(Duration::from_millis(200)).await;
        state.lock().unwrap().pending.extend(work);
    };
    let stats = tokio::time::timeout(Duration::from_secs(30), apex_worker::run(cfg, shutdown))
        .await
        .unwrap()
        .unwrap();
    let s = fake.lock();
    assert_eq!(s.grants.len(), 1);
    assert_eq!(s.releases, s.grants);
    assert!(s.report_attempts.is_empty());
    assert_eq!(stats.releases, 1);
    assert_eq!(stats.evaluations, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_next_lease_is_asked_for_while_a_batch_is_evaluated() {
    let state = slow_work(12);
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.registry = slow_registry(Duration::from_millis(100));
    let stats = run_until(cfg, fake.state.clone(), |s| s.results() == 12).await;
    let s = fake.lock();
    assert_eq!(s.grants.len(), 3, "batches of 4");
    // The second lease was in hand before the first batch was reported, and
    // so on: the worker never waits for a lease between batches.
    assert_eq!(s.grants_before_report[0], 2, "{:?}", s.grants_before_report);
    assert_eq!(s.grants_before_report[1], 3, "{:?}", s.grants_before_report);
    assert_eq!(stats.evaluations, 12);
    assert_eq!(stats.results_accepted, 12);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cheap_leases_are_asked_for_two_at_a_time() {
    // ZDT1 costs microseconds; each lease takes 30 ms to be answered.
    let mut state = FakeState::new(TOKEN);
    state.pending.extend(items("zdt1", 40, zdt1_dim()));
    state.lease_delay = Duration::from_millis(30);
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.batch = 2;
    let stats = run_until(cfg, fake.state.clone(), |s| s.results() == 40).await;
    let s = fake.lock();
    assert_eq!(
        s.most_leases_in_flight, 2,
        "a second request while the first travels"
    );
    // Every candidate reported once, under the lease it was granted with.
    assert_eq!(s.grants.len(), 20);
    assert_eq!(s.reports.len(), 20);
    let mut reported: Vec<u64> = s
        .reports
        .iter()
        .flat_map(|(_, r)| r.results.iter().map(|x| x.candidate_id))
        .collect();
    reported.sort_unstable();
    assert_eq!(reported, (0..40).collect::<Vec<u64>>());
    assert_eq!(stats.results_accepted, 40);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn costly_leases_are_asked_for_one_at_a_time() {
    // A lease of 4 candidates of 100 ms on 2 threads is 200 ms of work; a
    // lease takes 20 ms to be answered.
    let mut state = slow_work(16);
    state.lease_delay = Duration::from_millis(20);
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.registry = slow_registry(Duration::from_millis(100));
    let stats = run_until(cfg, fake.state.clone(), |s| s.results() == 16).await;
    let s = fake.lock();
    assert_eq!(s.most_leases_in_flight, 1);
    assert_eq!(stats.results_accepted, 16);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_threads_go_on_while_a_report_travels() {
    let mut state = slow_work(12);
    // Each report takes longer to answer than a batch takes to evaluate.
    state.report_delay = Duration::from_millis(500);
    let fake = FakeCoordinator::start(state).await.unwrap();
    let mut cfg = config(vec![fake.url()]);
    cfg.registry = slow_registry(Duration::from_millis(100));
    let started = std::time::Instant::now();
    let stats = run_until(cfg, fake.state.clone(), |s| s.results() == 12).await;
    let elapsed = started.elapsed();
    let s = fake.lock();
    assert!(s.overlapping_reports >= 1, "reports one after the other");
    assert_eq!(s.reports.len(), 3);
    assert_eq!(stats.results_accepted, 12);
    // Three batches of 200 ms and three reports of 500 ms one after the other
    // would take 2.1 s; overlapped, about 1.1 s.
    assert!(elapsed < Duration::from_millis(1800), "{elapsed:?}");
}

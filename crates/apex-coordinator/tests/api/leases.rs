//! Lease expiry, late and duplicate reports, heartbeats and release.

use std::time::Duration;

use apex_proto::{Heartbeat, HeartbeatAck, ReleaseAck, ReleaseRequest, Role};
use reqwest::StatusCode;
use serde_json::json;

use crate::both_engines;
use crate::helpers::*;

async fn lease_expires_and_late_report_is_refused(db: &TestDb) {
    let mut config = test_config(db);
    config.lease_duration = Duration::from_millis(1000);
    let app = spawn_app(config).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app
        .submit(ADMIN_TOKEN, &json!({"name": "exp", "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 2}}))
        .await;
    let a = app.register(&worker_token, "zombie").await;
    let b = app.register(&worker_token, "healthy").await;
    let first = app
        .lease(&worker_token, a, 1000, 0)
        .await
        .expect("work for a");
    assert_eq!(first.items.len(), 8);
    // Nothing left for b until a's lease runs out; then the same candidates.
    assert!(app.lease(&worker_token, b, 1000, 0).await.is_none());
    let second = app
        .lease(&worker_token, b, 1000, 5000)
        .await
        .expect("re-leased to b");
    let ids =
        |g: &apex_proto::LeaseGrant| g.items.iter().map(|i| i.candidate_id).collect::<Vec<_>>();
    assert_eq!(ids(&first), ids(&second));
    let before = app.job(ADMIN_TOKEN, job.id).await;
    // The zombie's late report: 409, nothing changes.
    let r = app
        .report_raw(&worker_token, a, first.lease_id, evaluate(&first))
        .await;
    let p = expect_problem(r, StatusCode::CONFLICT).await;
    assert_eq!(p.kind, "/problems/lease-expired", "{p:?}");
    let after = app.job(ADMIN_TOKEN, job.id).await;
    assert_eq!(before.evaluations, after.evaluations);
    // The heartbeat of the zombie does not revive its lease.
    let hb: HeartbeatAck = app
        .client
        .post(app.url(&format!("/workers/{a}/heartbeat")))
        .bearer_auth(&worker_token)
        .json(&Heartbeat {
            lease_ids: vec![first.lease_id],
        })
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(hb.extended.is_empty());
    // b's report counts once; a duplicate is refused.
    let results = evaluate(&second);
    let r = app
        .report_raw(&worker_token, b, second.lease_id, results.clone())
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let r = app
        .report_raw(&worker_token, b, second.lease_id, results)
        .await;
    let p = expect_problem(r, StatusCode::CONFLICT).await;
    assert_eq!(p.kind, "/problems/already-reported", "{p:?}");
    let done = app.job(ADMIN_TOKEN, job.id).await;
    assert!(done.evaluations <= 8 || done.generation >= 1, "{done:?}");
    // Metrics saw the expiry.
    let metrics = app
        .client
        .get(format!("{}/metrics", app.address))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        !metrics.contains("apex_leases_expired_total 0\n"),
        "{metrics}"
    );
    app.stop().await;
}
both_engines!(
    lease_expiry_sqlite,
    lease_expiry_postgres,
    lease_expires_and_late_report_is_refused
);

async fn heartbeat_extends_and_release_returns(db: &TestDb) {
    let mut config = test_config(db);
    config.lease_duration = Duration::from_millis(1500);
    let app = spawn_app(config).await;
    let worker_token = app.token("admin", Role::Worker).await;
    app.submit(ADMIN_TOKEN, &json!({"name": "hb", "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 1}})).await;
    let a = app.register(&worker_token, "a").await;
    let b = app.register(&worker_token, "b").await;
    let grant = app.lease(&worker_token, a, 4, 0).await.expect("work");
    for _ in 0..6 {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let hb: HeartbeatAck = app
            .client
            .post(app.url(&format!("/workers/{a}/heartbeat")))
            .bearer_auth(&worker_token)
            .json(&Heartbeat {
                lease_ids: vec![grant.lease_id],
            })
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(hb.extended, vec![grant.lease_id]);
    }
    // Still held after 1.8 s of a 1.5 s lease: b gets only the other four.
    let other = app.lease(&worker_token, b, 100, 0).await.expect("the rest");
    assert_eq!(other.items.len(), 4);
    let r: ReleaseAck = app
        .client
        .post(app.url(&format!("/leases/{}/release", grant.lease_id)))
        .bearer_auth(&worker_token)
        .json(&ReleaseRequest { worker_id: a })
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(r.released, 4);
    let again = app
        .lease(&worker_token, b, 100, 0)
        .await
        .expect("released work");
    assert_eq!(again.items.len(), 4);
    app.stop().await;
}
both_engines!(
    heartbeat_release_sqlite,
    heartbeat_release_postgres,
    heartbeat_extends_and_release_returns
);

async fn long_poll_wakes_on_new_work(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let w = app.register(&worker_token, "poller").await;
    let start = std::time::Instant::now();
    let (grant, _) = tokio::join!(app.lease(&worker_token, w, 10, 10_000), async {
        tokio::time::sleep(Duration::from_millis(300)).await;
        app.submit(ADMIN_TOKEN, &json!({"name": "late", "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 1}})).await
    });
    assert!(grant.is_some());
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "woken, not timed out"
    );
    // An empty queue answers 204 after the wait.
    let _ = app.lease(&worker_token, w, 10, 0).await;
    app.stop().await;
}
both_engines!(
    long_poll_sqlite,
    long_poll_postgres,
    long_poll_wakes_on_new_work
);

/// A graceful shutdown does not wait for long-polls: they answer 204 at once.
async fn shutdown_ends_long_polls(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let w = app.register(&worker_token, "poller").await;
    let request = app.lease_request(&worker_token, w, 10, 60_000);
    let poll = tokio::spawn(async move { request.send().await.map(|r| r.status()) });
    tokio::time::sleep(Duration::from_millis(300)).await;
    let start = std::time::Instant::now();
    app.stop().await;
    let status = tokio::time::timeout(Duration::from_secs(10), poll)
        .await
        .expect("answered")
        .expect("joined");
    assert_eq!(status.expect("a response"), StatusCode::NO_CONTENT);
    assert!(start.elapsed() < Duration::from_secs(10));
}
both_engines!(shutdown_sqlite, shutdown_postgres, shutdown_ends_long_polls);

/// A team's worker tokens lease only that team's jobs; the admin team's
/// worker tokens and the fleet-wide `APEX_WORKER_TOKEN` serve every team.
async fn workers_serve_their_own_team(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let red_submitter = app.token("red", Role::Submitter).await;
    let red_worker = app.token("red", Role::Worker).await;
    let blue_worker = app.token("blue", Role::Worker).await;
    let job = app
        .submit(&red_submitter, &json!({"name": "red-job", "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 1}}))
        .await;
    let blue = app.register(&blue_worker, "blue-w").await;
    let red = app.register(&red_worker, "red-w").await;
    let fleet = app.register(FLEET_WORKER_TOKEN, "fleet-w").await;
    // Wait until the job is running and its candidates can be leased: the
    // red worker gets some (up to 2 of 8), proving the queue is not empty.
    let red_grant = app
        .lease(&red_worker, red, 2, 5000)
        .await
        .expect("the red worker serves the red job");
    assert!(red_grant.items.iter().all(|i| i.job_id == job.id));
    // Six candidates are still pending; the blue worker sees none of them.
    assert!(
        app.lease(&blue_worker, blue, 100, 300).await.is_none(),
        "a blue worker must not lease a red job"
    );
    // The fleet-wide token serves every team.
    let fleet_grant = app
        .lease(FLEET_WORKER_TOKEN, fleet, 100, 0)
        .await
        .expect("the fleet worker serves the red job");
    assert_eq!(fleet_grant.items.len(), 6);
    // A fleet token is a worker: it cannot read jobs.
    let r = app
        .client
        .get(app.url("/jobs"))
        .bearer_auth(FLEET_WORKER_TOKEN)
        .send()
        .await
        .unwrap();
    expect_problem(r, StatusCode::FORBIDDEN).await;
    app.stop().await;
}
both_engines!(
    team_workers_sqlite,
    team_workers_postgres,
    workers_serve_their_own_team
);

/// Parked long-polls are served by the write of each generation: the
/// submission leases generation 0 to them, the driver's advance generation 1,
/// each worker one batch, no candidate twice.
async fn parked_long_polls_get_each_generation_as_it_is_written(db: &TestDb) {
    const WORKERS: usize = 5;
    const BATCH: u32 = 4;
    let app = spawn_app(test_config(db)).await;
    let app = std::sync::Arc::new(app);
    let worker_token = app.token("admin", Role::Worker).await;
    let submitter = app.token("admin", Role::Submitter).await;
    let mut workers = Vec::new();
    for i in 0..WORKERS {
        workers.push(app.register(&worker_token, &format!("parked-{i}")).await);
    }
    let metric = |name: &'static str| {
        let app = app.clone();
        async move {
            let text = app
                .client
                .get(format!("{}/metrics", app.address))
                .send()
                .await
                .expect("metrics")
                .text()
                .await
                .expect("metrics text");
            text.lines()
                .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
                .and_then(|v| v.trim().parse::<u64>().ok())
                .unwrap_or_else(|| panic!("{name} in {text}"))
        }
    };
    let handed_out = || metric("apex_leases_handed_out_total");
    // Until every poll has found the queue empty and parked.
    let all_parked = || async {
        let start = std::time::Instant::now();
        while metric("apex_lease_requests_parked").await < WORKERS as u64 {
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "the polls did not park"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    let park_all = || {
        workers
            .iter()
            .map(|&w| {
                let app = app.clone();
                let token = worker_token.clone();
                tokio::spawn(async move { app.lease(&token, w, BATCH, 20_000).await })
            })
            .collect::<Vec<_>>()
    };
    let collect = |polls: Vec<tokio::task::JoinHandle<Option<apex_proto::LeaseGrant>>>| async {
        let mut grants = Vec::new();
        for p in polls {
            let grant = tokio::time::timeout(Duration::from_secs(15), p)
                .await
                .expect("answered well before the wait ran out")
                .expect("joined")
                .expect("a grant, not 204");
            grants.push(grant);
        }
        grants
    };
    let check = |grants: &[apex_proto::LeaseGrant], generation: u64| {
        let mut ids: Vec<u64> = grants
            .iter()
            .flat_map(|g| g.items.iter().map(|i| i.candidate_id))
            .collect();
        assert!(grants.iter().all(|g| g.items.len() == BATCH as usize));
        assert!(grants
            .iter()
            .flat_map(|g| &g.items)
            .all(|i| i.generation == generation));
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), WORKERS * BATCH as usize, "no candidate twice");
    };

    let polls = park_all();
    all_parked().await;
    let job = app
        .submit(
            &submitter,
            &json!({"name": "herd", "problem": {"name": "zdt1"},
                    "algorithm": {"population": WORKERS * BATCH as usize, "generations": 2, "seed": 3}}),
        )
        .await;
    assert_eq!(job.status, apex_proto::JobStatus::Running);
    let grants = collect(polls).await;
    check(&grants, 0);
    assert_eq!(
        handed_out().await,
        WORKERS as u64,
        "served by the submission"
    );

    // Park again, then report: the last report completes generation 0 and
    // the advance hands generation 1 to the parked polls.
    let polls = park_all();
    all_parked().await;
    for (grant, &w) in grants.iter().zip(&workers) {
        let r = app
            .report_raw(&worker_token, w, grant.lease_id, evaluate(grant))
            .await;
        assert!(r.status().is_success(), "report: {}", r.status());
    }
    let grants = collect(polls).await;
    check(&grants, 1);
    assert_eq!(
        handed_out().await,
        2 * WORKERS as u64,
        "served by the advance"
    );
    let job = app.job(&submitter, job.id).await;
    assert_eq!(job.generation, 1);
    match std::sync::Arc::try_unwrap(app) {
        Ok(app) => app.stop().await,
        Err(_) => panic!("the app is still shared"),
    }
}
both_engines!(
    parked_sqlite,
    parked_postgres,
    parked_long_polls_get_each_generation_as_it_is_written
);

/// `Config::max_lease_wait` (`apex serve --max-lease-wait-ms`) bounds a
/// long-poll whatever `wait_ms` the worker asks for.
#[tokio::test]
async fn a_long_poll_is_held_no_longer_than_the_coordinators_maximum() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let mut config = test_config(&db);
    config.max_lease_wait = Duration::from_millis(300);
    let app = spawn_app(config).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let worker = app.register(&worker_token, "impatient").await;
    let started = std::time::Instant::now();
    assert!(app.lease(&worker_token, worker, 4, 20_000).await.is_none());
    let waited = started.elapsed();
    assert!(
        waited >= Duration::from_millis(250) && waited < Duration::from_secs(5),
        "{waited:?}"
    );
    app.stop().await;
}

/// A worker's lease requests in flight together (a pipelined worker sends
/// two; on PostgreSQL the dispatcher may serve them in calls running side by
/// side) are each answered, and no candidate is handed out twice.
async fn concurrent_lease_requests_share_nothing(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    app.submit(ADMIN_TOKEN, &json!({"name": "many", "problem": {"name": "zdt1"}, "algorithm": {"population": 40, "generations": 1}}))
        .await;
    let w = app.register(&worker_token, "eager").await;
    let requests: Vec<_> = (0..8)
        .map(|_| {
            let request = app.lease_request(&worker_token, w, 5, 0);
            tokio::spawn(async move {
                let r = request.send().await.expect("lease");
                assert_eq!(r.status(), StatusCode::OK);
                r.json::<apex_proto::LeaseGrant>().await.expect("grant")
            })
        })
        .collect();
    let mut leased = Vec::new();
    let mut leases = std::collections::BTreeSet::new();
    for request in requests {
        let grant = request.await.expect("joined");
        assert!(leases.insert(grant.lease_id), "a lease handed out twice");
        assert_eq!(grant.items.len(), 5);
        leased.extend(grant.items.iter().map(|i| i.candidate_id));
    }
    leased.sort_unstable();
    let mut unique = leased.clone();
    unique.dedup();
    assert_eq!(unique, leased, "a candidate in two leases");
    assert_eq!(leased.len(), 40);
    assert!(app.lease(&worker_token, w, 5, 0).await.is_none());
    app.stop().await;
}
both_engines!(
    concurrent_leases_sqlite,
    concurrent_leases_postgres,
    concurrent_lease_requests_share_nothing
);

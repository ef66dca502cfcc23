//! Whole jobs run by fake workers: the front is bit-identical to a local run.

use std::collections::HashSet;

use apex_opt::{Nsga2, Settings, Termination};
use apex_proto::{FrontView, JobStatus, Role};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde_json::json;
use uuid::Uuid;

use crate::both_engines;
use crate::helpers::*;

const POPULATION: usize = 12;
const GENERATIONS: u32 = 6;
const SEED: u64 = 7;

pub(crate) fn zdt1_job() -> serde_json::Value {
    json!({
        "name": "zdt1-test",
        "problem": {"name": "zdt1"},
        "algorithm": {"population": POPULATION, "generations": GENERATIONS, "seed": SEED}
    })
}

/// (candidate id, objectives, x) of the local run's final front.
pub(crate) fn local_front() -> Vec<(u64, Vec<f64>, Vec<f64>)> {
    let problem = apex_problems::build("zdt1", &serde_json::Value::Null).expect("zdt1");
    let opt = Nsga2::new(
        problem.spec().clone(),
        Settings::gamultiobj(POPULATION),
        SEED,
    )
    .expect("opt");
    let r = apex_opt::continue_run(
        problem.as_ref(),
        opt,
        Termination::Generations(GENERATIONS),
        |_| {},
    )
    .expect("local run");
    r.front
        .iter()
        .map(|i| (i.id, i.objectives().to_vec(), i.x.clone()))
        .collect()
}

pub(crate) fn api_front(f: &FrontView) -> Vec<(u64, Vec<f64>, Vec<f64>)> {
    f.points
        .iter()
        .map(|p| (p.candidate_id, p.objectives.clone(), p.x.clone()))
        .collect()
}

/// Works until the job is done (or has reached `stop_at_generation`).
pub(crate) async fn work(
    app: &TestApp,
    token: &str,
    worker: Uuid,
    job: Uuid,
    batch: u32,
    shuffle: Option<u64>,
    stop_at_generation: Option<u64>,
) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(shuffle.unwrap_or(0));
    for _ in 0..10_000 {
        if let Some(grant) = app.lease(token, worker, batch, 200).await {
            let mut results = evaluate(&grant);
            if shuffle.is_some() {
                results.shuffle(&mut rng);
            }
            // Report in two parts to exercise partial reports.
            let second = results.split_off(results.len() / 2);
            for part in [results, second] {
                if part.is_empty() {
                    continue;
                }
                let r = app.report_raw(token, worker, grant.lease_id, part).await;
                let status = r.status();
                assert_eq!(
                    status,
                    reqwest::StatusCode::OK,
                    "{}",
                    r.text().await.unwrap_or_default()
                );
            }
        }
        if let Some(g) = stop_at_generation {
            if app.job(ADMIN_TOKEN, job).await.generation >= g {
                return;
            }
        }
        if finished(app, job).await {
            return;
        }
    }
    panic!("the job did not finish");
}

async fn finished(app: &TestApp, job: Uuid) -> bool {
    let v = app.job(ADMIN_TOKEN, job).await;
    assert_ne!(v.status, JobStatus::Failed, "job failed: {:?}", v.failure);
    v.status == JobStatus::Completed
}

pub(crate) async fn wait_completed(app: &TestApp, job: Uuid) {
    for _ in 0..500 {
        if finished(app, job).await {
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    panic!("the job did not complete");
}

async fn zdt1_matches_local(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    assert_eq!(
        job.budget_evaluations,
        (POPULATION as u64) * u64::from(GENERATIONS + 1)
    );
    let w = app.register(&worker_token, "w1").await;
    work(&app, &worker_token, w, job.id, 1000, None, None).await;
    wait_completed(&app, job.id).await;
    let view = app.job(ADMIN_TOKEN, job.id).await;
    assert_eq!(view.evaluations, view.budget_evaluations);
    assert_eq!(view.progress, 1.0);
    assert!(view.hypervolume.is_some());
    let front = app.front(ADMIN_TOKEN, job.id).await;
    let local = local_front();
    assert!(local.len() >= 3, "a real front: {local:?}");
    assert_eq!(api_front(&front), local);
    // The best of each objective (ZDT1 has no constraints): the front's.
    let lowest = |k: usize| local.iter().map(|p| p.1[k]).fold(f64::INFINITY, f64::min);
    assert_eq!(view.best_objectives, [lowest(0), lowest(1)]);
    // A job last advanced before the column existed has it from its state.
    db.execute("UPDATE jobs SET best_objectives = NULL").await;
    assert_eq!(
        app.job(ADMIN_TOKEN, job.id).await.best_objectives,
        view.best_objectives
    );
    // History: one row per generation, initial included.
    let history: Vec<apex_proto::GenerationView> = app
        .client
        .get(app.url(&format!("/jobs/{}/history", job.id)))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(history.len(), GENERATIONS as usize + 1);
    // One evaluation of the front.
    let p = &front.points[0];
    let ev: apex_proto::EvaluationView = app
        .client
        .get(app.url(&format!("/jobs/{}/evaluations/{}", job.id, p.candidate_id)))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(ev.x, p.x);
    assert_eq!(ev.status, "done");
    // Every candidate of the first generation, on the front or long
    // discarded, is found with its decision vector and evaluation.
    for candidate in 0..POPULATION as u64 {
        let ev: apex_proto::EvaluationView = app
            .client
            .get(app.url(&format!("/jobs/{}/evaluations/{candidate}", job.id)))
            .bearer_auth(ADMIN_TOKEN)
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        assert_eq!(ev.generation, 0);
        assert_eq!(ev.status, "done");
        assert_eq!(ev.x.len(), 30, "ZDT1 has 30 variables");
        assert_eq!(ev.evaluation.map(|e| e.objectives.len()), Some(2));
    }
    // Metrics count the evaluations.
    let metrics = app
        .client
        .get(format!("{}/metrics", app.address))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(metrics.contains("apex_evaluations_total "), "{metrics}");
    assert!(metrics.contains("apex_queue_depth 0"), "{metrics}");
    app.stop().await;
}
both_engines!(
    zdt1_matches_local_sqlite,
    zdt1_matches_local_postgres,
    zdt1_matches_local
);

async fn shuffled_two_workers(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w1 = app.register(&worker_token, "w1").await;
    let w2 = app.register(&worker_token, "w2").await;
    let (a, b) = tokio::join!(
        work(&app, &worker_token, w1, job.id, 5, Some(1), None),
        work(&app, &worker_token, w2, job.id, 3, Some(2), None),
    );
    let ((), ()) = (a, b);
    wait_completed(&app, job.id).await;
    let front = app.front(ADMIN_TOKEN, job.id).await;
    assert_eq!(api_front(&front), local_front());
    // Both workers did some of it.
    let workers: Vec<apex_proto::WorkerView> = app
        .client
        .get(app.url("/workers"))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let ids: HashSet<Uuid> = workers
        .iter()
        .filter(|w| w.evaluations > 0)
        .map(|w| w.id)
        .collect();
    assert!(ids.contains(&w1) && ids.contains(&w2), "{workers:?}");
    app.stop().await;
}
both_engines!(
    shuffled_two_workers_sqlite,
    shuffled_two_workers_postgres,
    shuffled_two_workers
);

async fn restart_mid_job(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = app.register(&worker_token, "w1").await;
    work(&app, &worker_token, w, job.id, 1000, None, Some(2)).await;
    // Leave a lease open across the restart: it is reported afterwards.
    let open = app.lease(&worker_token, w, 4, 1000).await;
    app.stop().await;

    let app = spawn_app(test_config(db)).await;
    let v = app.job(ADMIN_TOKEN, job.id).await;
    assert!(v.generation >= 2 && v.status == JobStatus::Running, "{v:?}");
    if let Some(grant) = open {
        let r = app
            .report_raw(&worker_token, w, grant.lease_id, evaluate(&grant))
            .await;
        assert_eq!(r.status(), reqwest::StatusCode::OK);
    }
    work(&app, &worker_token, w, job.id, 1000, None, None).await;
    wait_completed(&app, job.id).await;
    let front = app.front(ADMIN_TOKEN, job.id).await;
    assert_eq!(api_front(&front), local_front());
    app.stop().await;
}
both_engines!(
    restart_mid_job_sqlite,
    restart_mid_job_postgres,
    restart_mid_job
);

async fn pause_resume_cancel(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = app.register(&worker_token, "w1").await;
    let post = |path: String| {
        app.client
            .post(app.url(&path))
            .bearer_auth(ADMIN_TOKEN)
            .send()
    };
    let r = post(format!("/jobs/{}/pause", job.id)).await.unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::OK);
    assert!(
        app.lease(&worker_token, w, 100, 100).await.is_none(),
        "a paused job is not leased"
    );
    let r = post(format!("/jobs/{}/resume", job.id)).await.unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::OK);
    assert!(
        app.lease(&worker_token, w, 1, 1000).await.is_some(),
        "a resumed job is leased"
    );
    let r = post(format!("/jobs/{}/cancel", job.id)).await.unwrap();
    let v: apex_proto::JobView = r.json().await.unwrap();
    assert_eq!(v.status, JobStatus::Cancelled);
    assert!(
        app.lease(&worker_token, w, 100, 100).await.is_none(),
        "a cancelled job is not leased"
    );
    let r = post(format!("/jobs/{}/resume", job.id)).await.unwrap();
    expect_problem(r, reqwest::StatusCode::CONFLICT).await;
    app.stop().await;
}
both_engines!(
    pause_resume_cancel_sqlite,
    pause_resume_cancel_postgres,
    pause_resume_cancel
);

/// The same job again: every candidate is answered from the evaluation
/// cache, so it completes without any worker, with the same front.
async fn identical_job_comes_from_the_cache(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let first = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = app.register(&worker_token, "w1").await;
    work(&app, &worker_token, w, first.id, 1000, None, None).await;
    let before: apex_proto::WorkerView = app
        .client
        .get(app.url("/workers"))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap()
        .json::<Vec<apex_proto::WorkerView>>()
        .await
        .unwrap()
        .remove(0);
    let second = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    wait_completed(&app, second.id).await;
    assert_eq!(
        api_front(&app.front(ADMIN_TOKEN, second.id).await),
        local_front()
    );
    let after: apex_proto::WorkerView = app
        .client
        .get(app.url("/workers"))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap()
        .json::<Vec<apex_proto::WorkerView>>()
        .await
        .unwrap()
        .remove(0);
    assert_eq!(
        before.evaluations, after.evaluations,
        "nothing was simulated twice"
    );
    app.stop().await;
}
both_engines!(
    cache_sqlite,
    cache_postgres,
    identical_job_comes_from_the_cache
);

/// Two coordinators on one database, a worker alternating between them: the
/// compare-and-swap lets each generation advance exactly once.
async fn two_coordinators_one_database(db: &TestDb) {
    let a = spawn_app(test_config(db)).await;
    let b = spawn_app(test_config(db)).await;
    let worker_token = a.token("admin", Role::Worker).await;
    let job = a.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = a.register(&worker_token, "w1").await;
    let (r1, r2) = tokio::join!(
        work(&a, &worker_token, w, job.id, 4, Some(3), None),
        work(&b, &worker_token, w, job.id, 5, Some(4), None),
    );
    let ((), ()) = (r1, r2);
    wait_completed(&b, job.id).await;
    assert_eq!(
        api_front(&b.front(ADMIN_TOKEN, job.id).await),
        local_front()
    );
    let history: Vec<apex_proto::GenerationView> = a
        .client
        .get(a.url(&format!("/jobs/{}/history", job.id)))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let generations: Vec<u64> = history.iter().map(|h| h.generation).collect();
    assert_eq!(
        generations,
        (0..=u64::from(GENERATIONS)).collect::<Vec<_>>()
    );
    a.stop().await;
    b.stop().await;
}
both_engines!(
    two_coordinators_sqlite,
    two_coordinators_postgres,
    two_coordinators_one_database
);

/// SSE progress events end with the completed job.
async fn progress_events(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = app.register(&worker_token, "w1").await;
    let events = app
        .client
        .get(app.url(&format!("/jobs/{}/events", job.id)))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(events.status(), reqwest::StatusCode::OK);
    assert!(events.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/event-stream"));
    let (body, ()) = tokio::join!(
        async {
            tokio::time::timeout(std::time::Duration::from_secs(60), events.text())
                .await
                .expect("stream ends")
                .unwrap()
        },
        work(&app, &worker_token, w, job.id, 1000, None, None),
    );
    let progress: Vec<apex_proto::ProgressEvent> = body
        .lines()
        .filter_map(|l| l.strip_prefix("data: "))
        .map(|d| serde_json::from_str(d).unwrap())
        .collect();
    assert!(body.contains("event: progress"), "{body}");
    assert_eq!(progress.first().map(|p| p.status), Some(JobStatus::Running));
    assert_eq!(
        progress.last().map(|p| p.status),
        Some(JobStatus::Completed)
    );
    assert!(progress
        .windows(2)
        .all(|w| w[0].evaluations <= w[1].evaluations));
    app.stop().await;
}
both_engines!(events_sqlite, events_postgres, progress_events);

/// A job whose stored problem cannot be built (e.g. written by a newer
/// coordinator) is failed with a reason instead of blocking the driver.
async fn unbuildable_problem_fails_the_job(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let store = apex_store::Store::connect(&db.url).await.expect("store");
    let team = store
        .create_team("raw", apex_coordinator::now_ms())
        .await
        .expect("team");
    let problem = apex_problems::build("zdt1", &serde_json::Value::Null).unwrap();
    let opt = Nsga2::new(problem.spec().clone(), Settings::deb(8), 1).unwrap();
    let candidates = apex_coordinator::generation::candidates_of(&opt);
    let new_job = apex_store::NewJob {
        name: "broken".into(),
        problem: "zdt1".into(),
        problem_spec: json!({"name": "no-such-problem"}),
        algorithm: json!({"population": 8}),
        seed: 1,
        budget: json!({"termination": {"generations": 1}, "budget_evaluations": 16, "objective_names": ["f1", "f2"]}),
        state: serde_json::to_string(&opt).unwrap(),
        budget_evaluations: 16,
        estimated_cost: 16,
        evaluation_version: 1,
    };
    let job = store
        .create_job(team.id, &new_job, &candidates, apex_coordinator::now_ms())
        .await
        .unwrap();
    let worker_token = app.token("admin", Role::Worker).await;
    let w = app.register(&worker_token, "w1").await;
    let grant = app
        .lease(&worker_token, w, 100, 2000)
        .await
        .expect("its candidates");
    let zdt1 = |g: &apex_proto::LeaseGrant| -> Vec<apex_proto::ReportItem> {
        g.items
            .iter()
            .map(|i| apex_proto::ReportItem {
                job_id: i.job_id,
                candidate_id: i.candidate_id,
                evaluation: problem.evaluate(&i.x),
            })
            .collect()
    };
    let r = app
        .report_raw(&worker_token, w, grant.lease_id, zdt1(&grant))
        .await;
    // The report's shape check cannot build the problem either: refused, clearly.
    assert_eq!(r.status(), reqwest::StatusCode::CONFLICT);
    // Store the results directly, as an older coordinator would have.
    let items: Vec<apex_store::ReportItem> = zdt1(&grant)
        .into_iter()
        .map(|r| apex_store::ReportItem {
            job_id: apex_store::JobId(r.job_id),
            candidate_id: r.candidate_id,
            result: serde_json::to_value(&r.evaluation).unwrap(),
        })
        .collect();
    store
        .report(
            apex_store::LeaseId(grant.lease_id),
            apex_store::WorkerId(w),
            &items,
            apex_coordinator::now_ms(),
        )
        .await
        .unwrap();
    for _ in 0..200 {
        let j = store.load_job(job.id).await.unwrap();
        if j.status == apex_store::JobStatus::Failed {
            let reason = j.failure_reason.unwrap_or_default();
            assert!(reason.contains("no-such-problem"), "{reason}");
            store.close().await;
            app.stop().await;
            return;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    panic!("the job was not failed");
}
both_engines!(
    unbuildable_sqlite,
    unbuildable_postgres,
    unbuildable_problem_fails_the_job
);

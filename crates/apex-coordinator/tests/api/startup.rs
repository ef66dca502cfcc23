//! Starting and upgrading: a coordinator that listens before its database
//! is ready (`Launch`), and one that runs on a schema a release newer than
//! it knows (expand/contract migrations).

use std::time::{Duration, Instant};

use apex_coordinator::{Launch, StartupError};
use apex_proto::Role;
use reqwest::StatusCode;

use crate::helpers::*;
use crate::run::{api_front, local_front, wait_completed, work, zdt1_job};

// ---- expand/contract ---------------------------------------------------------

/// What the next release's migration might do: only add.
async fn apply_future_additive_migration(db: &TestDb, engine: Engine) {
    let checksum = match engine {
        Engine::Sqlite => "x'00'",
        Engine::Postgres => "'\\x00'::bytea",
    };
    let yes = match engine {
        Engine::Sqlite => "1",
        Engine::Postgres => "true",
    };
    db.execute(&format!(
        "INSERT INTO _sqlx_migrations (version, description, success, checksum, execution_time) \
         VALUES (9001, 'a later release', {yes}, {checksum}, 0)"
    ))
    .await;
    db.execute("ALTER TABLE jobs ADD COLUMN later_release_note TEXT")
        .await;
    db.execute("CREATE TABLE later_release_things (id BIGINT PRIMARY KEY, note TEXT)")
        .await;
}

async fn runs_a_job_on_a_schema_one_release_newer(db: &TestDb, engine: Engine) {
    // Today's binary creates the schema, then a later release adds to it.
    let app = spawn_app(test_config(db)).await;
    app.stop().await;
    apply_future_additive_migration(db, engine).await;
    // Today's binary again (a rollback, or an old pod restarting mid-rollout).
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = app.register(&worker_token, "w1").await;
    work(&app, &worker_token, w, job.id, 1000, None, None).await;
    wait_completed(&app, job.id).await;
    assert_eq!(
        api_front(&app.front(ADMIN_TOKEN, job.id).await),
        local_front()
    );
    app.stop().await;
}

async fn newer_schema_sqlite(db: &TestDb) {
    runs_a_job_on_a_schema_one_release_newer(db, Engine::Sqlite).await
}

async fn newer_schema_postgres(db: &TestDb) {
    runs_a_job_on_a_schema_one_release_newer(db, Engine::Postgres).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_a_job_on_a_schema_one_release_newer_sqlite() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    newer_schema_sqlite(&db).await;
    db.drop_db().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn runs_a_job_on_a_schema_one_release_newer_postgres() {
    let Some(db) = TestDb::fresh(Engine::Postgres).await else {
        return;
    };
    let outcome = futures_util::FutureExt::catch_unwind(std::panic::AssertUnwindSafe(
        newer_schema_postgres(&db),
    ))
    .await;
    db.drop_db().await;
    if let Err(panic) = outcome {
        std::panic::resume_unwind(panic);
    }
}

// ---- listening before the database is ready ----------------------------------

struct Launched {
    address: String,
    stop: tokio::sync::oneshot::Sender<()>,
    handle: tokio::task::JoinHandle<Result<(), StartupError>>,
}

async fn launch(database_url: &str) -> Launched {
    let db_url = database_url.to_owned();
    let config = apex_coordinator::Config {
        database_url: db_url,
        bind: "127.0.0.1:0".into(),
        admin_token: Some(ADMIN_TOKEN.into()),
        driver_tick: Duration::from_millis(20),
        ..apex_coordinator::Config::default()
    };
    let app = Launch::bind(config).await.expect("bind");
    let address = format!("http://127.0.0.1:{}", app.port());
    let (stop, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(app.run_until_stopped(async move {
        let _ = rx.await;
    }));
    Launched {
        address,
        stop,
        handle,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn listens_at_once_and_is_not_ready_while_the_database_is_unreachable() {
    // Nothing listens on port 1: every connection attempt is refused.
    let started = Instant::now();
    let app = launch("postgres://postgres@127.0.0.1:1/apex").await;
    let client = reqwest::Client::new();
    let health = client
        .get(format!("{}/healthz", app.address))
        .send()
        .await
        .expect("healthz answers");
    assert_eq!(health.status(), StatusCode::OK);
    assert_eq!(health.text().await.unwrap(), "ok\n");
    let ready = client
        .get(format!("{}/readyz", app.address))
        .send()
        .await
        .expect("readyz answers");
    assert!(ready.headers().contains_key(reqwest::header::RETRY_AFTER));
    let p = expect_problem(ready, StatusCode::SERVICE_UNAVAILABLE).await;
    assert!(p.detail.contains("database"), "{p:?}");
    // The API and the metrics need the store: 503 problem+json, no panic.
    for path in ["/api/v1/jobs", "/metrics", "/"] {
        let r = client
            .get(format!("{}{path}", app.address))
            .bearer_auth(ADMIN_TOKEN)
            .send()
            .await
            .expect("answers");
        expect_problem(r, StatusCode::SERVICE_UNAVAILABLE).await;
    }
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "took {:?} to answer",
        started.elapsed()
    );
    // Still retrying a few seconds on (no exit), and it stops when asked.
    tokio::time::sleep(Duration::from_secs(2)).await;
    assert!(
        !app.handle.is_finished(),
        "gave up on a database that may come back"
    );
    let _ = app.stop.send(());
    let ended = tokio::time::timeout(Duration::from_secs(40), app.handle)
        .await
        .expect("stops while retrying")
        .expect("task");
    assert!(ended.is_ok(), "{ended:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn turns_ready_once_the_store_is_migrated_and_serves_the_api() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let app = launch(&db.url).await;
    let client = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let r = client
            .get(format!("{}/readyz", app.address))
            .send()
            .await
            .expect("readyz answers");
        if r.status() == StatusCode::OK {
            assert_eq!(r.text().await.unwrap(), "ready\n");
            break;
        }
        assert_eq!(r.status(), StatusCode::SERVICE_UNAVAILABLE);
        assert!(Instant::now() < deadline, "/readyz never turned 200");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // The whole API on the same socket now.
    let r = client
        .post(format!("{}/api/v1/jobs", app.address))
        .bearer_auth(ADMIN_TOKEN)
        .json(&zdt1_job())
        .send()
        .await
        .expect("submit");
    assert_eq!(r.status(), StatusCode::CREATED);
    let _ = app.stop.send(());
    let ended = tokio::time::timeout(Duration::from_secs(30), app.handle)
        .await
        .expect("stops")
        .expect("task");
    assert!(ended.is_ok(), "{ended:?}");
    db.drop_db().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn gives_up_on_a_database_that_cannot_come_right() {
    // Not a failure that may pass: the error ends the run, promptly.
    let app = launch("mysql://apex@127.0.0.1/apex").await;
    let ended = tokio::time::timeout(Duration::from_secs(10), app.handle)
        .await
        .expect("gives up at once")
        .expect("task");
    match ended {
        Err(StartupError::Store(apex_store_error)) => {
            assert!(
                apex_store_error.to_string().contains("mysql"),
                "{apex_store_error}"
            )
        }
        other => panic!("{other:?}"),
    }
}

// ---- /metrics behind a token -------------------------------------------------

const METRICS_TOKEN: &str = "test-metrics-token-0123456789abcdef0123456789";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn metrics_answer_only_the_metrics_token_when_one_is_set() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let mut config = test_config(&db);
    config.metrics_token = Some(METRICS_TOKEN.into());
    let app = spawn_app(config).await;
    let metrics = format!("{}/metrics", app.address);
    // No token, a wrong one, another valid credential: 401 problem+json.
    for token in [None, Some("wrong-token"), Some(ADMIN_TOKEN)] {
        let mut r = app.client.get(&metrics);
        if let Some(t) = token {
            r = r.bearer_auth(t);
        }
        let r = r.send().await.expect("GET /metrics");
        assert!(
            r.headers().contains_key(reqwest::header::WWW_AUTHENTICATE),
            "{token:?}"
        );
        let p = expect_problem(r, StatusCode::UNAUTHORIZED).await;
        assert!(p.detail.contains("APEX_METRICS_TOKEN"), "{p:?}");
    }
    let r = app
        .client
        .get(&metrics)
        .bearer_auth(METRICS_TOKEN)
        .send()
        .await
        .expect("GET /metrics");
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.text().await.unwrap().contains("apex_queue_depth"));
    // The probes stay open.
    for path in ["/healthz", "/readyz"] {
        let r = app
            .client
            .get(format!("{}{path}", app.address))
            .send()
            .await
            .expect("probe");
        assert_eq!(r.status(), StatusCode::OK, "{path}");
    }
    app.stop().await;

    // Without the setting /metrics is open (Prometheus' default scrape).
    let app = spawn_app(test_config(&db)).await;
    let r = app
        .client
        .get(format!("{}/metrics", app.address))
        .send()
        .await
        .expect("GET /metrics");
    assert_eq!(r.status(), StatusCode::OK);
    app.stop().await;

    // A weak metrics token is refused like a weak admin token.
    let mut config = test_config(&db);
    config.metrics_token = Some("short".into());
    match apex_coordinator::Application::build(config).await {
        Err(StartupError::WeakCredential(why)) => {
            assert!(why.contains("APEX_METRICS_TOKEN"), "{why}")
        }
        Ok(_) => panic!("a weak metrics token was accepted"),
        Err(e) => panic!("{e}"),
    }
    db.drop_db().await;
}

// ---- workers -------------------------------------------------------------------

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_worker_shows_no_rate() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let app = spawn_app(test_config(&db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let w = app.register(&worker_token, "w1").await;
    let grant = app
        .lease(&worker_token, w, 1000, 1000)
        .await
        .expect("a lease");
    let r = app
        .report_raw(&worker_token, w, grant.lease_id, evaluate(&grant))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    // Registered 10 minutes ago, last seen 5 minutes ago: lost, with an
    // average rate over its life that is not zero.
    db.execute(
        "UPDATE workers SET registered_at = registered_at - 600000, \
         last_seen_at = last_seen_at - 300000",
    )
    .await;
    let workers: Vec<apex_proto::WorkerView> = app.get_json(ADMIN_TOKEN, "/workers").await;
    let view = workers.iter().find(|v| v.id == w).expect("the worker");
    assert!(!view.alive, "{view:?}");
    assert!(view.evaluations > 0, "{view:?}");
    assert_eq!(view.evaluations_per_s, 0.0, "{view:?}");
    let _ = job;
    app.stop().await;
    db.drop_db().await;
}

async fn register_as(app: &TestApp, token: &str, id: uuid::Uuid) -> reqwest::Response {
    app.client
        .post(app.url("/workers"))
        .bearer_auth(token)
        .json(&apex_proto::WorkerRegistration {
            name: "kept".into(),
            problems: vec!["zdt1".into()],
            threads: 2,
            worker_id: Some(id),
            evaluation_version: None,
        })
        .send()
        .await
        .expect("register")
}

async fn deregister(app: &TestApp, token: &str, id: uuid::Uuid) -> reqwest::Response {
    app.client
        .delete(app.url(&format!("/workers/{id}")))
        .bearer_auth(token)
        .send()
        .await
        .expect("deregister")
}

/// Reports `grant`'s results (200), then deregisters the worker (204).
async fn report_and_deregister(
    app: &TestApp,
    token: &str,
    id: uuid::Uuid,
    grant: &apex_proto::LeaseGrant,
) {
    let r = app
        .report_raw(token, id, grant.lease_id, evaluate(grant))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(
        deregister(app, token, id).await.status(),
        StatusCode::NO_CONTENT
    );
}

async fn identity_and_deregistration(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let token = app.token("admin", Role::Worker).await;
    let other = app.token("admin", Role::Worker).await;
    let id = uuid::Uuid::new_v4();
    // Registered twice under its own id (a restart): one row, that id.
    for _ in 0..2 {
        let r = register_as(&app, &token, id).await;
        assert_eq!(r.status(), StatusCode::CREATED);
        let reg: apex_proto::WorkerRegistered = r.json().await.expect("registered");
        assert_eq!(reg.worker_id, id);
    }
    let listed: Vec<apex_proto::WorkerView> = app.get_json(ADMIN_TOKEN, "/workers").await;
    assert_eq!(
        listed.iter().filter(|w| w.id == id).count(),
        1,
        "{listed:?}"
    );
    assert_eq!(listed.len(), 1, "{listed:?}");
    // Another credential cannot take the id over, nor deregister it.
    expect_problem(register_as(&app, &other, id).await, StatusCode::CONFLICT).await;
    // A worker of another evaluation version is refused, naming the field;
    // one that states this coordinator's version is registered.
    let versioned = |version: u32| apex_proto::WorkerRegistration {
        name: "versioned".into(),
        problems: vec!["zdt1".into()],
        threads: 1,
        worker_id: None,
        evaluation_version: Some(version),
    };
    let post = |reg: apex_proto::WorkerRegistration| {
        app.client
            .post(app.url("/workers"))
            .bearer_auth(&other)
            .json(&reg)
            .send()
    };
    let p = expect_problem(
        post(versioned(0)).await.expect("register"),
        StatusCode::UNPROCESSABLE_ENTITY,
    )
    .await;
    assert!(p.detail.contains("evaluation_version"), "{p:?}");
    let newer = apex_problems::EVALUATION_VERSION + 1;
    let p = expect_problem(
        post(versioned(newer)).await.expect("register"),
        StatusCode::CONFLICT,
    )
    .await;
    assert!(p.detail.contains("evaluation_version"), "{p:?}");
    assert!(p.detail.contains(&newer.to_string()), "{p:?}");
    let r = post(versioned(apex_problems::EVALUATION_VERSION))
        .await
        .expect("register");
    assert_eq!(r.status(), StatusCode::CREATED);
    let reg: apex_proto::WorkerRegistered = r.json().await.expect("registered");
    let r = app
        .client
        .delete(app.url(&format!("/workers/{}", reg.worker_id)))
        .bearer_auth(&other)
        .send()
        .await
        .expect("deregister");
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    let r = deregister(&app, &other, id).await;
    assert!(
        r.status() == StatusCode::FORBIDDEN || r.status() == StatusCode::NOT_FOUND,
        "{}",
        r.status()
    );
    // Holding a lease: refused; after the report: gone from the list.
    app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let grant = app.lease(&token, id, 4, 1000).await.expect("a lease");
    expect_problem(deregister(&app, &token, id).await, StatusCode::CONFLICT).await;
    report_and_deregister(&app, &token, id, &grant).await;
    let listed: Vec<apex_proto::WorkerView> = app.get_json(ADMIN_TOKEN, "/workers").await;
    assert!(listed.is_empty(), "{listed:?}");
    // Unknown now; registering under the id again starts it afresh.
    expect_problem(deregister(&app, &token, id).await, StatusCode::NOT_FOUND).await;
    assert_eq!(
        register_as(&app, &token, id).await.status(),
        StatusCode::CREATED
    );
    app.stop().await;
}
crate::both_engines!(
    a_worker_keeps_its_id_and_deregisters_sqlite,
    a_worker_keeps_its_id_and_deregisters_postgres,
    identity_and_deregistration
);

/// A worker of another evaluation version than the coordinator's (here: a
/// coordinator upgraded under a registered worker) gets no new work (409,
/// naming the field), but still hands in and releases what it holds.
async fn another_evaluation_version_gets_no_work(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let token = app.token("admin", Role::Worker).await;
    app.submit(ADMIN_TOKEN, &zdt1_job()).await;
    let id = app.register(&token, "left-behind").await;
    let grant = app.lease(&token, id, 4, 1000).await.expect("a lease");
    app.stop().await;
    let other = apex_problems::EVALUATION_VERSION + 1;
    db.execute(&format!(
        "UPDATE workers SET evaluation_version = {other} WHERE id = '{id}'"
    ))
    .await;
    let app = spawn_app(test_config(db)).await;
    let r = app
        .lease_request(&token, id, 4, 0)
        .send()
        .await
        .expect("lease");
    let p = expect_problem(r, StatusCode::CONFLICT).await;
    assert!(p.detail.contains("evaluation_version"), "{p:?}");
    assert!(p.detail.contains(&format!("version {other}")), "{p:?}");
    // The list shows an operator which workers were left behind.
    let listed: Vec<apex_proto::WorkerView> = app.get_json(ADMIN_TOKEN, "/workers").await;
    let row = listed.iter().find(|w| w.id == id).expect("listed");
    assert_eq!(row.evaluation_version, other, "{row:?}");
    report_and_deregister(&app, &token, id, &grant).await;
    app.stop().await;
}
crate::both_engines!(
    another_evaluation_version_gets_no_work_sqlite,
    another_evaluation_version_gets_no_work_postgres,
    another_evaluation_version_gets_no_work
);

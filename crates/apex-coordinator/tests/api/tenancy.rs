//! Issue 13, through HTTP: one team can neither corrupt nor starve another.
//! One test per defect found (each fails on the coordinator before the
//! issue), on SQLite and PostgreSQL where the store is involved.

use std::time::{Duration, Instant};

use apex_proto::{JobStatus, JobView, Role, TeamView, TokenCreated, TokenView, WorkerView};
use reqwest::StatusCode;
use serde_json::{json, Value};
use uuid::Uuid;

use crate::both_engines;
use crate::helpers::*;

/// The issue's body: the same for every team.
fn issue_job() -> Value {
    json!({"name": "p", "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 1, "seed": 4242}})
}

async fn team_id(app: &TestApp, name: &str) -> Uuid {
    let teams: Vec<TeamView> = app.get_json(ADMIN_TOKEN, "/teams").await;
    teams
        .into_iter()
        .find(|t| t.name == name)
        .map(|t| t.id)
        .expect("the team exists")
}

pub(crate) async fn set_limits(app: &TestApp, team: &str, limits: Value) -> reqwest::Response {
    let id = team_id(app, team).await;
    app.client
        .patch(app.url(&format!("/teams/{id}")))
        .bearer_auth(ADMIN_TOKEN)
        .json(&limits)
        .send()
        .await
        .unwrap()
}

async fn post_job(app: &TestApp, token: &str, body: &Value) -> reqwest::Response {
    app.client
        .post(app.url("/jobs"))
        .bearer_auth(token)
        .json(body)
        .send()
        .await
        .unwrap()
}

/// Defect 1: team A's worker answers A's job with false (but in-range)
/// values; team B's identical job must not be served from them.
async fn cross_team_cache_poisoning(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let a_submit = app.token("team-a", Role::Submitter).await;
    let a_worker = app.token("team-a", Role::Worker).await;
    let b_submit = app.token("team-b", Role::Submitter).await;
    let b_worker = app.token("team-b", Role::Worker).await;
    let a_job = app.submit(&a_submit, &issue_job()).await;
    let aw = app.register(&a_worker, "a-w").await;
    let grant = app.lease(&a_worker, aw, 100, 5000).await.expect("A's job");
    assert_eq!(grant.items.len(), 8);
    let poison: Vec<apex_proto::ReportItem> = grant
        .items
        .iter()
        .map(|i| apex_proto::ReportItem {
            job_id: i.job_id,
            candidate_id: i.candidate_id,
            evaluation: apex_opt::Evaluation::new(vec![0.0, 0.0]),
        })
        .collect();
    let r = app.report_raw(&a_worker, aw, grant.lease_id, poison).await;
    assert_eq!(r.status(), StatusCode::OK);
    // Team B submits the same body: nothing of it is done yet, and its own
    // worker gets every candidate to simulate.
    let b_job = app.submit(&b_submit, &issue_job()).await;
    assert_eq!(b_job.evaluations, 0, "served from team A's results");
    let bw = app.register(&b_worker, "b-w").await;
    let b_grant = app.lease(&b_worker, bw, 100, 5000).await.expect("B's job");
    assert_eq!(b_grant.items.len(), 8);
    assert!(b_grant.items.iter().all(|i| i.job_id == b_job.id));
    let honest = evaluate(&b_grant);
    let r = app
        .report_raw(&b_worker, bw, b_grant.lease_id, honest.clone())
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    // B's front is made of B's own results, not of A's poison.
    for _ in 0..200 {
        if app.job(&b_submit, b_job.id).await.generation >= 1 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let front = app.front(&b_submit, b_job.id).await;
    assert!(!front.points.is_empty());
    assert!(
        front.points.iter().all(|p| p.objectives != [0.0, 0.0]),
        "{front:?}"
    );
    let _ = a_job;
    app.stop().await;
}
both_engines!(
    cache_poisoning_sqlite,
    cache_poisoning_postgres,
    cross_team_cache_poisoning
);

/// Defect 2: problem options have ranges checked before anything runs, a
/// job's estimated cost is checked against the team's limit, and the
/// set-up (the corner's baseline) is bounded in time.
async fn cpu_exhaustion_through_options(db: &TestDb) {
    let mut config = test_config(db);
    config.setup_timeout = Duration::from_secs(10);
    let app = spawn_app(config).await;
    let token = app.token("team-a", Role::Submitter).await;
    let started = Instant::now();
    let r = post_job(
        &app,
        &token,
        &json!({"name": "c", "problem": {"name": "corner", "options": {"dt_s": 1e-6}}, "algorithm": {"population": 8, "generations": 1}}),
    )
    .await;
    let p = expect_problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(p.detail.contains("dt_s must lie in [0.001, 0.01]"), "{p:?}");
    assert!(
        started.elapsed() < Duration::from_secs(2),
        "refused at once, not after a simulation: {:?}",
        started.elapsed()
    );
    // The estimated cost (evaluations × steps of one) against the team's limit.
    let r = set_limits(&app, "team-a", json!({"max_job_cost": 1_000_000})).await;
    assert_eq!(r.status(), StatusCode::OK);
    let r = post_job(
        &app,
        &token,
        &json!({"name": "c", "problem": {"name": "corner", "options": {"dt_s": 0.001}}, "algorithm": {"population": 10, "generations": 9}}),
    )
    .await;
    let p = expect_problem(r, StatusCode::FORBIDDEN).await;
    assert_eq!(p.kind, "/problems/limit-exceeded");
    assert_eq!(p.limit.as_deref(), Some("max_job_cost"));
    assert_eq!(
        (p.current, p.requested, p.maximum),
        (Some(0), Some(100 * 15_001), Some(1_000_000))
    );
    assert!(p.detail.contains("max_job_cost"), "{p:?}");
    assert!(app.jobs(&token).await.is_empty(), "nothing written");
    app.stop().await;
}
both_engines!(
    cpu_exhaustion_sqlite,
    cpu_exhaustion_postgres,
    cpu_exhaustion_through_options
);

/// The baseline simulation runs off the runtime and is given up on (503
/// with Retry-After) when it takes longer than allowed; nothing is written.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_set_up_over_its_time_is_answered_503_and_writes_nothing() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let mut config = test_config(&db);
    config.setup_timeout = Duration::from_millis(1);
    let app = spawn_app(config).await;
    let token = app.token("team-a", Role::Submitter).await;
    let r = post_job(
        &app,
        &token,
        &json!({"name": "c", "problem": {"name": "corner"}, "algorithm": {"population": 8, "generations": 1}}),
    )
    .await;
    let retry = r.headers().get("retry-after").cloned();
    let p = expect_problem(r, StatusCode::SERVICE_UNAVAILABLE).await;
    assert!(p.detail.contains("did not finish"), "{p:?}");
    assert!(retry.is_some());
    assert!(app.jobs(&token).await.is_empty());
    app.stop().await;
}

/// Defect 3: per-team quotas, set by the operator; over one, 429 or 403
/// naming the limit, the use and the maximum, and nothing written.
async fn quotas(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let a = app.token("team-a", Role::Submitter).await;
    let a_admin = app.token("team-a", Role::Admin).await;
    let b = app.token("team-b", Role::Submitter).await;
    let small = |name: &str| json!({"name": name, "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 4}});
    // Only the operator sets limits; values have ranges.
    let id = team_id(&app, "team-a").await;
    let r = app
        .client
        .patch(app.url(&format!("/teams/{id}")))
        .bearer_auth(&a_admin)
        .json(&json!({"max_active_jobs": 100}))
        .send()
        .await
        .unwrap();
    expect_problem(r, StatusCode::FORBIDDEN).await;
    let r = set_limits(&app, "team-a", json!({"max_active_jobs": 0})).await;
    expect_problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    let r = set_limits(&app, "team-a", json!({"max_active_jobs": 1, "colour": 1})).await;
    expect_problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    let r = set_limits(
        &app,
        "team-a",
        json!({"max_active_jobs": 1, "max_queued_evaluations": 100}),
    )
    .await;
    assert_eq!(r.status(), StatusCode::OK);
    let view: TeamView = r.json().await.unwrap();
    assert_eq!(view.limits.max_active_jobs, 1);
    assert_eq!(
        view.limits.max_job_cost,
        apex_store::TeamLimits::DEFAULT.max_job_cost
    );

    // Over the queued evaluations: 429 with the numbers.
    let r = post_job(&app, &a, &json!({"name": "big", "problem": {"name": "zdt1"}, "algorithm": {"population": 100, "generations": 1}})).await;
    assert!(r.headers().contains_key("retry-after"));
    let p = expect_problem(r, StatusCode::TOO_MANY_REQUESTS).await;
    assert_eq!(p.limit.as_deref(), Some("max_queued_evaluations"));
    assert_eq!(
        (p.current, p.requested, p.maximum),
        (Some(0), Some(200), Some(100))
    );
    // One job fits; the second is over the active jobs.
    app.submit(&a, &small("one")).await;
    let r = post_job(&app, &a, &small("two")).await;
    let p = expect_problem(r, StatusCode::TOO_MANY_REQUESTS).await;
    assert_eq!(p.limit.as_deref(), Some("max_active_jobs"));
    assert_eq!((p.current, p.maximum), (Some(1), Some(1)));
    assert_eq!(app.jobs(&a).await.len(), 1, "nothing written");
    // The other team is not limited by them.
    app.submit(&b, &small("theirs")).await;
    app.submit(&b, &small("theirs too")).await;
    // The team admin reads its own team's limits and usage, not the others'.
    let teams: Vec<TeamView> = app.get_json(&a_admin, "/teams").await;
    assert_eq!(teams.len(), 1);
    assert_eq!(teams[0].usage.active_jobs, 1);
    assert_eq!(teams[0].usage.queued_evaluations, 40);
    // A finished job can be deleted, which frees its stored evaluations.
    let job = app.jobs(&a).await.remove(0);
    let r = app
        .client
        .delete(app.url(&format!("/jobs/{}", job.id)))
        .bearer_auth(&a)
        .send()
        .await
        .unwrap();
    expect_problem(r, StatusCode::CONFLICT).await;
    app.client
        .post(app.url(&format!("/jobs/{}/cancel", job.id)))
        .bearer_auth(&a)
        .send()
        .await
        .unwrap();
    let r = app
        .client
        .delete(app.url(&format!("/jobs/{}", job.id)))
        .bearer_auth(&a)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::NO_CONTENT);
    assert!(app.jobs(&a).await.is_empty());
    app.stop().await;
}
both_engines!(quotas_sqlite, quotas_postgres, quotas);

/// Defect 4: reported results are checked: NaN, inf, null and -1e308 are
/// refused with 422, the lease stays held and nothing changes.
async fn reported_results_are_checked(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app.submit(ADMIN_TOKEN, &issue_job()).await;
    let w = app.register(&worker_token, "w").await;
    let grant = app.lease(&worker_token, w, 100, 5000).await.expect("work");
    let item = &grant.items[0];
    for objectives in [
        json!(["NaN", 1.0]),
        json!(["inf", 1.0]),
        json!([null, 1.0]),
        json!([-1e308, 1.0]),
        json!([0.5]),
        json!([0.5, 1.0, 2.0]),
    ] {
        let body = json!({"worker_id": w, "results": [{"job_id": item.job_id, "candidate_id": item.candidate_id, "evaluation": {"objectives": objectives}}]});
        let r = app
            .client
            .post(app.url(&format!("/leases/{}/report", grant.lease_id)))
            .bearer_auth(&worker_token)
            .json(&body)
            .send()
            .await
            .unwrap();
        let p = expect_problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
        assert!(
            p.detail.contains("lease is still held"),
            "{objectives}: {p:?}"
        );
    }
    let unchanged = app.job(ADMIN_TOKEN, job.id).await;
    assert_eq!(unchanged.evaluations, 0);
    // The lease is still held: the honest report is accepted whole.
    let r = app
        .report_raw(&worker_token, w, grant.lease_id, evaluate(&grant))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    let ack: apex_proto::ReportAck = r.json().await.unwrap();
    assert_eq!(ack.accepted, 8);
    app.stop().await;
}
both_engines!(
    reported_results_sqlite,
    reported_results_postgres,
    reported_results_are_checked
);

/// Defect 5: tokens can be listed (without secrets) and revoked, may
/// expire, and record their last use.
async fn token_lifecycle(db: &TestDb) {
    let mut config = test_config(db);
    config.token_cache_ttl = Duration::from_millis(200);
    let app = spawn_app(config.clone()).await;
    let other = spawn_app(config).await;
    let create = |body: Value| {
        app.client
            .post(app.url("/tokens"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&body)
            .send()
    };
    let r = create(
        json!({"team": "team-a", "role": "viewer", "label": "laptop", "expires_in_s": 3600}),
    )
    .await
    .unwrap();
    assert_eq!(r.status(), StatusCode::CREATED);
    let viewer: TokenCreated = r.json().await.unwrap();
    let expiry = viewer.expires_at_ms.expect("an expiry");
    assert!((expiry - apex_coordinator::now_ms() - 3_600_000).abs() < 60_000);
    let r = create(json!({"team": "team-a", "role": "viewer", "expires_in_s": 5}))
        .await
        .unwrap();
    let p = expect_problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(p.detail.contains("expires_in_s"), "{p:?}");
    let b_admin = app.token("team-b", Role::Admin).await;
    // Used on both coordinators.
    for a in [&app, &other] {
        let r = a.get(&viewer.token, "/jobs").await;
        assert_eq!(r.status(), StatusCode::OK);
    }
    // Listed, never with a secret; the last use is known.
    let listed = app.get(ADMIN_TOKEN, "/tokens").await.text().await.unwrap();
    assert!(!listed.contains(&viewer.token), "a secret was listed");
    let tokens: Vec<TokenView> = serde_json::from_str(&listed).unwrap();
    let mine = tokens.iter().find(|t| t.id == viewer.id).expect("listed");
    assert_eq!(
        (mine.label.as_str(), mine.team.as_str()),
        ("laptop", "team-a")
    );
    assert_eq!(mine.expires_at_ms, Some(expiry));
    for _ in 0..100 {
        let tokens: Vec<TokenView> = app.get_json(ADMIN_TOKEN, "/tokens").await;
        if tokens
            .iter()
            .any(|t| t.id == viewer.id && t.last_used_at_ms.is_some())
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // Another team's admin neither sees nor revokes it.
    let theirs: Vec<TokenView> = app.get_json(&b_admin, "/tokens").await;
    assert!(theirs.iter().all(|t| t.team == "team-b"));
    let r = app
        .client
        .delete(app.url(&format!("/tokens/{}", viewer.id)))
        .bearer_auth(&b_admin)
        .send()
        .await
        .unwrap();
    expect_problem(r, StatusCode::NOT_FOUND).await;
    // Revoked: refused at once here, within the cache's lifetime there.
    let r = app
        .client
        .delete(app.url(&format!("/tokens/{}", viewer.id)))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.json::<TokenView>().await.unwrap().revoked);
    let r = app.get(&viewer.token, "/jobs").await;
    expect_problem(r, StatusCode::UNAUTHORIZED).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let r = other.get(&viewer.token, "/jobs").await;
    expect_problem(r, StatusCode::UNAUTHORIZED).await;
    // An expired token is refused like a revoked one.
    let submitter = app.token("team-a", Role::Submitter).await;
    db.execute("UPDATE tokens SET expires_at = 1 WHERE revoked = false AND role = 'submitter'")
        .await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let r = app.get(&submitter, "/jobs").await;
    expect_problem(r, StatusCode::UNAUTHORIZED).await;
    other.stop().await;
    app.stop().await;
}
both_engines!(tokens_sqlite, tokens_postgres, token_lifecycle);

/// Defect 6: a worker belongs to the token that registered it, and a team
/// sees only its own workers (the fleet's as anonymous capacity).
async fn workers_are_bound_to_their_tokens(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let a_worker = app.token("team-a", Role::Worker).await;
    let a_viewer = app.token("team-a", Role::Viewer).await;
    let b_worker = app.token("team-b", Role::Worker).await;
    let b_viewer = app.token("team-b", Role::Viewer).await;
    let a_submit = app.token("team-a", Role::Submitter).await;
    app.submit(&a_submit, &issue_job()).await;
    let aw = app.register(&a_worker, "rack-a.example").await;
    let bw = app.register(&b_worker, "rack-b.example").await;
    let fleet = app.register(FLEET_WORKER_TOKEN, "fleet-rack.example").await;
    let grant = app.lease(&a_worker, aw, 4, 5000).await.expect("work");
    // Team B's token acting as team A's worker: 403 everywhere, nothing moves.
    let lease = app
        .client
        .post(app.url(&format!("/workers/{aw}/lease")))
        .bearer_auth(&b_worker)
        .json(&json!({"max_candidates": 4}))
        .send()
        .await
        .unwrap();
    expect_problem(lease, StatusCode::FORBIDDEN).await;
    let hb = app
        .client
        .post(app.url(&format!("/workers/{aw}/heartbeat")))
        .bearer_auth(&b_worker)
        .json(&json!({"lease_ids": [grant.lease_id]}))
        .send()
        .await
        .unwrap();
    expect_problem(hb, StatusCode::FORBIDDEN).await;
    let r = app
        .report_raw(&b_worker, aw, grant.lease_id, evaluate(&grant))
        .await;
    expect_problem(r, StatusCode::FORBIDDEN).await;
    let r = app
        .client
        .post(app.url(&format!("/leases/{}/release", grant.lease_id)))
        .bearer_auth(&b_worker)
        .json(&json!({"worker_id": aw}))
        .send()
        .await
        .unwrap();
    expect_problem(r, StatusCode::FORBIDDEN).await;
    // Even another token of the same team: a worker is its token's.
    let a_other = app.token("team-a", Role::Worker).await;
    let r = app
        .report_raw(&a_other, aw, grant.lease_id, evaluate(&grant))
        .await;
    expect_problem(r, StatusCode::FORBIDDEN).await;
    // Its own token still reports.
    let r = app
        .report_raw(&a_worker, aw, grant.lease_id, evaluate(&grant))
        .await;
    assert_eq!(r.status(), StatusCode::OK);
    // Who sees which worker.
    let seen_by_b: Vec<WorkerView> = app.get_json(&b_viewer, "/workers").await;
    let ids: Vec<Uuid> = seen_by_b.iter().map(|w| w.id).collect();
    assert!(
        ids.contains(&bw) && ids.contains(&fleet) && !ids.contains(&aw),
        "{seen_by_b:?}"
    );
    let f = seen_by_b.iter().find(|w| w.id == fleet).unwrap();
    assert!(f.fleet);
    assert_eq!(
        (f.name.as_str(), f.evaluations),
        ("fleet", 0),
        "anonymous capacity"
    );
    let seen_by_a: Vec<WorkerView> = app.get_json(&a_viewer, "/workers").await;
    let mine = seen_by_a.iter().find(|w| w.id == aw).unwrap();
    assert_eq!(
        (mine.name.as_str(), mine.evaluations),
        ("rack-a.example", 4)
    );
    assert!(seen_by_a.iter().all(|w| w.id != bw));
    let all: Vec<WorkerView> = app.get_json(ADMIN_TOKEN, "/workers").await;
    assert_eq!(all.len(), 3, "the admin team sees every worker");
    assert_eq!(
        all.iter().find(|w| w.id == fleet).unwrap().name,
        "fleet-rack.example"
    );
    app.stop().await;
}
both_engines!(
    worker_binding_sqlite,
    worker_binding_postgres,
    workers_are_bound_to_their_tokens
);

/// Defect 7: weak or example credentials are refused at start, naming the
/// variable; the repository's example values are all covered.
#[tokio::test]
async fn weak_credentials_are_refused_at_start() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    // Every value the repository gives either variable: `VAR=value`,
    // `VAR: value` (shell substitutions and placeholders excepted).
    let mut files: Vec<std::path::PathBuf> = [".env.example", "deploy/secret.yaml", "README.md"]
        .iter()
        .map(|f| root.join(f))
        .collect();
    for dir in ["docs", "deploy"] {
        for entry in std::fs::read_dir(root.join(dir)).expect(dir) {
            let path = entry.expect("entry").path();
            if path
                .extension()
                .is_some_and(|e| e == "md" || e == "yaml" || e == "yml")
            {
                files.push(path);
            }
        }
    }
    let mut examples: Vec<String> = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).expect("a repository file");
        for var in ["APEX_ADMIN_TOKEN", "APEX_WORKER_TOKEN"] {
            for (at, _) in text.match_indices(var) {
                let rest = &text[at + var.len()..];
                let Some(rest) = rest.strip_prefix('=').or_else(|| rest.strip_prefix(": ")) else {
                    continue;
                };
                let value: String = rest
                    .chars()
                    .take_while(|c| !c.is_whitespace() && !"`'\"".contains(*c))
                    .collect();
                if !value.is_empty() && !value.starts_with(['$', '<']) {
                    examples.push(value);
                }
            }
        }
    }
    assert!(examples.len() >= 4, "{examples:?}");
    for e in &examples {
        assert!(
            apex_coordinator::EXAMPLE_TOKENS.contains(&e.as_str())
                || e.len() < apex_coordinator::MIN_TOKEN_CHARS,
            "{e:?} is in the repository but not in EXAMPLE_TOKENS"
        );
    }
    let short = ["x".to_owned(), "secret".to_owned(), "a".repeat(31)];
    for token in examples.iter().chain(&short) {
        for worker in [false, true] {
            let mut config = test_config(&db);
            if worker {
                config.worker_token = Some(token.clone());
            } else {
                config.admin_token = Some(token.clone());
            }
            match apex_coordinator::Application::build(config).await {
                Err(apex_coordinator::StartupError::WeakCredential(why)) => {
                    let var = if worker {
                        "APEX_WORKER_TOKEN"
                    } else {
                        "APEX_ADMIN_TOKEN"
                    };
                    assert!(why.contains(var), "{why}");
                }
                Ok(_) => panic!("{token:?} was accepted"),
                Err(e) => panic!("{token:?}: {e}"),
            }
        }
    }
    // The same secret for the admin and the fleet's workers is refused too.
    let mut config = test_config(&db);
    config.worker_token = config.admin_token.clone();
    assert!(matches!(
        apex_coordinator::Application::build(config).await,
        Err(apex_coordinator::StartupError::WeakCredential(_))
    ));
    db.drop_db().await;
}

/// Defect 8: failed authentications are braked per client address (429
/// with Retry-After), while a token known good still passes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn guessing_tokens_is_braked_per_address() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let mut config = test_config(&db);
    config.auth_failures_per_minute = 5;
    let app = spawn_app(config).await;
    let viewer = app.token("team-a", Role::Viewer).await;
    assert_eq!(app.get(&viewer, "/jobs").await.status(), StatusCode::OK);
    let mut statuses = Vec::new();
    for i in 0..20 {
        let guess = format!("apex_guess_{i:04}");
        statuses.push(app.get(&guess, "/jobs").await.status());
    }
    assert_eq!(&statuses[..5], &[StatusCode::UNAUTHORIZED; 5]);
    assert!(
        statuses[5..]
            .iter()
            .all(|s| *s == StatusCode::TOO_MANY_REQUESTS),
        "{statuses:?}"
    );
    let r = app.get("apex_guess_last", "/jobs").await;
    let retry: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=61).contains(&retry), "{retry}");
    expect_problem(r, StatusCode::TOO_MANY_REQUESTS).await;
    // A token that authenticated before is not locked out by the guesser.
    assert_eq!(app.get(&viewer, "/jobs").await.status(), StatusCode::OK);
    app.stop().await;
    db.drop_db().await;
}

/// Defect 9: event streams are capped per token.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn event_streams_are_capped_per_token() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let mut config = test_config(&db);
    config.event_streams_per_token = 2;
    let app = spawn_app(config).await;
    let viewer = app.token("team-a", Role::Viewer).await;
    let other = app.token("team-a", Role::Viewer).await;
    let submitter = app.token("team-a", Role::Submitter).await;
    let job = app.submit(&submitter, &issue_job()).await;
    let open = |token: &str| {
        app.client
            .get(app.url(&format!("/jobs/{}/events", job.id)))
            .bearer_auth(token)
            .send()
    };
    let first = open(&viewer).await.unwrap();
    let second = open(&viewer).await.unwrap();
    assert_eq!(
        (first.status(), second.status()),
        (StatusCode::OK, StatusCode::OK)
    );
    let third = open(&viewer).await.unwrap();
    assert!(third.headers().contains_key("retry-after"));
    expect_problem(third, StatusCode::TOO_MANY_REQUESTS).await;
    assert_eq!(
        open(&other).await.unwrap().status(),
        StatusCode::OK,
        "per token"
    );
    // Closing one frees its place.
    drop(first);
    let mut reopened = StatusCode::TOO_MANY_REQUESTS;
    for _ in 0..100 {
        reopened = open(&viewer).await.unwrap().status();
        if reopened == StatusCode::OK {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert_eq!(reopened, StatusCode::OK);
    drop(second);
    app.stop().await;
    db.drop_db().await;
}

/// Defect 10: a 401 names its scheme, the scheme is read without regard to
/// case, and a lost database is 503 with Retry-After, not 500.
async fn small_protocol_items(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let viewer = app.token("team-a", Role::Viewer).await;
    let r = app.client.get(app.url("/jobs")).send().await.unwrap();
    assert_eq!(
        r.headers()
            .get("www-authenticate")
            .and_then(|v| v.to_str().ok()),
        Some("Bearer realm=\"apex\"")
    );
    expect_problem(r, StatusCode::UNAUTHORIZED).await;
    for scheme in ["bearer", "BEARER", "Bearer"] {
        let r = app
            .client
            .get(app.url("/jobs"))
            .header("Authorization", format!("{scheme} {viewer}"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::OK, "{scheme}");
    }
    // The database goes away under the coordinator.
    lose_database(db).await;
    let mut last = None;
    for _ in 0..50 {
        let r = app.get(ADMIN_TOKEN, "/jobs").await;
        if r.status() != StatusCode::OK {
            last = Some(r);
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let r = last.expect("the lost database is noticed");
    let retry = r.headers().get("retry-after").cloned();
    let p = expect_problem(r, StatusCode::SERVICE_UNAVAILABLE).await;
    assert!(p.detail.contains("database"), "{p:?}");
    assert!(retry.is_some());
    app.stop().await;
}
both_engines!(
    small_items_sqlite,
    small_items_postgres,
    small_protocol_items
);

/// Makes the test database unusable: dropped (PostgreSQL, with its
/// connections), or overwritten with bytes that are no database (SQLite).
async fn lose_database(db: &TestDb) {
    match db.sqlite_path() {
        Some(path) => {
            for suffix in ["", "-wal", "-shm"] {
                let file = format!("{}{suffix}", path.display());
                if std::path::Path::new(&file).exists() {
                    std::fs::write(&file, vec![0x5a; 64 * 1024]).expect("overwrite");
                }
            }
        }
        None => db.drop_now().await,
    }
}

/// Fair share: two teams, one big and one small job each, submitted big
/// ones first; the small jobs progress at a rate within 2× of the big ones'
/// while all four run, and every front is still the local run's.
async fn fair_share_between_teams_and_jobs(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let job = |name: &str, population: usize, seed: u64| json!({"name": name, "problem": {"name": "zdt1"}, "algorithm": {"population": population, "generations": 6, "seed": seed}});
    let a = app.token("team-a", Role::Submitter).await;
    let b = app.token("team-b", Role::Submitter).await;
    let specs = [
        (a.clone(), "a-big", 48usize, 11u64),
        (b.clone(), "b-big", 48, 12),
        (a.clone(), "a-small", 12, 13),
        (b.clone(), "b-small", 12, 14),
    ];
    let mut jobs: Vec<(String, JobView, usize, u64)> = Vec::new();
    for (token, name, population, seed) in &specs {
        let v = app.submit(token, &job(name, *population, *seed)).await;
        jobs.push((token.clone(), v, *population, *seed));
    }
    // One fleet worker, four candidates a lease: what it is given is what
    // the fair share decides.
    let w = app.register(FLEET_WORKER_TOKEN, "fleet").await;
    let mut at_first_finish: Option<Vec<u64>> = None;
    for _ in 0..5000 {
        if let Some(grant) = app.lease(FLEET_WORKER_TOKEN, w, 4, 500).await {
            let r = app
                .report_raw(FLEET_WORKER_TOKEN, w, grant.lease_id, evaluate(&grant))
                .await;
            assert_eq!(r.status(), StatusCode::OK);
        }
        let mut views = Vec::new();
        for (token, v, ..) in &jobs {
            views.push(app.job(token, v.id).await);
        }
        if at_first_finish.is_none() && views.iter().any(|v| v.status == JobStatus::Completed) {
            at_first_finish = Some(views.iter().map(|v| v.evaluations).collect());
        }
        if views.iter().all(|v| v.status == JobStatus::Completed) {
            break;
        }
    }
    // While all four ran (until the first finished): each job's evaluations
    // so far are its progress rate × the same time.
    let e = at_first_finish.expect("a job finished");
    eprintln!("evaluations when the first job finished: {e:?}");
    for small in [2, 3] {
        for big in [0, 1] {
            let (s, g) = (e[small] as f64, e[big] as f64);
            assert!(
                s >= g / 2.0 && s <= g * 2.0,
                "small {s} against big {g}: {e:?}"
            );
        }
    }
    // Determinism: every front is the local run's, bit for bit.
    for (token, v, population, seed) in &jobs {
        let front = app.front(token, v.id).await;
        let local = local_zdt1_front(*population, 6, *seed);
        let api: Vec<(u64, Vec<f64>, Vec<f64>)> = front
            .points
            .iter()
            .map(|p| (p.candidate_id, p.objectives.clone(), p.x.clone()))
            .collect();
        assert_eq!(api, local, "{}", v.name);
    }
    app.stop().await;
}
both_engines!(
    fair_share_sqlite,
    fair_share_postgres,
    fair_share_between_teams_and_jobs
);

fn local_zdt1_front(
    population: usize,
    generations: u32,
    seed: u64,
) -> Vec<(u64, Vec<f64>, Vec<f64>)> {
    let problem = apex_problems::build("zdt1", &Value::Null).expect("zdt1");
    let opt = apex_opt::Nsga2::new(
        problem.spec().clone(),
        apex_opt::Settings::gamultiobj(population),
        seed,
    )
    .expect("opt");
    let r = apex_opt::continue_run(
        problem.as_ref(),
        opt,
        apex_opt::Termination::Generations(generations),
        |_| {},
    )
    .expect("local run");
    r.front
        .iter()
        .map(|i| (i.id, i.objectives().to_vec(), i.x.clone()))
        .collect()
}

/// docs/security.md states the defaults the code has.
#[test]
fn the_security_page_states_the_defaults_the_code_has() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/security.md");
    let page = std::fs::read_to_string(path).expect("docs/security.md");
    let team = apex_store::TeamLimits::DEFAULT;
    let config = apex_coordinator::Config::default();
    let secs = |d: Duration| format!("{} s", d.as_secs());
    let rows = [
        ("weight", team.weight.to_string()),
        ("max_active_jobs", team.max_active_jobs.to_string()),
        (
            "max_queued_evaluations",
            team.max_queued_evaluations.to_string(),
        ),
        (
            "max_stored_evaluations",
            team.max_stored_evaluations.to_string(),
        ),
        ("max_job_cost", team.max_job_cost.to_string()),
        (
            "auth_failures_per_minute",
            config.auth_failures_per_minute.to_string(),
        ),
        (
            "event_streams_per_token",
            config.event_streams_per_token.to_string(),
        ),
        ("token_cache_ttl", secs(config.token_cache_ttl)),
        ("setup_slots", config.setup_slots.to_string()),
        ("setup_timeout", secs(config.setup_timeout)),
    ];
    for (name, value) in rows {
        let row = format!("| `{name}` | {value} |");
        assert!(page.contains(&row), "docs/security.md lacks the row {row}");
    }
    assert!(page.contains(&format!(
        "shorter than {} characters",
        apex_coordinator::MIN_TOKEN_CHARS
    )));
    assert!(page.contains(&format!(
        "`dt_s` in [{}, {}] s",
        apex_problems::corner::MIN_DT_S,
        apex_sim::sim::MAX_DT_S
    )));
}

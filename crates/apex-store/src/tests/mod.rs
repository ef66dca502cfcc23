//! Every test runs on both engines: [`each_engine`] hands the test body a
//! fresh store on a temporary SQLite file, then one on a fresh PostgreSQL
//! schema (dropped afterwards, also when the body panics).
//!
//! PostgreSQL is taken from `APEX_TEST_POSTGRES_URL` (default
//! `postgres://postgres@127.0.0.1:5432/test`). When it cannot be reached the
//! PostgreSQL half is skipped with a notice, unless `CI=true`: then it fails.

mod advance;
mod handout;
mod jobs;
mod laps;
mod leases;
mod misc;
mod tenancy;
mod tokens;
mod upgrade;

use std::future::Future;

use serde_json::{json, Value};
use sqlx::postgres::PgPoolOptions;

use crate::*;

pub(crate) const T0: i64 = 1_700_000_000_000;

/// One fresh database for a test body.
#[derive(Clone)]
pub(crate) struct TestDb {
    pub store: Store,
    /// Opens a second `Store` on the same database (a second coordinator).
    pub url: String,
}

impl TestDb {
    pub async fn another_store(&self) -> Store {
        Store::connect(&self.url).await.expect("second store")
    }

    /// Runs a query returning one text column, for looking at raw rows.
    pub async fn raw_strings(&self, sql: &str) -> Vec<String> {
        match &self.store.backend {
            Backend::Sqlite(s) => sqlx::query_scalar(sql)
                .fetch_all(s.reader())
                .await
                .expect("raw query"),
            Backend::Postgres(p) => sqlx::query_scalar(sql)
                .fetch_all(p.pool())
                .await
                .expect("raw query"),
        }
    }

    /// Runs a query returning one integer, for counting raw rows.
    pub async fn raw_count(&self, sql: &str) -> i64 {
        match &self.store.backend {
            Backend::Sqlite(s) => sqlx::query_scalar(sql)
                .fetch_one(s.reader())
                .await
                .expect("raw query"),
            Backend::Postgres(p) => sqlx::query_scalar(sql)
                .fetch_one(p.pool())
                .await
                .expect("raw query"),
        }
    }
}

fn postgres_url() -> String {
    std::env::var("APEX_TEST_POSTGRES_URL")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".to_owned())
}

fn with_search_path(url: &str, schema: &str) -> String {
    let sep = if url.contains('?') { '&' } else { '?' };
    format!("{url}{sep}options[search_path]={schema}")
}

/// Runs `body` once per engine, each time on a fresh, empty database.
pub(crate) async fn each_engine<F, Fut>(body: F)
where
    F: Fn(TestDb) -> Fut,
    Fut: Future<Output = ()> + Send + 'static,
{
    // SQLite: a file in a temporary directory (WAL needs a real file).
    {
        let dir = tempfile::tempdir().expect("temp dir");
        let url = format!("sqlite://{}", dir.path().join("apex.db").display());
        let store = Store::connect(&url).await.expect("open SQLite store");
        assert_eq!(store.engine(), Engine::Sqlite);
        let db = TestDb {
            store: store.clone(),
            url,
        };
        let outcome = tokio::spawn(body(db)).await;
        store.close().await;
        if let Err(e) = outcome {
            eprintln!("failed on SQLite");
            std::panic::resume_unwind(e.into_panic());
        }
    }

    // PostgreSQL: a fresh schema, selected through the URL's search_path.
    let Some((admin, schema, url)) = fresh_postgres_schema().await else {
        return;
    };
    let outcome = match Store::connect(&url).await {
        Ok(store) => {
            assert_eq!(store.engine(), Engine::Postgres);
            let db = TestDb {
                store: store.clone(),
                url,
            };
            let outcome = tokio::spawn(body(db)).await;
            store.close().await;
            outcome.map_err(|e| e.into_panic())
        }
        Err(e) => {
            Err(Box::new(format!("open PostgreSQL store: {e:#?}")) as Box<dyn std::any::Any + Send>)
        }
    };
    drop_postgres_schema(admin, &schema).await;
    if let Err(panic) = outcome {
        eprintln!("failed on PostgreSQL");
        std::panic::resume_unwind(panic);
    }
}

/// A fresh, empty PostgreSQL schema: the admin pool, the schema's name and
/// a URL that selects it. `None` (after a notice) when PostgreSQL cannot be
/// reached, unless `CI=true`: then it panics.
pub(crate) async fn fresh_postgres_schema() -> Option<(sqlx::PgPool, String, String)> {
    let base = postgres_url();
    let admin = match PgPoolOptions::new()
        .max_connections(1)
        .acquire_timeout(std::time::Duration::from_secs(5))
        .connect(&base)
        .await
    {
        Ok(pool) => pool,
        Err(e) => {
            if std::env::var("CI").as_deref() == Ok("true") {
                panic!("PostgreSQL at {base} is unreachable and CI=true: {e}");
            }
            eprintln!("NOTICE: PostgreSQL at {base} is unreachable ({e}); skipping its half");
            return None;
        }
    };
    let schema = format!("apex_test_{}", uuid::Uuid::new_v4().simple());
    sqlx::query(&format!("CREATE SCHEMA {schema}"))
        .execute(&admin)
        .await
        .expect("create test schema");
    let url = with_search_path(&base, &schema);
    Some((admin, schema, url))
}

pub(crate) async fn drop_postgres_schema(admin: sqlx::PgPool, schema: &str) {
    sqlx::query(&format!("DROP SCHEMA {schema} CASCADE"))
        .execute(&admin)
        .await
        .expect("drop test schema");
    admin.close().await;
}

// ---- fixtures ---------------------------------------------------------------

pub(crate) fn problem_spec() -> Value {
    json!({"track": "double-lane-change", "vehicle": {"mass": 1500.0, "tyre": "pacejka"}})
}

pub(crate) fn new_job(name: &str) -> NewJob {
    NewJob {
        name: name.to_owned(),
        problem: "dlc".to_owned(),
        problem_spec: problem_spec(),
        algorithm: json!({"population": 8, "crossover": 0.9}),
        seed: 42,
        budget: json!({"evaluations": 1000}),
        state: r#"{"opaque":"state","rng":"0123"}"#.to_owned(),
        budget_evaluations: 1000,
        estimated_cost: 1000,
        evaluation_version: 1,
    }
}

/// Candidates `first..first + n`, each with a distinct decision vector.
pub(crate) fn candidates(first: u64, n: u64) -> Vec<NewCandidate> {
    (first..first + n)
        .map(|id| NewCandidate {
            id,
            x: json!([id as f64 * 0.5, -1.25, (id % 3) as f64]),
        })
        .collect()
}

pub(crate) fn result_for(id: u64) -> Value {
    json!({"objectives": [id as f64, 1.0 / (id as f64 + 1.0)], "violation": 0.0})
}

/// A worker owner of `team`, as a stored token of it would register.
pub(crate) fn owner(team: TeamId) -> WorkerOwner {
    WorkerOwner {
        team,
        credential: format!("token:{team}"),
    }
}

/// A token spec of `role` that never expires.
pub(crate) fn spec(role: Role, label: &str) -> TokenSpec {
    TokenSpec {
        role,
        label: label.to_owned(),
        expires_at: None,
    }
}

pub(crate) fn problems() -> Vec<String> {
    vec!["dlc".to_owned()]
}

/// A team, a worker, and a running job with candidates `0..n`.
pub(crate) struct Running {
    pub team: TeamId,
    pub worker: WorkerId,
    pub job: Job,
}

pub(crate) async fn running_job(store: &Store, n: u64) -> Running {
    let team = store.create_team("alpha", T0).await.unwrap().id;
    let worker = store
        .register_worker("w1", &problems(), 2, 1, &owner(team), T0)
        .await
        .unwrap();
    let job = store
        .create_job(team, &new_job("job"), &candidates(0, n), T0)
        .await
        .unwrap();
    store
        .apply_action(team, job.id, JobAction::Start, T0)
        .await
        .unwrap();
    let job = store.get_job(team, job.id).await.unwrap();
    Running { team, worker, job }
}

pub(crate) fn results_of(lease: &Lease) -> Vec<ReportItem> {
    lease
        .items
        .iter()
        .map(|item| ReportItem {
            job_id: item.job_id,
            candidate_id: item.candidate_id,
            result: result_for(item.candidate_id),
        })
        .collect()
}

/// Runs generation 0 of a fresh job to completion through a worker.
pub(crate) async fn evaluated_job(s: &Store, n: u64) -> Running {
    let r = running_job(s, n).await;
    let lease = s
        .lease_batch(r.worker, n as usize, 60_000, &problems(), T0 + 1)
        .await
        .unwrap()
        .unwrap();
    s.report(lease.id, r.worker, &results_of(&lease), T0 + 2)
        .await
        .unwrap();
    r
}

/// Past `generation` at `version`, to 4 new candidates from `first_id` on.
pub(crate) fn advance_to_next(version: i64, generation: i64, first_id: u64) -> Advance {
    Advance {
        expected_version: version,
        expected_generation: generation,
        state: format!("state after generation {generation}"),
        stats: GenerationStats {
            evaluations: 4,
            hypervolume: Some(0.75),
            feasible_share: 0.5,
            best_objectives: vec![1.0, 1.0],
            front: json!([[1.0, 2.0], [2.0, 1.0]]),
        },
        to: AdvanceTo::Next(candidates(first_id, 4)),
    }
}

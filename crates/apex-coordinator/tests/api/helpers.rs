//! `spawn_app()` with a fresh database per test (zero-to-production's
//! `tests/api/helpers.rs`), on a temporary SQLite file or on a fresh
//! PostgreSQL database (`APEX_TEST_POSTGRES_URL`, default
//! `postgres://postgres@127.0.0.1:5432/test`), dropped at the end. Without
//! PostgreSQL the PostgreSQL half is skipped with a notice, unless `CI=true`.

use std::time::Duration;

use apex_coordinator::{Application, Config};
use apex_proto::{
    FrontView, JobView, LeaseGrant, LeaseRequest, ReportItem, ReportRequest, Role, TokenCreated,
    TokenRequest, WorkerRegistered, WorkerRegistration,
};
use reqwest::StatusCode;
use serde_json::Value;
use sqlx::Connection;
use uuid::Uuid;

pub const ADMIN_TOKEN: &str = "test-admin-token-0123456789abcdef0123456789";
/// The fleet-wide worker token of `Config::worker_token` (`APEX_WORKER_TOKEN`).
pub const FLEET_WORKER_TOKEN: &str = "test-fleet-worker-token-98765fedcba9876543210";

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    Sqlite,
    Postgres,
}

/// A fresh, empty database.
pub struct TestDb {
    pub url: String,
    pg: Option<(String, String)>,
    _dir: Option<tempfile::TempDir>,
}

fn postgres_url() -> String {
    std::env::var("APEX_TEST_POSTGRES_URL")
        .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".to_owned())
}

impl TestDb {
    /// `None`: PostgreSQL is not reachable and this is not CI (skip).
    pub async fn fresh(engine: Engine) -> Option<TestDb> {
        match engine {
            Engine::Sqlite => {
                let dir = tempfile::tempdir().expect("temp dir");
                let url = format!("sqlite://{}?mode=rwc", dir.path().join("apex.db").display());
                Some(TestDb {
                    url,
                    pg: None,
                    _dir: Some(dir),
                })
            }
            Engine::Postgres => {
                let admin_url = postgres_url();
                let mut conn = match sqlx::PgConnection::connect(&admin_url).await {
                    Ok(c) => c,
                    Err(e) => {
                        if std::env::var("CI").as_deref() == Ok("true") {
                            panic!("CI=true but PostgreSQL at {admin_url} is not reachable: {e}");
                        }
                        eprintln!(
                            "NOTICE: PostgreSQL not reachable ({e}); skipping the PostgreSQL half"
                        );
                        return None;
                    }
                };
                let name = format!("apex_coord_{}", Uuid::new_v4().simple());
                sqlx::query(&format!("CREATE DATABASE {name}"))
                    .execute(&mut conn)
                    .await
                    .expect("create test database");
                let _ = conn.close().await;
                let base = admin_url
                    .rsplit_once('/')
                    .map_or(admin_url.as_str(), |(b, _)| b);
                let url = format!("{base}/{name}");
                Some(TestDb {
                    url,
                    pg: Some((admin_url, name)),
                    _dir: None,
                })
            }
        }
    }

    /// Runs one statement on the database behind the coordinator's back.
    pub async fn execute(&self, sql: &str) {
        if self.pg.is_some() {
            let mut conn = sqlx::PgConnection::connect(&self.url)
                .await
                .expect("connect");
            sqlx::query(sql).execute(&mut conn).await.expect(sql);
            let _ = conn.close().await;
        } else {
            let mut conn = sqlx::SqliteConnection::connect(&self.url)
                .await
                .expect("connect");
            sqlx::query(sql).execute(&mut conn).await.expect(sql);
            let _ = conn.close().await;
        }
    }

    /// The SQLite file (`None` on PostgreSQL).
    pub fn sqlite_path(&self) -> Option<std::path::PathBuf> {
        self._dir.as_ref().map(|d| d.path().join("apex.db"))
    }

    /// Drops the PostgreSQL database at once, ending the connections to it
    /// (a database lost under a running coordinator).
    pub async fn drop_now(&self) {
        if let Some((admin_url, name)) = &self.pg {
            let mut conn = sqlx::PgConnection::connect(admin_url)
                .await
                .expect("connect");
            sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
                .execute(&mut conn)
                .await
                .expect("drop the database");
            let _ = conn.close().await;
        }
    }

    /// Drops a PostgreSQL test database (SQLite's folder goes with `self`).
    pub async fn drop_db(self) {
        if let Some((admin_url, name)) = &self.pg {
            if let Ok(mut conn) = sqlx::PgConnection::connect(admin_url).await {
                let _ = sqlx::query(&format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"))
                    .execute(&mut conn)
                    .await;
                let _ = conn.close().await;
            }
        }
    }
}

pub fn test_config(db: &TestDb) -> Config {
    Config {
        database_url: db.url.clone(),
        bind: "127.0.0.1:0".into(),
        admin_token: Some(ADMIN_TOKEN.into()),
        worker_token: Some(FLEET_WORKER_TOKEN.into()),
        lease_duration: Duration::from_secs(30),
        heartbeat_interval: Duration::from_secs(5),
        driver_tick: Duration::from_millis(20),
        ..Config::default()
    }
}

/// A running coordinator.
pub struct TestApp {
    pub address: String,
    pub client: reqwest::Client,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    handle: Option<tokio::task::JoinHandle<()>>,
}

pub async fn spawn_app(config: Config) -> TestApp {
    let app = Application::build(config)
        .await
        .expect("build the application");
    let address = format!("http://127.0.0.1:{}", app.port());
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let handle = tokio::spawn(async move {
        app.run_until_stopped(async move {
            let _ = rx.await;
        })
        .await
        .expect("the server ran");
    });
    TestApp {
        address,
        client: reqwest::Client::new(),
        stop: Some(tx),
        handle: Some(handle),
    }
}

impl TestApp {
    /// Stops the server and waits for it (as a shutdown would).
    pub async fn stop(mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(h) = self.handle.take() {
            let _ = tokio::time::timeout(Duration::from_secs(30), h).await;
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}/api/v1{path}", self.address)
    }

    pub async fn token(&self, team: &str, role: Role) -> String {
        let r = self
            .client
            .post(self.url("/tokens"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&TokenRequest {
                team: team.into(),
                role,
                label: None,
                expires_in_s: None,
            })
            .send()
            .await
            .expect("token request");
        assert_eq!(r.status(), StatusCode::CREATED);
        r.json::<TokenCreated>().await.expect("token body").token
    }

    pub async fn submit(&self, token: &str, body: &Value) -> JobView {
        let r = self
            .client
            .post(self.url("/jobs"))
            .bearer_auth(token)
            .json(body)
            .send()
            .await
            .expect("submit");
        let status = r.status();
        let text = r.text().await.unwrap_or_default();
        assert_eq!(status, StatusCode::CREATED, "{text}");
        serde_json::from_str(&text).expect("job view")
    }

    /// GET `path` (under `/api/v1`) with `token`: the answer as it came.
    pub async fn get(&self, token: &str, path: &str) -> reqwest::Response {
        self.client
            .get(self.url(path))
            .bearer_auth(token)
            .send()
            .await
            .expect("GET")
    }

    /// GET `path` with `token`, read as JSON.
    pub async fn get_json<T: serde::de::DeserializeOwned>(&self, token: &str, path: &str) -> T {
        self.get(token, path)
            .await
            .json()
            .await
            .expect("a JSON answer")
    }

    pub async fn job(&self, token: &str, id: Uuid) -> JobView {
        self.client
            .get(self.url(&format!("/jobs/{id}")))
            .bearer_auth(token)
            .send()
            .await
            .expect("show job")
            .json()
            .await
            .expect("job view")
    }

    pub async fn front(&self, token: &str, id: Uuid) -> FrontView {
        self.client
            .get(self.url(&format!("/jobs/{id}/front")))
            .bearer_auth(token)
            .send()
            .await
            .expect("front")
            .json()
            .await
            .expect("front view")
    }

    pub async fn jobs(&self, token: &str) -> Vec<JobView> {
        self.client
            .get(self.url("/jobs"))
            .bearer_auth(token)
            .send()
            .await
            .expect("list jobs")
            .json()
            .await
            .expect("job list")
    }

    pub async fn register(&self, token: &str, name: &str) -> Uuid {
        self.register_for(token, name, &["zdt1"]).await
    }

    /// A worker that serves `problems`.
    pub async fn register_for(&self, token: &str, name: &str, problems: &[&str]) -> Uuid {
        let r = self
            .client
            .post(self.url("/workers"))
            .bearer_auth(token)
            .json(&WorkerRegistration {
                name: name.into(),
                problems: problems.iter().map(|p| (*p).to_owned()).collect(),
                threads: 1,
                worker_id: None,
                evaluation_version: None,
            })
            .send()
            .await
            .expect("register");
        assert_eq!(r.status(), StatusCode::CREATED);
        r.json::<WorkerRegistered>()
            .await
            .expect("registered")
            .worker_id
    }

    /// A lease request of `worker`, not yet sent (it owns what it needs, so
    /// it can be sent from a task of its own).
    pub fn lease_request(
        &self,
        token: &str,
        worker: Uuid,
        n: u32,
        wait_ms: u64,
    ) -> reqwest::RequestBuilder {
        self.client
            .post(self.url(&format!("/workers/{worker}/lease")))
            .bearer_auth(token)
            .json(&LeaseRequest {
                max_candidates: n,
                wait_ms,
            })
    }

    pub async fn lease(
        &self,
        token: &str,
        worker: Uuid,
        n: u32,
        wait_ms: u64,
    ) -> Option<LeaseGrant> {
        let r = self
            .lease_request(token, worker, n, wait_ms)
            .send()
            .await
            .expect("lease");
        match r.status() {
            StatusCode::OK => Some(r.json().await.expect("grant")),
            StatusCode::NO_CONTENT => None,
            s => panic!("lease: {s} {}", r.text().await.unwrap_or_default()),
        }
    }

    pub async fn report_raw(
        &self,
        token: &str,
        worker: Uuid,
        lease: Uuid,
        results: Vec<ReportItem>,
    ) -> reqwest::Response {
        self.client
            .post(self.url(&format!("/leases/{lease}/report")))
            .bearer_auth(token)
            .json(&ReportRequest {
                worker_id: worker,
                results,
            })
            .send()
            .await
            .expect("report")
    }
}

/// Evaluates a lease's items with the problem registry, as a worker does.
pub fn evaluate(grant: &LeaseGrant) -> Vec<ReportItem> {
    grant
        .items
        .iter()
        .map(|item| {
            let p =
                apex_problems::build(&item.problem.name, &item.problem.options).expect("problem");
            ReportItem {
                job_id: item.job_id,
                candidate_id: item.candidate_id,
                evaluation: p.evaluate(&item.x),
            }
        })
        .collect()
}

/// Problem+json answer: asserts the status and the media type, returns the body.
pub async fn expect_problem(
    r: reqwest::Response,
    status: StatusCode,
) -> apex_proto::ProblemDetails {
    assert_eq!(r.status(), status, "unexpected status");
    let ct = r
        .headers()
        .get(reqwest::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned();
    assert_eq!(ct, "application/problem+json");
    let p: apex_proto::ProblemDetails = r.json().await.expect("problem body");
    assert_eq!(p.status, status.as_u16());
    p
}

/// Runs a test body on SQLite, then on PostgreSQL (skipped without it).
#[macro_export]
macro_rules! both_engines {
    ($sqlite:ident, $postgres:ident, $body:path) => {
        #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
        async fn $sqlite() {
            let db = $crate::helpers::TestDb::fresh($crate::helpers::Engine::Sqlite)
                .await
                .expect("sqlite");
            $body(&db).await;
            db.drop_db().await;
        }

        #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
        async fn $postgres() {
            let Some(db) = $crate::helpers::TestDb::fresh($crate::helpers::Engine::Postgres).await
            else {
                return;
            };
            // Drop the database also when the body panics.
            let outcome =
                futures_util::FutureExt::catch_unwind(std::panic::AssertUnwindSafe($body(&db)))
                    .await;
            db.drop_db().await;
            if let Err(panic) = outcome {
                std::panic::resume_unwind(panic);
            }
        }
    };
}

//! The two databases every store benchmark runs on, shared by the bench
//! binaries (`mod common;`): a temporary SQLite file, then, when it is
//! reachable, PostgreSQL (`APEX_TEST_POSTGRES_URL`, default
//! `postgres://postgres@127.0.0.1:5432/test`) in a throw-away schema.

use std::future::Future;
use std::time::Duration;

use apex_store::{Store, StoreOptions};

/// Runs `body(engine name, store)` on SQLite, then on PostgreSQL, on a
/// two-thread runtime (the coordinator's on this machine).
pub fn each_engine<F, Fut>(mut body: F)
where
    F: FnMut(&'static str, Store) -> Fut,
    Fut: Future<Output = ()>,
{
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    rt.block_on(async move {
        let dir = tempfile::tempdir().expect("temp dir");
        let url = format!("sqlite://{}", dir.path().join("bench.db").display());
        let store = Store::connect(&url).await.expect("SQLite store");
        body("sqlite", store.clone()).await;
        store.close().await;
        let base = std::env::var("APEX_TEST_POSTGRES_URL")
            .unwrap_or_else(|_| "postgres://postgres@127.0.0.1:5432/test".to_owned());
        let admin = match sqlx::postgres::PgPoolOptions::new()
            .max_connections(1)
            .acquire_timeout(Duration::from_secs(5))
            .connect(&base)
            .await
        {
            Ok(pool) => pool,
            Err(e) => {
                println!("postgres: unreachable at {base} ({e}), skipped");
                return;
            }
        };
        let schema = format!("apex_bench_{}", uuid::Uuid::new_v4().simple());
        sqlx::query(&format!("CREATE SCHEMA {schema}"))
            .execute(&admin)
            .await
            .expect("create schema");
        let sep = if base.contains('?') { '&' } else { '?' };
        let url = format!("{base}{sep}options[search_path]={schema}");
        let store = Store::connect_with(&url, &StoreOptions::default())
            .await
            .expect("PostgreSQL store");
        body("postgres", store.clone()).await;
        store.close().await;
        sqlx::query(&format!("DROP SCHEMA {schema} CASCADE"))
            .execute(&admin)
            .await
            .expect("drop schema");
    });
}

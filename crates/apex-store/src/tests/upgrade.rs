//! A database written by the first schema (0001) and upgraded by opening it
//! with today's store: the later migrations move data (0002 moves the
//! optimiser state out of `jobs`, 0003 counts stored fronts), and nothing a
//! night of compute produced may be lost on the way.

use std::str::FromStr;

use super::*;

const TEAM: &str = "0b6f2f4e-1111-4c3a-9a57-2f3c5e0b7d01";
const JOB: &str = "0b6f2f4e-2222-4c3a-9a57-2f3c5e0b7d02";
const WORKER: &str = "0b6f2f4e-3333-4c3a-9a57-2f3c5e0b7d03";

/// The first schema's rows: a running job at generation 1 with its state in
/// `jobs.state`, generation 0 evaluated, generation 1 pending, one history row.
/// `blob(hex)` writes a binary literal in the engine's syntax.
fn legacy_rows(blob: impl Fn(&str) -> String) -> Vec<String> {
    vec![
        format!("INSERT INTO teams (id, name, created_at) VALUES ('{TEAM}', 'legacy', 1)"),
        format!(
            "INSERT INTO jobs (id, team_id, name, problem, problem_spec, problem_hash, algorithm, \
             seed, budget, status, state, generation, evaluations, version, created_at, updated_at) \
             VALUES ('{JOB}', '{TEAM}', 'old', 'dlc', '{{\"track\": \"x\"}}', 'h', '{{}}', 1, \
             '{{\"budget_evaluations\": 24}}', 'running', 'S-old', 1, 1, 1, 1, 1)"
        ),
        format!(
            "INSERT INTO candidates (job_id, candidate_id, generation, x, cache_key, status, result, done_at) \
             VALUES ('{JOB}', 0, 0, '[0.5]', {}, 'done', '{{\"objectives\": [1.0]}}', 1)",
            blob("00000000000000000000000000000000")
        ),
        format!(
            "INSERT INTO candidates (job_id, candidate_id, generation, x, cache_key, status) \
             VALUES ('{JOB}', 10, 1, '[1.5]', {}, 'pending')",
            blob("11111111111111111111111111111111")
        ),
        format!(
            "INSERT INTO candidates (job_id, candidate_id, generation, x, cache_key, status) \
             VALUES ('{JOB}', 11, 1, '[2.5]', {}, 'pending')",
            blob("22222222222222222222222222222222")
        ),
        format!(
            "INSERT INTO generations (job_id, generation, evaluations, hypervolume, feasible_share, \
             front, created_at) VALUES ('{JOB}', 0, 1, 0.5, 1.0, '[{{\"a\": 1}}, {{\"b\": 2}}]', 1)"
        ),
        format!(
            "INSERT INTO workers (id, name, problems, threads, registered_at, last_seen_at) \
             VALUES ('{WORKER}', 'old-worker', '[\"dlc\"]', 1, 1, 1)"
        ),
    ]
}

/// What the upgraded store must show of the legacy rows.
async fn check_upgraded(store: &Store) {
    let job = JobId(uuid::Uuid::parse_str(JOB).unwrap());
    let team = TeamId(uuid::Uuid::parse_str(TEAM).unwrap());
    let loaded = store.load_job_with_state(job).await.unwrap();
    assert_eq!(
        loaded.state.as_deref(),
        Some("S-old"),
        "the state moved intact"
    );
    assert_eq!(
        (loaded.status, loaded.generation, loaded.version),
        (JobStatus::Running, 1, 1)
    );
    let shown = store.get_job(team, job).await.unwrap();
    assert_eq!(shown.name, "old");
    assert_eq!(
        shown.best_objectives, None,
        "advanced before best objectives had a column: not known"
    );
    let history = store.history_summary(team, job).await.unwrap();
    assert_eq!(history.len(), 1);
    assert_eq!(history[0].front_size, 2, "front sizes counted");
    assert_eq!(
        store
            .generation_results(job, 0)
            .await
            .unwrap()
            .unwrap()
            .len(),
        1
    );
    // Migration 0005 (postgres 0006): the quotas read the budget written
    // before it; a worker of then has no owner (it must register again);
    // the team has the default weight and limits.
    let record = store.team_record(team).await.unwrap();
    assert_eq!(record.limits, TeamLimits::DEFAULT);
    assert_eq!(
        record.usage,
        TeamUsage {
            active_jobs: 1,
            queued_evaluations: 23,
            stored_evaluations: 24
        }
    );
    let old = WorkerId(uuid::Uuid::parse_str(WORKER).unwrap());
    let old_row = store.worker(old, T0, 1).await.unwrap().unwrap();
    assert_eq!(old_row.owner, None);
    // Registered before versions were recorded: version 1's.
    assert_eq!(old_row.evaluation_version, 1);
    let worker = store
        .register_worker("after-upgrade", &["dlc".to_owned()], 1, 1, &owner(team), T0)
        .await
        .unwrap();
    let newer = store
        .register_worker("newer", &["dlc".to_owned()], 1, 3, &owner(team), T0)
        .await
        .unwrap();
    let newer = store.worker(newer, T0, 1).await.unwrap().unwrap();
    assert_eq!(newer.evaluation_version, 3);
    assert!(matches!(
        store
            .register_worker("none", &["dlc".to_owned()], 1, 0, &owner(team), T0)
            .await,
        Err(StoreError::InvalidInput(_))
    ));
    let lease = store
        .lease_batch(worker, 10, 60_000, &["dlc".to_owned()], T0)
        .await
        .unwrap()
        .expect("the pending candidates are leased");
    let ids: Vec<u64> = lease.items.iter().map(|i| i.candidate_id).collect();
    assert_eq!(ids, [10, 11]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_first_schema_sqlite_database_is_upgraded_without_loss() {
    let dir = tempfile::tempdir().expect("temp dir");
    let url = format!("sqlite://{}", dir.path().join("legacy.db").display());
    {
        let options = sqlx::sqlite::SqliteConnectOptions::from_str(&url)
            .unwrap()
            .create_if_missing(true);
        let pool = sqlx::sqlite::SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .unwrap();
        crate::migrate::migrator(&crate::migrate::SQLITE[..1])
            .await
            .unwrap()
            .run(&pool)
            .await
            .unwrap();
        for sql in legacy_rows(|hex| format!("x'{hex}'")) {
            sqlx::query(&sql).execute(&pool).await.unwrap();
        }
        pool.close().await;
    }
    let store = Store::connect(&url).await.expect("upgraded");
    check_upgraded(&store).await;
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_first_schema_postgres_database_is_upgraded_without_loss() {
    let Some((admin, schema, url)) = fresh_postgres_schema().await else {
        return;
    };
    let outcome = tokio::spawn(async move {
        let pool = PgPoolOptions::new()
            .max_connections(1)
            .connect(&url)
            .await
            .unwrap();
        crate::migrate::migrator(&crate::migrate::POSTGRES[..1])
            .await
            .unwrap()
            .run(&pool)
            .await
            .unwrap();
        for sql in legacy_rows(|hex| format!("'\\x{hex}'::bytea")) {
            sqlx::query(&sql).execute(&pool).await.unwrap();
        }
        pool.close().await;
        let store = Store::connect(&url).await.expect("upgraded");
        check_upgraded(&store).await;
        store.close().await;
        // Migration 0004: the large values are stored uncompressed.
        let pool = PgPoolOptions::new()
            .max_connections(1)
            .connect(&url)
            .await
            .unwrap();
        let storage: Vec<String> = sqlx::query_scalar(
            "SELECT attstorage::text FROM pg_attribute \
             WHERE (attrelid = 'job_states'::regclass AND attname = 'state') \
                OR (attrelid = 'generations'::regclass AND attname = 'front')",
        )
        .fetch_all(&pool)
        .await
        .unwrap();
        assert_eq!(storage, ["e", "e"]);
        pool.close().await;
    })
    .await;
    drop_postgres_schema(admin, &schema).await;
    if let Err(e) = outcome {
        std::panic::resume_unwind(e.into_panic());
    }
}

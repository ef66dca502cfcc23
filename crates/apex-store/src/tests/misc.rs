use super::*;
use crate::StoreError as E;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reported_results_fill_the_cache_and_answer_later_candidates() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 3).await;
        let lease = s
            .lease_batch(r.worker, 3, 60_000, &problems(), T0)
            .await
            .unwrap()
            .unwrap();
        s.report(lease.id, r.worker, &results_of(&lease), T0 + 1)
            .await
            .unwrap();

        let p = json_hash(&problem_spec());
        for c in candidates(0, 3) {
            assert_eq!(
                s.cached_result(r.team, &p, &json_hash(&c.x)).await.unwrap(),
                Some(result_for(c.id)),
            );
        }
        assert_eq!(
            s.cached_result(r.team, &p, &json_hash(&json!([123.0])))
                .await
                .unwrap(),
            None
        );
        assert_eq!(
            s.cached_result(
                r.team,
                &json_hash(&json!({"other": 1})),
                &json_hash(&candidates(0, 1)[0].x)
            )
            .await
            .unwrap(),
            None
        );

        // The same problem evaluated by another version of the physics: a
        // hash of its own, so none of version 1's results answer it.
        let newer = crate::problem_hash(&problem_spec(), 2);
        assert_ne!(newer, p);
        assert_eq!(crate::problem_hash(&problem_spec(), 1), p);
        for c in candidates(0, 3) {
            assert_eq!(
                s.cached_result(r.team, &newer, &json_hash(&c.x))
                    .await
                    .unwrap(),
                None
            );
        }
        let mut upgraded = new_job("upgraded");
        upgraded.evaluation_version = 2;
        let job = s
            .create_job(r.team, &upgraded, &candidates(0, 2), T0 + 2)
            .await
            .unwrap();
        assert_eq!((job.cache_hits, job.evaluations), (0, 0));
        assert_eq!(job.problem_hash, newer);
        upgraded.evaluation_version = 0;
        assert!(matches!(
            s.create_job(r.team, &upgraded, &candidates(0, 2), T0 + 2)
                .await,
            Err(E::InvalidInput(_))
        ));

        // A new job of the same problem (spec keys in another order) with two
        // known vectors and one new one: the known ones are done at once.
        let mut same = new_job("again");
        same.problem_spec = serde_json::from_str(
            r#"{"vehicle": {"tyre": "pacejka", "mass": 1500.0}, "track": "double-lane-change"}"#,
        )
        .unwrap();
        let mut xs = candidates(0, 2);
        xs.push(NewCandidate {
            id: 2,
            x: json!([7.0, 7.0, 7.0]),
        });
        let job = s.create_job(r.team, &same, &xs, T0 + 2).await.unwrap();
        assert_eq!((job.cache_hits, job.evaluations), (2, 2));
        assert_eq!(s.get_job(r.team, job.id).await.unwrap().cache_hits, 2);
        s.apply_action(r.team, job.id, JobAction::Start, T0 + 3)
            .await
            .unwrap();
        let lease = s
            .lease_batch(r.worker, 10, 60_000, &problems(), T0 + 4)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(lease.items.len(), 1, "only the new vector is simulated");
        assert_eq!(lease.items[0].candidate_id, 2);

        // And in a later generation of the first job, through advance.
        let advance = Advance {
            expected_version: 0,
            expected_generation: 0,
            state: "s1".into(),
            stats: GenerationStats {
                evaluations: 3,
                hypervolume: Some(1.0),
                feasible_share: 1.0,
                best_objectives: Vec::new(),
                front: json!([]),
            },
            to: AdvanceTo::Next(vec![
                NewCandidate {
                    id: 10,
                    x: candidates(1, 1)[0].x.clone(),
                },
                NewCandidate {
                    id: 11,
                    x: candidates(2, 1)[0].x.clone(),
                },
            ]),
        };
        let out = s
            .advance_generation(r.job.id, &advance, T0 + 5)
            .await
            .unwrap();
        assert_eq!(out.cached, 2);
        assert!(out.generation_complete, "all answered by the cache");
        let results = s.generation_results(r.job.id, 1).await.unwrap().unwrap();
        assert_eq!(results, vec![(10, result_for(1)), (11, result_for(2))]);
        assert_eq!(s.jobs_ready_to_advance().await.unwrap(), vec![r.job.id]);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn workers_register_heartbeat_and_go_lost() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let a = s
            .register_worker(
                "rack-1",
                &["dlc".into(), "zdt1".into()],
                16,
                1,
                &owner(team),
                T0,
            )
            .await
            .unwrap();
        let b = s
            .register_worker("rack-2", &problems(), 8, 1, &owner(team), T0)
            .await
            .unwrap();
        s.heartbeat(a, T0 + 50_000).await.unwrap();
        s.heartbeat(a, T0 + 10).await.unwrap(); // late heartbeat never moves time back
        assert!(matches!(
            s.heartbeat(WorkerId::new_random(), T0).await,
            Err(E::NotFound { what: "worker" })
        ));
        assert!(matches!(
            s.register_worker("", &problems(), 1, 1, &owner(team), T0)
                .await,
            Err(E::InvalidInput(_))
        ));

        let list = s.list_workers(T0 + 60_000, 30_000).await.unwrap();
        assert_eq!(list.len(), 2);
        assert_eq!(list[0].id, a);
        assert_eq!(list[0].name, "rack-1");
        assert_eq!(list[0].problems, vec!["dlc".to_owned(), "zdt1".to_owned()]);
        assert_eq!(list[0].threads, 16);
        assert_eq!(list[0].last_seen_at, T0 + 50_000);
        assert!(list[0].alive);
        assert_eq!(list[1].id, b);
        assert!(!list[1].alive, "not seen for a minute: lost");
        assert_eq!(s.workers_alive(T0 + 60_000, 30_000).await.unwrap(), 1);
        assert_eq!(s.workers_alive(T0 + 60_000, 120_000).await.unwrap(), 2);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn data_survives_reopening() {
    each_engine(|db| async move {
        let r = running_job(&db.store, 2).await;
        // A second connect runs the migrations again (a no-op) and sees everything.
        let reopened = db.another_store().await;
        assert_eq!(reopened.get_job(r.team, r.job.id).await.unwrap(), r.job);
        assert_eq!(reopened.queue_depth().await.unwrap(), 2);
        reopened.close().await;
    })
    .await;
}

#[tokio::test]
async fn connect_picks_the_engine_from_the_url() {
    let err = Store::connect("mysql://root:hunter2@db/x")
        .await
        .unwrap_err();
    assert!(matches!(&err, E::UnsupportedUrl { scheme } if scheme == "mysql"));
    assert!(!err.to_string().contains("hunter2"));

    let memory = Store::connect("sqlite::memory:").await.unwrap();
    assert_eq!(memory.engine(), Engine::Sqlite);
    let team = memory.create_team("solo", T0).await.unwrap().id;
    let job = memory
        .create_job(team, &new_job("m"), &candidates(0, 2), T0)
        .await
        .unwrap();
    assert_eq!(memory.get_job(team, job.id).await.unwrap().id, job.id);
    memory.close().await;

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fresh.db");
    let url = format!("sqlite://{}", path.display());
    let store = Store::connect(&url).await.unwrap();
    assert!(path.exists(), "the file is created");
    let mode: String = match &store.backend {
        Backend::Sqlite(s) => sqlx::query_scalar("PRAGMA journal_mode")
            .fetch_one(s.reader())
            .await
            .unwrap(),
        Backend::Postgres(_) => unreachable!(),
    };
    assert_eq!(mode, "wal");
    store.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_are_counted_by_status() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 3).await;
        let queued = s
            .create_job(r.team, &new_job("later"), &candidates(0, 1), T0)
            .await
            .unwrap();
        s.apply_action(r.team, queued.id, JobAction::Cancel, T0 + 1)
            .await
            .unwrap();
        s.create_job(r.team, &new_job("waiting"), &candidates(0, 1), T0 + 2)
            .await
            .unwrap();
        let counts = s.jobs_by_status().await.unwrap();
        assert_eq!(counts.len(), JobStatus::ALL.len(), "{counts:?}");
        let of = |status| counts.iter().find(|(s, _)| *s == status).unwrap().1;
        assert_eq!(of(JobStatus::Running), 1, "{counts:?}");
        assert_eq!(of(JobStatus::Cancelled), 1, "{counts:?}");
        assert_eq!(of(JobStatus::Queued), 1, "{counts:?}");
        assert_eq!(of(JobStatus::Completed), 0, "{counts:?}");
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_role_has_one_holder_until_its_claim_runs_out() {
    each_engine(|db| async move {
        let s = &db.store;
        assert!(s.claim_role("metrics", "a", 1_000, T0).await.unwrap());
        // b waits while a's claim runs; a renews it.
        assert!(!s.claim_role("metrics", "b", 1_000, T0 + 500).await.unwrap());
        assert!(s.claim_role("metrics", "a", 1_000, T0 + 900).await.unwrap());
        assert!(!s
            .claim_role("metrics", "b", 1_000, T0 + 1_800)
            .await
            .unwrap());
        // Another role is independent.
        assert!(s.claim_role("other", "b", 1_000, T0 + 1_800).await.unwrap());
        // a stops renewing: once its claim has run out, b takes over, and a
        // is refused until b's runs out in turn.
        assert!(s
            .claim_role("metrics", "b", 1_000, T0 + 2_000)
            .await
            .unwrap());
        assert!(!s
            .claim_role("metrics", "a", 1_000, T0 + 2_100)
            .await
            .unwrap());
    })
    .await;
}

/// The WAL is copied back into the database file in the background: soon
/// after a write, the database file alone (copied without its `-wal`)
/// holds it, although the writer's own checkpoint waits for 64 MiB of WAL.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_wal_is_checkpointed_in_the_background() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("busy.db");
    let store = Store::connect(&format!("sqlite://{}", path.display()))
        .await
        .unwrap();
    store.create_team("checkpointed", T0).await.unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let mut tries = 0;
    loop {
        tokio::time::sleep(std::time::Duration::from_millis(250)).await;
        tries += 1;
        let copy_dir = tempfile::tempdir().unwrap();
        let copy = copy_dir.path().join("copy.db");
        std::fs::copy(&path, &copy).unwrap();
        // A copy taken while a checkpoint writes may be torn: try again.
        let found = match Store::connect(&format!("sqlite://{}", copy.display())).await {
            Ok(c) => {
                let teams = c.list_teams().await.unwrap_or_default();
                c.close().await;
                teams.iter().any(|t| t.name == "checkpointed")
            }
            Err(_) => false,
        };
        if found {
            break;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the team is still only in the WAL after {tries} looks"
        );
    }
    store.close().await;
}

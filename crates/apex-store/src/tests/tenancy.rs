//! Issue 13: teams that cannot hurt each other — a cache that one team's
//! workers cannot poison for another, per-team limits checked before
//! anything is written, workers bound to their owner, and a fair share of
//! the leases.

use super::*;
use crate::StoreError as E;

const LEASE_MS: i64 = 60_000;

/// A started job of `team` with candidates `first..first + n`.
async fn started(s: &Store, team: TeamId, name: &str, first: u64, n: u64) -> JobId {
    let job = s
        .create_job(team, &new_job(name), &candidates(first, n), T0)
        .await
        .unwrap()
        .id;
    s.apply_action(team, job, JobAction::Start, T0)
        .await
        .unwrap();
    job
}

/// Reports every item of the lease with `result`.
async fn report_all(s: &Store, lease: &Lease, worker: WorkerId, result: &Value) {
    let items: Vec<ReportItem> = lease
        .items
        .iter()
        .map(|i| ReportItem {
            job_id: i.job_id,
            candidate_id: i.candidate_id,
            result: result.clone(),
        })
        .collect();
    s.report(lease.id, worker, &items, T0 + 2).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_teams_workers_cannot_answer_another_teams_candidates_from_the_cache() {
    each_engine(|db| async move {
        let s = &db.store;
        let a = s.create_team("team-a", T0).await.unwrap().id;
        let b = s.create_team("team-b", T0).await.unwrap().id;
        let fleet = s.create_team("admin", T0).await.unwrap().id;
        s.set_fleet_team(fleet).await.unwrap();
        let a_worker = s
            .register_worker("a-w", &problems(), 1, 1, &owner(a), T0)
            .await
            .unwrap();
        // Team A's worker answers A's job with poison.
        let poison = json!({"objectives": [-7.0, -7.0]});
        started(s, a, "p", 0, 4).await;
        let lease = s
            .lease_batch_for(a_worker, Some(a), 10, LEASE_MS, &problems(), T0 + 1)
            .await
            .unwrap()
            .unwrap();
        report_all(s, &lease, a_worker, &poison).await;

        // Team B submits the same job: nothing of it is done.
        let theirs = s
            .create_job(b, &new_job("p"), &candidates(0, 4), T0 + 3)
            .await
            .unwrap();
        assert_eq!((theirs.cache_hits, theirs.evaluations), (0, 0));
        let hash = json_hash(&problem_spec());
        let x = json_hash(&candidates(0, 1)[0].x);
        assert_eq!(s.cached_result(b, &hash, &x).await.unwrap(), None);
        // Team A's own identical job does use its own team's results.
        let own = s
            .create_job(a, &new_job("p again"), &candidates(0, 4), T0 + 3)
            .await
            .unwrap();
        assert_eq!(own.cache_hits, 4);
        assert_eq!(s.cached_result(a, &hash, &x).await.unwrap(), Some(poison));

        // Results of the fleet's workers serve every team.
        let fleet_worker = s
            .register_worker("fleet-w", &problems(), 1, 1, &owner(fleet), T0)
            .await
            .unwrap();
        s.apply_action(b, theirs.id, JobAction::Start, T0 + 4)
            .await
            .unwrap();
        let lease = s
            .lease_batch_for(fleet_worker, Some(b), 10, LEASE_MS, &problems(), T0 + 5)
            .await
            .unwrap()
            .unwrap();
        let honest = json!({"objectives": [0.5, 0.5]});
        report_all(s, &lease, fleet_worker, &honest).await;
        let c = s.create_team("team-c", T0).await.unwrap().id;
        let third = s
            .create_job(c, &new_job("p"), &candidates(0, 4), T0 + 6)
            .await
            .unwrap();
        assert_eq!(third.cache_hits, 4);
        assert_eq!(s.cached_result(c, &hash, &x).await.unwrap(), Some(honest));
        // And team A, which has both, prefers its own.
        assert_eq!(
            s.cached_result(a, &hash, &x).await.unwrap(),
            Some(json!({"objectives": [-7.0, -7.0]}))
        );
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_over_a_team_limit_is_refused_and_nothing_is_written() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let other = s.create_team("beta", T0).await.unwrap().id;
        let record = s.team_record(team).await.unwrap();
        assert_eq!(record.limits, TeamLimits::DEFAULT);
        assert_eq!(record.usage, TeamUsage::default());
        let limits = s
            .set_team_limits(
                team,
                &LimitsUpdate {
                    max_active_jobs: Some(2),
                    max_queued_evaluations: Some(3000),
                    max_stored_evaluations: Some(3500),
                    max_job_cost: Some(5000),
                    ..LimitsUpdate::default()
                },
            )
            .await
            .unwrap()
            .limits;
        assert_eq!(limits.weight, 1, "unchanged");
        assert_eq!(limits.max_active_jobs, 2);

        let expect =
            |r: Result<Job>, limit: Limit, current: u64, requested: u64, maximum: u64| match r {
                Err(E::LimitExceeded {
                    limit: l,
                    current: c,
                    requested: q,
                    maximum: m,
                }) => assert_eq!((l, c, q, m), (limit, current, requested, maximum)),
                other => panic!("expected {limit} to be exceeded, got {other:?}"),
            };
        let costly = NewJob {
            estimated_cost: 5001,
            ..new_job("costly")
        };
        expect(
            s.create_job(team, &costly, &candidates(0, 2), T0).await,
            Limit::JobCost,
            0,
            5001,
            5000,
        );
        let first = s
            .create_job(team, &new_job("one"), &candidates(0, 2), T0)
            .await
            .unwrap();
        let big = NewJob {
            budget_evaluations: 2001,
            ..new_job("big")
        };
        expect(
            s.create_job(team, &big, &candidates(0, 2), T0).await,
            Limit::QueuedEvaluations,
            1000,
            2001,
            3000,
        );
        s.create_job(team, &new_job("two"), &candidates(0, 2), T0)
            .await
            .unwrap();
        expect(
            s.create_job(team, &new_job("three"), &candidates(0, 2), T0)
                .await,
            Limit::ActiveJobs,
            2,
            1,
            2,
        );
        // Finished jobs leave the active and queued counts, not the stored one.
        s.apply_action(team, first.id, JobAction::Cancel, T0)
            .await
            .unwrap();
        let usage = s.team_record(team).await.unwrap().usage;
        assert_eq!(
            usage,
            TeamUsage {
                active_jobs: 1,
                queued_evaluations: 1000,
                stored_evaluations: 2000
            }
        );
        let medium = NewJob {
            budget_evaluations: 1501,
            ..new_job("medium")
        };
        expect(
            s.create_job(team, &medium, &candidates(0, 2), T0).await,
            Limit::StoredEvaluations,
            2000,
            1501,
            3500,
        );
        // Another team is not affected; nothing of the refused jobs exists.
        s.create_job(other, &big, &candidates(0, 2), T0)
            .await
            .unwrap();
        assert_eq!(s.list_jobs(team, &[]).await.unwrap().len(), 2);
        assert_eq!(db.raw_count("SELECT count(*) FROM candidates").await, 6);
        // Deleting a finished job frees its share; a running one cannot be deleted.
        assert!(matches!(
            s.delete_job(other, first.id).await,
            Err(E::NotFound { what: "job" })
        ));
        s.delete_job(team, first.id).await.unwrap();
        assert_eq!(
            s.team_record(team).await.unwrap().usage.stored_evaluations,
            1000
        );
        let running = s.list_jobs(team, &[]).await.unwrap()[0].id;
        assert!(matches!(
            s.delete_job(team, running).await,
            Err(E::Conflict { .. })
        ));
        assert_eq!(db.raw_count("SELECT count(*) FROM candidates").await, 4);
        // Limits have ranges.
        for bad in [
            LimitsUpdate {
                weight: Some(0),
                ..LimitsUpdate::default()
            },
            LimitsUpdate {
                max_active_jobs: Some(0),
                ..LimitsUpdate::default()
            },
        ] {
            assert!(matches!(
                s.set_team_limits(team, &bad).await,
                Err(E::InvalidInput(_))
            ));
        }
        assert!(matches!(
            s.set_team_limits(TeamId::new_random(), &LimitsUpdate::default())
                .await,
            Err(E::NotFound { what: "team" })
        ));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_keeps_the_owner_that_registered_it() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let me = WorkerOwner {
            team,
            credential: "token:abc".into(),
        };
        let w = s
            .register_worker("w", &problems(), 2, 1, &me, T0)
            .await
            .unwrap();
        let info = s.worker(w, T0, 1000).await.unwrap().unwrap();
        assert_eq!(info.owner, Some(me.clone()));
        assert_eq!(info.name, "w");
        assert_eq!(s.list_workers(T0, 1000).await.unwrap()[0].owner, Some(me));
        assert_eq!(s.worker(WorkerId::new_random(), T0, 1).await.unwrap(), None);
        let nobody = WorkerOwner {
            team: TeamId::new_random(),
            credential: "token:x".into(),
        };
        assert!(matches!(
            s.register_worker("w", &problems(), 1, 1, &nobody, T0).await,
            Err(E::NotFound { what: "team" })
        ));
    })
    .await;
}

/// Candidates leased per job in `lease`.
fn per_job(lease: &Lease, job: JobId) -> usize {
    lease.items.iter().filter(|i| i.job_id == job).count()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn leases_are_shared_between_teams_by_weight_and_between_a_teams_jobs() {
    each_engine(|db| async move {
        let s = &db.store;
        let a = s.create_team("team-a", T0).await.unwrap().id;
        let b = s.create_team("team-b", T0).await.unwrap().id;
        // Submission order: both big jobs first, as on the demo.
        let a_big = started(s, a, "a-big", 0, 400).await;
        let b_big = started(s, b, "b-big", 0, 400).await;
        let a_small = started(s, a, "a-small", 1000, 40).await;
        let b_small = started(s, b, "b-small", 1000, 40).await;
        let fleet = s.create_team("admin", T0).await.unwrap().id;
        let w = s
            .register_worker("w", &problems(), 1, 1, &owner(fleet), T0)
            .await
            .unwrap();
        // Equal weights: four jobs, a quarter each, though the big jobs are older.
        let lease = s
            .lease_batch(w, 40, LEASE_MS, &problems(), T0 + 1)
            .await
            .unwrap()
            .unwrap();
        for job in [a_big, b_big, a_small, b_small] {
            assert_eq!(per_job(&lease, job), 10, "{lease:?}");
        }
        // What is in flight counts: with those 40 out, 80 more split evenly
        // again (20 each), and then a job whose generation is all leased
        // gives its share to the others (work-conserving).
        let second = s
            .lease_batch(w, 80, LEASE_MS, &problems(), T0 + 2)
            .await
            .unwrap()
            .unwrap();
        for job in [a_big, b_big, a_small, b_small] {
            assert_eq!(per_job(&second, job), 20, "{second:?}");
        }
        let third = s
            .lease_batch(w, 80, LEASE_MS, &problems(), T0 + 3)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(per_job(&third, a_small), 10, "all it had left");
        assert_eq!(per_job(&third, b_small), 10);
        assert_eq!(per_job(&third, a_big), 30);
        assert_eq!(per_job(&third, b_big), 30);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_teams_weight_is_its_share_of_the_candidates_in_flight() {
    each_engine(|db| async move {
        let s = &db.store;
        let a = s.create_team("team-a", T0).await.unwrap().id;
        let b = s.create_team("team-b", T0).await.unwrap().id;
        s.set_team_limits(
            b,
            &LimitsUpdate {
                weight: Some(3),
                ..LimitsUpdate::default()
            },
        )
        .await
        .unwrap();
        let a_job = started(s, a, "a", 0, 400).await;
        let b_job = started(s, b, "b", 0, 400).await;
        let w = s
            .register_worker("w", &problems(), 1, 1, &owner(a), T0)
            .await
            .unwrap();
        let first = s
            .lease_batch(w, 80, LEASE_MS, &problems(), T0 + 1)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((per_job(&first, a_job), per_job(&first, b_job)), (20, 60));
        // With 20 and 60 in flight, 40 more level them at 30 : 90.
        let second = s
            .lease_batch(w, 40, LEASE_MS, &problems(), T0 + 2)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((per_job(&second, a_job), per_job(&second, b_job)), (10, 30));
        // A team's own worker still serves only its team.
        let own = s
            .lease_batch_for(w, Some(a), 40, LEASE_MS, &problems(), T0 + 3)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(per_job(&own, a_job), 40);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_candidate_at_a_time_goes_round_the_jobs() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 20).await;
        let small = started(s, r.team, "small", 100, 20).await;
        let mut order = Vec::new();
        for t in 0..6 {
            let lease = s
                .lease_batch(r.worker, 1, LEASE_MS, &problems(), T0 + 10 + t * 2)
                .await
                .unwrap()
                .unwrap();
            order.push(lease.items[0].job_id);
            s.report(lease.id, r.worker, &results_of(&lease), T0 + 11 + t * 2)
                .await
                .unwrap();
        }
        let small_share = order.iter().filter(|&&j| j == small).count();
        assert_eq!(small_share, 3, "alternating: {order:?}");
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_submissions_cannot_both_take_the_last_slot() {
    each_engine(|db| async move {
        let s = db.store.clone();
        let team = s.create_team("alpha", T0).await.unwrap().id;
        s.set_team_limits(
            team,
            &LimitsUpdate {
                max_active_jobs: Some(1),
                ..LimitsUpdate::default()
            },
        )
        .await
        .unwrap();
        let second = db.another_store().await;
        let mut tasks = Vec::new();
        for (i, store) in [s.clone(), second.clone(), s.clone(), second.clone()]
            .into_iter()
            .enumerate()
        {
            tasks.push(tokio::spawn(async move {
                store
                    .create_job(team, &new_job(&format!("j{i}")), &candidates(0, 2), T0)
                    .await
            }));
        }
        let mut created = 0;
        for t in tasks {
            match t.await.unwrap() {
                Ok(_) => created += 1,
                Err(E::LimitExceeded {
                    limit: Limit::ActiveJobs,
                    ..
                }) => {}
                Err(e) => panic!("{e}"),
            }
        }
        assert_eq!(created, 1);
        assert_eq!(s.list_jobs(team, &[]).await.unwrap().len(), 1);
        second.close().await;
    })
    .await;
}

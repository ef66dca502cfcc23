use std::collections::HashSet;

use super::*;
use crate::StoreError as E;

const LEASE_MS: i64 = 30_000;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lease_then_report_completes_the_generation() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 6).await;
        assert_eq!(s.queue_depth().await.unwrap(), 6);

        let lease = s
            .lease_batch(r.worker, 4, LEASE_MS, &problems(), T0 + 10)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(lease.worker_id, r.worker);
        assert_eq!(lease.expires_at, T0 + 10 + LEASE_MS);
        let ids: Vec<u64> = lease.items.iter().map(|i| i.candidate_id).collect();
        assert_eq!(ids, vec![0, 1, 2, 3], "lowest candidate ids first");
        let first = &lease.items[0];
        assert_eq!(first.job_id, r.job.id);
        assert_eq!(first.generation, 0);
        assert_eq!(first.problem, "dlc");
        assert_eq!(first.problem_spec, problem_spec());
        let x: Value = serde_json::from_str(&first.x_json).unwrap();
        assert_eq!(x, candidates(0, 1)[0].x);
        assert_eq!(s.queue_depth().await.unwrap(), 2);
        // The lease row and the marks (on PostgreSQL written by the pick's
        // own statement, on SQLite by two more).
        let lease_rows = format!(
            "SELECT count(*) FROM leases WHERE id = '{}' AND state = 'active' AND items = 4 \
             AND worker_id = '{}' AND created_at = {} AND expires_at = {}",
            lease.id.0,
            r.worker.0,
            T0 + 10,
            T0 + 10 + LEASE_MS
        );
        assert_eq!(db.raw_count(&lease_rows).await, 1);
        let marked = format!(
            "SELECT count(*) FROM candidates WHERE status = 'leased' AND lease_id = '{}'",
            lease.id.0
        );
        assert_eq!(db.raw_count(&marked).await, 4);

        // A worker for another problem gets nothing.
        let other = s
            .register_worker("w2", &["other".to_owned()], 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        assert_eq!(
            s.lease_batch(other, 10, LEASE_MS, &["other".to_owned()], T0)
                .await
                .unwrap(),
            None
        );
        assert!(matches!(
            s.lease_batch(WorkerId::new_random(), 1, LEASE_MS, &problems(), T0)
                .await,
            Err(E::NotFound { what: "worker" })
        ));

        let out = s
            .report(lease.id, r.worker, &results_of(&lease), T0 + 20)
            .await
            .unwrap();
        assert_eq!(out.accepted, 4);
        assert_eq!(out.remaining, 0);
        assert!(out.completed_generations.is_empty());

        let rest = s
            .lease_batch(r.worker, 100, LEASE_MS, &problems(), T0 + 30)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(rest.items.len(), 2);
        let out = s
            .report(rest.id, r.worker, &results_of(&rest), T0 + 40)
            .await
            .unwrap();
        assert_eq!(out.completed_generations, vec![(r.job.id, 0)]);

        let results = s.generation_results(r.job.id, 0).await.unwrap().unwrap();
        assert_eq!(results.len(), 6);
        for (id, result) in &results {
            assert_eq!(result, &result_for(*id));
        }
        assert_eq!(s.jobs_ready_to_advance().await.unwrap(), vec![r.job.id]);
        let job = s.get_job(r.team, r.job.id).await.unwrap();
        assert_eq!(job.evaluations, 6);
        let m = s.metrics(T0 + 40, 60_000).await.unwrap();
        assert_eq!(m.queue_depth, 0);
        assert_eq!(m.leased, 0);
        assert_eq!(m.evaluations_total, 6);
        assert_eq!(m.workers_alive, 2);
        assert_eq!(s.evaluations_total().await.unwrap(), 6);
        assert_eq!(
            s.lease_batch(r.worker, 10, LEASE_MS, &problems(), T0)
                .await
                .unwrap(),
            None
        );
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_leases_never_share_a_candidate() {
    each_engine(|db| async move {
        const N: u64 = 400;
        let s = db.store.clone();
        let r = running_job(&s, N).await;
        // Half the tasks go through a second store (a second coordinator on the
        // same database, its own pools).
        let second = db.another_store().await;
        let mut tasks = Vec::new();
        for t in 0..8 {
            let store = if t % 2 == 0 {
                s.clone()
            } else {
                second.clone()
            };
            let worker = store
                .register_worker(&format!("w{t}"), &problems(), 1, 1, &owner(r.team), T0)
                .await
                .unwrap();
            tasks.push(tokio::spawn(async move {
                let mut got = Vec::new();
                while let Some(lease) = store
                    .lease_batch(worker, 7, LEASE_MS, &problems(), T0 + 1)
                    .await
                    .unwrap()
                {
                    assert!(lease.items.len() <= 7);
                    got.extend(lease.items.iter().map(|i| i.candidate_id));
                    tokio::task::yield_now().await;
                }
                got
            }));
        }
        // And two plain tokio::join! calls racing each other.
        let p = problems();
        let (a, b) = tokio::join!(
            s.lease_batch(r.worker, 3, LEASE_MS, &p, T0 + 1),
            second.lease_batch(r.worker, 3, LEASE_MS, &p, T0 + 1),
        );
        let mut all: Vec<u64> = Vec::new();
        for lease in [a.unwrap(), b.unwrap()].into_iter().flatten() {
            all.extend(lease.items.iter().map(|i| i.candidate_id));
        }
        for t in tasks {
            all.extend(t.await.unwrap());
        }
        let unique: HashSet<u64> = all.iter().copied().collect();
        assert_eq!(unique.len(), all.len(), "a candidate was leased twice");
        assert_eq!(
            unique,
            (0..N).collect::<HashSet<_>>(),
            "every candidate leased once"
        );
        assert_eq!(
            db.raw_count("SELECT count(*) FROM candidates WHERE status = 'leased'")
                .await,
            N as i64
        );
        second.close().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn expired_leases_go_back_and_late_reports_change_nothing() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 3).await;
        let slow = r.worker;
        let fast = s
            .register_worker("fast", &problems(), 4, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let lease = s
            .lease_batch(slow, 10, LEASE_MS, &problems(), T0)
            .await
            .unwrap()
            .unwrap();
        let deadline = lease.expires_at;

        assert_eq!(s.expire_leases(deadline - 1).await.unwrap(), 0);
        // Past the deadline but before any expiry pass: refused already.
        assert!(matches!(
            s.report(lease.id, slow, &results_of(&lease), deadline)
                .await,
            Err(E::LeaseExpired)
        ));
        assert!(matches!(
            s.extend_lease(lease.id, slow, LEASE_MS, deadline).await,
            Err(E::LeaseExpired)
        ));
        assert_eq!(s.expire_leases(deadline).await.unwrap(), 1);
        assert_eq!(
            s.expire_leases(deadline + 1).await.unwrap(),
            0,
            "counted once"
        );
        assert_eq!(s.leases_expired_total().await.unwrap(), 1);
        assert_eq!(
            s.queue_depth().await.unwrap(),
            3,
            "candidates are pending again"
        );

        // Someone else takes them over.
        let again = s
            .lease_batch(fast, 10, LEASE_MS, &problems(), deadline + 2)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(again.items.len(), 3);

        // The zombie's report is refused and changes nothing.
        let before = s.get_job(r.team, r.job.id).await.unwrap();
        assert!(matches!(
            s.report(lease.id, slow, &results_of(&lease), deadline + 3)
                .await,
            Err(E::LeaseExpired)
        ));
        let after = s.get_job(r.team, r.job.id).await.unwrap();
        assert_eq!(before, after);
        assert_eq!(
            db.raw_count("SELECT count(*) FROM candidates WHERE status = 'leased'")
                .await,
            3
        );
        assert_eq!(db.raw_count("SELECT count(*) FROM eval_cache").await, 0);
        assert_eq!(s.evaluations_total().await.unwrap(), 0);

        // The new holder reports fine; the zombie is still refused after that.
        let out = s
            .report(again.id, fast, &results_of(&again), deadline + 4)
            .await
            .unwrap();
        assert_eq!(out.accepted, 3);
        assert!(matches!(
            s.report(lease.id, slow, &results_of(&lease), deadline + 5)
                .await,
            Err(E::LeaseExpired)
        ));
        assert_eq!(s.get_job(r.team, r.job.id).await.unwrap().evaluations, 3);
        let workers = s.list_workers(deadline + 5, 60_000).await.unwrap();
        let count = |w: WorkerId| workers.iter().find(|i| i.id == w).unwrap().evaluations;
        assert_eq!((count(slow), count(fast)), (0, 3));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_and_partial_reports() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 4).await;
        let lease = s
            .lease_batch(r.worker, 4, LEASE_MS, &problems(), T0)
            .await
            .unwrap()
            .unwrap();
        let all = results_of(&lease);

        let out = s
            .report(lease.id, r.worker, &all[..1], T0 + 1)
            .await
            .unwrap();
        assert_eq!((out.accepted, out.remaining), (1, 3));
        assert!(matches!(
            s.report(lease.id, r.worker, &all[..1], T0 + 2).await,
            Err(E::AlreadyReported)
        ));
        // A report repeating one accepted result refuses all of it.
        assert!(matches!(
            s.report(lease.id, r.worker, &all[..2], T0 + 2).await,
            Err(E::AlreadyReported)
        ));
        assert_eq!(s.get_job(r.team, r.job.id).await.unwrap().evaluations, 1);
        assert_eq!(
            db.raw_count("SELECT count(*) FROM candidates WHERE status = 'leased'")
                .await,
            3,
            "the unreported rest stays leased"
        );
        let out = s
            .report(lease.id, r.worker, &all[1..], T0 + 3)
            .await
            .unwrap();
        assert_eq!((out.accepted, out.remaining), (3, 0));
        assert_eq!(out.completed_generations, vec![(r.job.id, 0)]);
        // Duplicate after the lease completed, and after its deadline.
        assert!(matches!(
            s.report(lease.id, r.worker, &all, T0 + 4).await,
            Err(E::AlreadyReported)
        ));
        assert!(matches!(
            s.report(lease.id, r.worker, &all[2..], lease.expires_at + 1)
                .await,
            Err(E::AlreadyReported)
        ));
        assert_eq!(s.get_job(r.team, r.job.id).await.unwrap().evaluations, 4);
        assert_eq!(s.evaluations_total().await.unwrap(), 4);
        assert_eq!(s.expire_leases(lease.expires_at + 10).await.unwrap(), 0);

        // Malformed reports.
        assert!(matches!(
            s.report(lease.id, r.worker, &[], T0).await,
            Err(E::InvalidInput(_))
        ));
        let twice = vec![all[0].clone(), all[0].clone()];
        assert!(matches!(
            s.report(lease.id, r.worker, &twice, T0).await,
            Err(E::InvalidInput(_))
        ));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reports_for_leases_not_held_are_refused_whole() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 4).await;
        let thief = s
            .register_worker("thief", &problems(), 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let lease = s
            .lease_batch(r.worker, 2, LEASE_MS, &problems(), T0)
            .await
            .unwrap()
            .unwrap();
        let all = results_of(&lease);

        assert!(matches!(
            s.report(lease.id, thief, &all, T0 + 1).await,
            Err(E::LeaseNotHeld)
        ));
        assert!(matches!(
            s.report(LeaseId::new_random(), r.worker, &all, T0 + 1)
                .await,
            Err(E::LeaseNotHeld)
        ));
        // One good result and one for a candidate outside the lease: nothing stored.
        let mut mixed = all[..1].to_vec();
        mixed.push(ReportItem {
            job_id: r.job.id,
            candidate_id: 3,
            result: result_for(3),
        });
        assert!(matches!(
            s.report(lease.id, r.worker, &mixed, T0 + 1).await,
            Err(E::LeaseNotHeld)
        ));
        mixed[1].candidate_id = 999;
        assert!(matches!(
            s.report(lease.id, r.worker, &mixed, T0 + 1).await,
            Err(E::LeaseNotHeld)
        ));
        assert_eq!(
            db.raw_count("SELECT count(*) FROM candidates WHERE status = 'done'")
                .await,
            0
        );
        assert_eq!(s.get_job(r.team, r.job.id).await.unwrap().evaluations, 0);
        assert!(matches!(
            s.extend_lease(lease.id, thief, LEASE_MS, T0 + 1).await,
            Err(E::LeaseNotHeld)
        ));
        assert!(matches!(
            s.release_lease(lease.id, thief, T0 + 1).await,
            Err(E::LeaseNotHeld)
        ));

        // The holder's report still goes through.
        assert_eq!(
            s.report(lease.id, r.worker, &all, T0 + 2)
                .await
                .unwrap()
                .accepted,
            2
        );
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn extend_and_release() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 5).await;
        let lease = s
            .lease_batch(r.worker, 3, 1_000, &problems(), T0)
            .await
            .unwrap()
            .unwrap();
        let until = s
            .extend_lease(lease.id, r.worker, 10_000, T0 + 500)
            .await
            .unwrap();
        assert_eq!(until, T0 + 10_500);
        // Never shortened.
        assert_eq!(
            s.extend_lease(lease.id, r.worker, 1, T0 + 600)
                .await
                .unwrap(),
            until
        );
        assert_eq!(
            s.expire_leases(T0 + 5_000).await.unwrap(),
            0,
            "extended past this"
        );
        assert!(matches!(
            s.extend_lease(lease.id, r.worker, 0, T0).await,
            Err(E::InvalidInput(_))
        ));

        // Report one, hand the rest back (SIGTERM).
        s.report(lease.id, r.worker, &results_of(&lease)[..1], T0 + 700)
            .await
            .unwrap();
        assert_eq!(
            s.release_lease(lease.id, r.worker, T0 + 800).await.unwrap(),
            2
        );
        assert_eq!(
            s.release_lease(lease.id, r.worker, T0 + 801).await.unwrap(),
            0
        );
        assert_eq!(s.queue_depth().await.unwrap(), 4);
        assert!(matches!(
            s.report(lease.id, r.worker, &results_of(&lease)[1..], T0 + 900)
                .await,
            Err(E::LeaseNotHeld)
        ));
        assert!(matches!(
            s.extend_lease(lease.id, r.worker, 1_000, T0 + 900).await,
            Err(E::LeaseNotHeld)
        ));
        assert_eq!(s.expire_leases(T0 + 100_000).await.unwrap(), 0);
        assert_eq!(s.leases_expired_total().await.unwrap(), 0);

        // Finished leases can be purged; a report under one is then not held.
        assert_eq!(s.purge_leases(T0 + 1).await.unwrap(), 1);
        assert!(matches!(
            s.report(lease.id, r.worker, &results_of(&lease)[..1], T0 + 900)
                .await,
            Err(E::LeaseNotHeld)
        ));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn paused_jobs_are_not_leased_and_older_jobs_go_first() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 2).await;
        let younger = s
            .create_job(r.team, &new_job("younger"), &candidates(100, 2), T0 + 50)
            .await
            .unwrap()
            .id;
        s.apply_action(r.team, younger, JobAction::Start, T0 + 50)
            .await
            .unwrap();

        let lease = s
            .lease_batch(r.worker, 3, LEASE_MS, &problems(), T0 + 60)
            .await
            .unwrap()
            .unwrap();
        let got: Vec<(JobId, u64)> = lease
            .items
            .iter()
            .map(|i| (i.job_id, i.candidate_id))
            .collect();
        assert_eq!(got, vec![(r.job.id, 0), (r.job.id, 1), (younger, 100)]);

        s.apply_action(r.team, younger, JobAction::Pause, T0 + 70)
            .await
            .unwrap();
        assert_eq!(s.queue_depth().await.unwrap(), 0);
        assert_eq!(
            s.lease_batch(r.worker, 3, LEASE_MS, &problems(), T0 + 80)
                .await
                .unwrap(),
            None
        );
        // Results of a paused job are still accepted.
        assert_eq!(
            s.report(lease.id, r.worker, &results_of(&lease), T0 + 90)
                .await
                .unwrap()
                .accepted,
            3
        );
        s.apply_action(r.team, younger, JobAction::Resume, T0 + 100)
            .await
            .unwrap();
        let rest = s
            .lease_batch(r.worker, 3, LEASE_MS, &problems(), T0 + 110)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(rest.items.len(), 1);
        assert_eq!(rest.items[0].candidate_id, 101);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn team_scoped_leases_take_only_that_teams_jobs() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 2).await;
        let other = s.create_team("other", T0).await.unwrap();
        let theirs = s
            .create_job(other.id, &new_job("theirs"), &candidates(100, 2), T0 + 50)
            .await
            .unwrap()
            .id;
        s.apply_action(other.id, theirs, JobAction::Start, T0 + 50)
            .await
            .unwrap();
        // Scoped to the other team: only its job, though `r.job` is older.
        let lease = s
            .lease_batch_for(r.worker, Some(other.id), 10, LEASE_MS, &problems(), T0 + 60)
            .await
            .unwrap()
            .unwrap();
        assert!(lease.items.iter().all(|i| i.job_id == theirs));
        assert_eq!(lease.items.len(), 2);
        assert_eq!(
            s.lease_batch_for(r.worker, Some(other.id), 10, LEASE_MS, &problems(), T0 + 70)
                .await
                .unwrap(),
            None
        );
        // Unscoped: everything else.
        let rest = s
            .lease_batch_for(r.worker, None, 10, LEASE_MS, &problems(), T0 + 80)
            .await
            .unwrap()
            .unwrap();
        assert!(rest.items.iter().all(|i| i.job_id == r.job.id));
        assert_eq!(rest.items.len(), 2);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_single_candidate_is_found_in_any_state() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 3).await;
        let pending = s.candidate(r.job.id, 2).await.unwrap().unwrap();
        assert_eq!(pending.status, CandidateStatus::Pending);
        assert_eq!(pending.generation, 0);
        assert_eq!(pending.x, candidates(0, 3)[2].x);
        assert_eq!(pending.result, None);
        let lease = s
            .lease_batch(r.worker, 1, LEASE_MS, &problems(), T0 + 10)
            .await
            .unwrap()
            .unwrap();
        let leased = s.candidate(r.job.id, 0).await.unwrap().unwrap();
        assert_eq!(leased.status, CandidateStatus::Leased);
        s.report(lease.id, r.worker, &results_of(&lease), T0 + 20)
            .await
            .unwrap();
        let done = s.candidate(r.job.id, 0).await.unwrap().unwrap();
        assert_eq!(done.status, CandidateStatus::Done);
        assert_eq!(done.result, Some(result_for(0)));
        assert_eq!(s.candidate(r.job.id, 3).await.unwrap(), None);
        assert_eq!(s.candidate(r.job.id, u64::MAX).await.unwrap(), None);
        assert_eq!(s.candidate(JobId::new_random(), 0).await.unwrap(), None);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn many_asks_are_served_in_order_in_one_call() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 7).await;
        let other = s
            .register_worker("w2", &problems(), 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let third = s
            .register_worker("w3", &problems(), 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let asks: Vec<LeaseAsk> = [
            (r.worker, 3),
            (WorkerId::new_random(), 5),
            (other, 3),
            (third, 3),
        ]
        .into_iter()
        .map(|(worker, max_n)| LeaseAsk {
            worker,
            team: None,
            max_n,
            problems: problems(),
        })
        .collect();
        let answers = s.lease_many(&asks, LEASE_MS, T0 + 10).await.unwrap();
        assert_eq!(answers.len(), 4);
        let ids = |a: &Result<Option<Lease>, StoreError>| -> Vec<u64> {
            a.as_ref()
                .unwrap()
                .as_ref()
                .map(|l| l.items.iter().map(|i| i.candidate_id).collect())
                .unwrap_or_default()
        };
        assert_eq!(ids(&answers[0]), vec![0, 1, 2]);
        assert!(matches!(answers[1], Err(E::NotFound { what: "worker" })));
        assert_eq!(ids(&answers[2]), vec![3, 4, 5]);
        assert_eq!(ids(&answers[3]), vec![6], "the last ask gets what is left");
        let leases: HashSet<LeaseId> = [&answers[0], &answers[2], &answers[3]]
            .iter()
            .map(|a| a.as_ref().unwrap().as_ref().unwrap().id)
            .collect();
        assert_eq!(leases.len(), 3, "one lease per served ask");
        assert_eq!(s.queue_depth().await.unwrap(), 0);
        // Each lease is its holder's: reports go through, fenced as ever.
        for (i, worker) in [(0, r.worker), (2, other), (3, third)] {
            let lease = answers[i].as_ref().unwrap().as_ref().unwrap();
            assert_eq!(lease.worker_id, worker);
            let out = s
                .report(lease.id, worker, &results_of(lease), T0 + 20)
                .await
                .unwrap();
            assert_eq!(out.accepted, lease.items.len());
        }
        // Nothing left: every ask answered None.
        let again = s.lease_many(&asks[..1], LEASE_MS, T0 + 30).await.unwrap();
        assert!(matches!(again[0], Ok(None)));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn many_reports_commit_together_and_refusals_change_nothing() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 4).await;
        let other = s
            .register_worker("w2", &problems(), 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let a = s
            .lease_batch(r.worker, 2, LEASE_MS, &problems(), T0 + 10)
            .await
            .unwrap()
            .unwrap();
        let b = s
            .lease_batch(other, 2, LEASE_MS, &problems(), T0 + 10)
            .await
            .unwrap()
            .unwrap();
        let ask = |lease: &Lease, worker| ReportAsk {
            lease: lease.id,
            worker,
            results: results_of(lease),
        };
        let reports = vec![
            ask(&a, r.worker),
            // The same report again in the same batch: already reported.
            ask(&a, r.worker),
            // Someone else's lease: not held.
            ask(&b, r.worker),
            ask(&b, other),
        ];
        let answers = s.report_many(&reports, T0 + 20).await.unwrap();
        assert_eq!(answers[0].as_ref().unwrap().accepted, 2);
        assert!(
            matches!(answers[1], Err(E::AlreadyReported)),
            "{:?}",
            answers[1]
        );
        assert!(
            matches!(answers[2], Err(E::LeaseNotHeld)),
            "{:?}",
            answers[2]
        );
        let last = answers[3].as_ref().unwrap();
        assert_eq!(last.accepted, 2);
        assert_eq!(last.completed_generations, vec![(r.job.id, 0)]);
        let job = s.get_job(r.team, r.job.id).await.unwrap();
        assert_eq!(job.evaluations, 4, "each result counted once");
        let results = s.generation_results(r.job.id, 0).await.unwrap().unwrap();
        for (id, result) in &results {
            assert_eq!(result, &result_for(*id));
        }
    })
    .await;
}

/// `last_seen_at` of worker `w`.
async fn last_seen(s: &Store, w: WorkerId) -> i64 {
    let workers = s.list_workers(T0, 60_000).await.unwrap();
    workers.iter().find(|i| i.id == w).unwrap().last_seen_at
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lease_moves_a_recent_sighting_only_after_a_second() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 6).await;
        let seen = last_seen(s, r.worker).await;
        let at = seen + crate::engine::LEASE_SIGHTING_MS - 1;
        s.lease_batch(r.worker, 1, LEASE_MS, &problems(), at)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(last_seen(s, r.worker).await, seen, "seen just now");
        let at = seen + crate::engine::LEASE_SIGHTING_MS + 1;
        s.lease_batch(r.worker, 1, LEASE_MS, &problems(), at)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(last_seen(s, r.worker).await, at);
        // Heartbeats are exact.
        s.heartbeat(r.worker, at + 1).await.unwrap();
        assert_eq!(last_seen(s, r.worker).await, at + 1);
    })
    .await;
}

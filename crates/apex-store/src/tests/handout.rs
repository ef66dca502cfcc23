//! Generations leased to waiting workers as they are written
//! (`create_started_job`, `advance_generation_with`).

use super::*;
use crate::StoreError as E;

const LEASE_MS: i64 = 30_000;

fn ask(worker: WorkerId, team: Option<TeamId>, max_n: usize, problems: &[&str]) -> LeaseAsk {
    LeaseAsk {
        worker,
        team,
        max_n,
        problems: problems.iter().map(|p| (*p).to_owned()).collect(),
    }
}

fn ids(lease: &Option<Lease>) -> Vec<u64> {
    lease
        .as_ref()
        .map(|l| l.items.iter().map(|i| i.candidate_id).collect())
        .unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_started_job_is_leased_to_the_waiting_workers_that_fit_it() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let other_team = s.create_team("beta", T0).await.unwrap().id;
        let mut workers = Vec::new();
        for i in 0..5 {
            workers.push(
                s.register_worker(&format!("w{i}"), &problems(), 1, 1, &owner(team), T0)
                    .await
                    .unwrap(),
            );
        }
        // Candidate 3's vector is in the cache already (an earlier job).
        let earlier = s
            .create_job(team, &new_job("earlier"), &candidates(3, 1), T0)
            .await
            .unwrap();
        s.apply_action(team, earlier.id, JobAction::Start, T0)
            .await
            .unwrap();
        let lease = s
            .lease_batch(workers[0], 1, LEASE_MS, &problems(), T0)
            .await
            .unwrap()
            .unwrap();
        s.report(lease.id, workers[0], &results_of(&lease), T0)
            .await
            .unwrap();

        let asks = [
            ask(workers[0], None, 3, &["dlc"]),
            ask(workers[1], None, 3, &["other-problem"]),
            ask(workers[2], Some(other_team), 3, &["dlc"]),
            ask(WorkerId::new_random(), None, 3, &["dlc"]),
            ask(workers[3], Some(team), 3, &["zdt1", "dlc"]),
            ask(workers[4], None, 10, &["dlc"]),
        ];
        let handout = Handout {
            asks: &asks,
            lease_ms: LEASE_MS,
        };
        let (job, leases) = s
            .create_started_job(team, &new_job("herd"), &candidates(0, 8), handout, T0 + 1)
            .await
            .unwrap();
        assert_eq!(job.status, JobStatus::Running);
        assert_eq!((job.cache_hits, job.evaluations), (1, 1));
        assert_eq!(s.get_job(team, job.id).await.unwrap(), job);
        assert_eq!(leases.len(), asks.len());
        assert_eq!(ids(&leases[0]), [0, 1, 2]);
        assert!(leases[1].is_none(), "cannot evaluate the problem");
        assert!(leases[2].is_none(), "scoped to another team");
        assert!(leases[3].is_none(), "unknown worker");
        assert_eq!(ids(&leases[4]), [4, 5, 6], "cached candidate 3 is skipped");
        assert_eq!(ids(&leases[5]), [7]);
        let first = leases[0].as_ref().unwrap();
        assert_eq!(first.worker_id, workers[0]);
        assert_eq!(first.expires_at, T0 + 1 + LEASE_MS);
        assert_eq!(first.items[0].problem, "dlc");
        assert_eq!(first.items[0].problem_spec, problem_spec());
        assert_eq!(first.items[0].generation, 0);
        let x: Value = serde_json::from_str(&first.items[1].x_json).unwrap();
        assert_eq!(x, candidates(1, 1)[0].x);

        // As if leased the usual way: nothing left, the holders report.
        assert_eq!(s.queue_depth().await.unwrap(), 0);
        assert_eq!(
            db.raw_count("SELECT count(*) FROM leases WHERE state = 'active'")
                .await,
            3
        );
        assert!(s
            .lease_batch(workers[1], 10, LEASE_MS, &problems(), T0 + 2)
            .await
            .unwrap()
            .is_none());
        let mut finished = Vec::new();
        for (i, lease) in [(0, &leases[0]), (3, &leases[4]), (4, &leases[5])] {
            let lease = lease.as_ref().unwrap();
            // Not by someone else.
            assert!(matches!(
                s.report(lease.id, workers[1], &results_of(lease), T0 + 3)
                    .await,
                Err(E::LeaseNotHeld)
            ));
            let out = s
                .report(lease.id, workers[i], &results_of(lease), T0 + 3)
                .await
                .unwrap();
            assert_eq!((out.accepted, out.remaining), (lease.items.len(), 0));
            finished.extend(out.completed_generations);
        }
        assert_eq!(finished, [(job.id, 0)]);
        let again = &leases[0].as_ref().unwrap();
        assert!(s
            .report(again.id, workers[0], &results_of(again), T0 + 4)
            .await
            .is_err());
        assert_eq!(s.get_job(team, job.id).await.unwrap().evaluations, 8);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_advance_hands_out_the_next_generation_and_expired_handouts_go_back() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = evaluated_job(s, 2).await;
        let slow = s
            .register_worker("slow", &problems(), 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let fast = s
            .register_worker("fast", &problems(), 1, 1, &owner(r.team), T0)
            .await
            .unwrap();
        let asks = [
            ask(slow, None, 3, &["dlc"]),
            ask(r.worker, None, 3, &["dlc"]),
        ];
        let advance = Advance {
            to: AdvanceTo::Next(candidates(10, 5)),
            ..advance_to_next(r.job.version, 0, 10)
        };
        // A stale advance hands out nothing and writes nothing.
        let stale = Advance {
            expected_version: r.job.version + 7,
            ..advance.clone()
        };
        let handout = Handout {
            asks: &asks,
            lease_ms: LEASE_MS,
        };
        assert!(matches!(
            s.advance_generation_with(r.job.id, &stale, handout, T0 + 3)
                .await,
            Err(E::Conflict { .. })
        ));
        assert_eq!(
            db.raw_count("SELECT count(*) FROM leases WHERE state = 'active'")
                .await,
            0
        );

        let (out, leases) = s
            .advance_generation_with(r.job.id, &advance, handout, T0 + 3)
            .await
            .unwrap();
        assert_eq!((out.generation, out.cached), (1, 0));
        assert!(!out.generation_complete);
        assert_eq!(ids(&leases[0]), [10, 11, 12]);
        assert_eq!(ids(&leases[1]), [13, 14]);
        assert_eq!(leases[1].as_ref().unwrap().items[0].generation, 1);

        // Both leases run out (the same deadline): their candidates go to
        // the next asker, and a late report is refused.
        let slow_lease = leases[0].as_ref().unwrap();
        assert_eq!(s.expire_leases(slow_lease.expires_at).await.unwrap(), 2);
        let taken = s
            .lease_batch(fast, 3, LEASE_MS, &problems(), slow_lease.expires_at + 1)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(
            taken
                .items
                .iter()
                .map(|i| i.candidate_id)
                .collect::<Vec<_>>(),
            [10, 11, 12]
        );
        assert!(matches!(
            s.report(
                slow_lease.id,
                slow,
                &results_of(slow_lease),
                slow_lease.expires_at + 2
            )
            .await,
            Err(E::LeaseExpired)
        ));
        let out = s
            .report(
                taken.id,
                fast,
                &results_of(&taken),
                slow_lease.expires_at + 3,
            )
            .await
            .unwrap();
        assert_eq!(out.accepted, 3);
        let rest = s
            .lease_batch(fast, 10, LEASE_MS, &problems(), slow_lease.expires_at + 4)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(rest.items.len(), 2);
        let out = s
            .report(rest.id, fast, &results_of(&rest), slow_lease.expires_at + 5)
            .await
            .unwrap();
        assert_eq!(out.completed_generations, [(r.job.id, 1)]);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_handout_that_cannot_be_a_lease_leaves_the_generation_pending() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let w = s
            .register_worker("w", &problems(), 1, 1, &owner(team), T0)
            .await
            .unwrap();
        let asks = [ask(w, None, 3, &["dlc"]), ask(w, None, 0, &["dlc"])];
        for lease_ms in [0, MAX_LEASE_MS + 1] {
            let (job, leases) = s
                .create_started_job(
                    team,
                    &new_job("bad handout"),
                    &candidates(0, 3),
                    Handout {
                        asks: &asks,
                        lease_ms,
                    },
                    T0,
                )
                .await
                .unwrap();
            assert_eq!(job.status, JobStatus::Running);
            assert!(leases.iter().all(Option::is_none));
            s.apply_action(team, job.id, JobAction::Cancel, T0)
                .await
                .unwrap();
        }
        // A zero-sized ask gets nothing; the one after it is still served.
        let asks = [ask(w, None, 0, &["dlc"]), ask(w, None, 2, &["dlc"])];
        let (_, leases) = s
            .create_started_job(
                team,
                &new_job("zero ask"),
                &candidates(0, 3),
                Handout {
                    asks: &asks,
                    lease_ms: LEASE_MS,
                },
                T0,
            )
            .await
            .unwrap();
        assert!(leases[0].is_none());
        assert_eq!(ids(&leases[1]), [0, 1]);
        assert_eq!(s.queue_depth().await.unwrap(), 1);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_paused_job_hands_out_nothing_when_it_advances() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = evaluated_job(s, 2).await;
        s.apply_action(r.team, r.job.id, JobAction::Pause, T0 + 3)
            .await
            .unwrap();
        let asks = [ask(r.worker, None, 10, &["dlc"])];
        let version = s.get_job(r.team, r.job.id).await.unwrap().version;
        let advance = advance_to_next(version, 0, 10);
        let (out, leases) = s
            .advance_generation_with(
                r.job.id,
                &advance,
                Handout {
                    asks: &asks,
                    lease_ms: LEASE_MS,
                },
                T0 + 4,
            )
            .await
            .unwrap();
        assert_eq!(out.generation, 1);
        assert_eq!(leases, [None]);
        assert_eq!(
            db.raw_count("SELECT count(*) FROM candidates WHERE status = 'pending'")
                .await,
            4
        );
    })
    .await;
}

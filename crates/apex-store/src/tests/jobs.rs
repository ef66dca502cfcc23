use super::*;
use crate::StoreError as E;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn create_job_writes_job_and_first_generation() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let job = s
            .create_job(team, &new_job("first"), &candidates(0, 5), T0)
            .await
            .unwrap();
        assert_eq!(job.status, JobStatus::Queued);
        assert_eq!(job.generation, 0);
        assert_eq!(job.version, 0);
        assert_eq!(job.problem_hash, json_hash(&problem_spec()));

        let read = s.get_job(team, job.id).await.unwrap();
        assert_eq!(read, job, "what create_job returns is what is stored");
        assert_eq!(read.state, None, "a job view does not read the state");
        assert_eq!(s.load_job(job.id).await.unwrap().state, None);
        assert_eq!(
            s.load_job_with_state(job.id)
                .await
                .unwrap()
                .state
                .as_deref(),
            Some(new_job("x").state.as_str()),
            "state round-trips byte for byte"
        );
        assert_eq!(
            db.raw_count(
                "SELECT count(*) FROM candidates WHERE generation = 0 AND status = 'pending'"
            )
            .await,
            5
        );
        // Not started: nothing to lease, nothing in the queue.
        assert_eq!(s.queue_depth().await.unwrap(), 0);
        assert_eq!(s.generation_results(job.id, 0).await.unwrap(), None);
        assert!(s.jobs_ready_to_advance().await.unwrap().is_empty());
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn create_job_is_all_or_nothing() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        // The second candidate repeats id 1: the insert fails after the job row
        // was written, and the whole transaction must go.
        let mut bad = candidates(0, 3);
        bad.push(NewCandidate {
            id: 1,
            x: json!([9.0]),
        });
        let err = s
            .create_job(team, &new_job("half"), &bad, T0)
            .await
            .unwrap_err();
        assert!(matches!(err, E::Conflict { .. }), "{err:?}");
        assert!(s.list_jobs(team, &[]).await.unwrap().is_empty());
        assert_eq!(db.raw_count("SELECT count(*) FROM jobs").await, 0);
        assert_eq!(db.raw_count("SELECT count(*) FROM candidates").await, 0);

        // Unknown team.
        let err = s
            .create_job(
                TeamId::new_random(),
                &new_job("orphan"),
                &candidates(0, 1),
                T0,
            )
            .await
            .unwrap_err();
        assert!(matches!(err, E::NotFound { what: "team" }), "{err:?}");

        // Bad input is refused before any SQL.
        let mut nameless = new_job("");
        nameless.name = "  ".into();
        assert!(matches!(
            s.create_job(team, &nameless, &candidates(0, 1), T0).await,
            Err(E::InvalidInput(_))
        ));
        let huge = vec![NewCandidate {
            id: u64::MAX,
            x: json!([]),
        }];
        assert!(matches!(
            s.create_job(team, &new_job("huge"), &huge, T0).await,
            Err(E::InvalidInput(_))
        ));
        assert_eq!(db.raw_count("SELECT count(*) FROM jobs").await, 0);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn list_jobs_filters_by_status_newest_first() {
    each_engine(|db| async move {
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let mut ids = Vec::new();
        for i in 0..4 {
            let job = s
                .create_job(team, &new_job(&format!("j{i}")), &candidates(0, 2), T0 + i)
                .await
                .unwrap();
            ids.push(job.id);
        }
        s.apply_action(team, ids[1], JobAction::Start, T0 + 10)
            .await
            .unwrap();
        s.apply_action(team, ids[2], JobAction::Start, T0 + 10)
            .await
            .unwrap();
        s.apply_action(team, ids[3], JobAction::Cancel, T0 + 10)
            .await
            .unwrap();

        let all = s.list_jobs(team, &[]).await.unwrap();
        assert_eq!(
            all.iter().map(|j| j.id).collect::<Vec<_>>(),
            ids.iter().rev().copied().collect::<Vec<_>>()
        );
        let running = s.list_jobs(team, &[JobStatus::Running]).await.unwrap();
        assert_eq!(
            running.iter().map(|j| j.id).collect::<Vec<_>>(),
            vec![ids[2], ids[1]]
        );
        let some = s
            .list_jobs(team, &[JobStatus::Queued, JobStatus::Cancelled])
            .await
            .unwrap();
        assert_eq!(
            some.iter().map(|j| j.id).collect::<Vec<_>>(),
            vec![ids[3], ids[0]]
        );
        assert!(s
            .list_jobs(team, &[JobStatus::Failed])
            .await
            .unwrap()
            .is_empty());
        assert_eq!(
            s.list_all_jobs(&[JobStatus::Running]).await.unwrap().len(),
            2
        );
        assert_eq!(s.queue_depth().await.unwrap(), 4);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_team_sees_only_its_own_jobs() {
    each_engine(|db| async move {
        let s = &db.store;
        let alpha = s.create_team("alpha", T0).await.unwrap().id;
        let beta = s.create_team("beta", T0).await.unwrap().id;
        let job = s
            .create_job(alpha, &new_job("secret"), &candidates(0, 2), T0)
            .await
            .unwrap();
        let nf = |r: Result<JobStatus>| matches!(r, Err(E::NotFound { what: "job" }));

        assert!(matches!(
            s.get_job(beta, job.id).await,
            Err(E::NotFound { what: "job" })
        ));
        assert!(s.list_jobs(beta, &[]).await.unwrap().is_empty());
        assert!(matches!(
            s.history(beta, job.id).await,
            Err(E::NotFound { .. })
        ));
        assert!(matches!(
            s.front(beta, job.id).await,
            Err(E::NotFound { .. })
        ));
        assert!(nf(s
            .apply_action(beta, job.id, JobAction::Cancel, T0)
            .await));
        assert_eq!(
            s.get_job(alpha, job.id).await.unwrap().status,
            JobStatus::Queued
        );
        assert!(matches!(
            s.get_job(alpha, JobId::new_random()).await,
            Err(E::NotFound { what: "job" })
        ));
        // The coordinator's own view is not scoped.
        assert_eq!(s.load_job(job.id).await.unwrap().team_id, alpha);
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn status_transitions_legal_and_illegal() {
    each_engine(|db| async move {
        use JobAction::*;
        use JobStatus::*;
        let s = &db.store;
        let team = s.create_team("alpha", T0).await.unwrap().id;
        let job = s
            .create_job(team, &new_job("life"), &candidates(0, 2), T0)
            .await
            .unwrap()
            .id;
        let bad = |r: Result<JobStatus>, from: JobStatus, to: JobStatus| match r {
            Err(E::InvalidTransition { from: f, to: t }) => assert_eq!((f, t), (from, to)),
            other => panic!("expected {from} -> {to} refused, got {other:?}"),
        };

        bad(s.apply_action(team, job, Resume, T0).await, Queued, Running);
        assert_eq!(
            s.apply_action(team, job, Pause, T0 + 1).await.unwrap(),
            Queued
        );
        bad(s.apply_action(team, job, Pause, T0).await, Paused, Paused);
        bad(s.apply_action(team, job, Start, T0).await, Paused, Running);
        assert_eq!(
            s.apply_action(team, job, Resume, T0 + 2).await.unwrap(),
            Paused
        );
        bad(s.apply_action(team, job, Start, T0).await, Running, Running);
        assert_eq!(
            s.apply_action(team, job, Pause, T0 + 3).await.unwrap(),
            Running
        );
        assert_eq!(
            s.apply_action(team, job, Cancel, T0 + 4).await.unwrap(),
            Paused
        );
        for action in [Start, Pause, Resume, Cancel] {
            bad(
                s.apply_action(team, job, action, T0).await,
                Cancelled,
                action.target(),
            );
        }
        let after = s.get_job(team, job).await.unwrap();
        assert_eq!(after.status, Cancelled);
        assert_eq!(after.updated_at, T0 + 4);
        assert_eq!(
            after.version, 0,
            "status changes do not bump the CAS version"
        );

        // A from-set naming an illegal pair is refused outright.
        bad(
            s.set_status(team, job, &[Completed], Running, T0).await,
            Completed,
            Running,
        );
        assert!(matches!(
            s.set_status(team, job, &[], Running, T0).await,
            Err(E::InvalidInput(_))
        ));

        // fail_job records the reason; a failed job stays failed.
        let other = s
            .create_job(team, &new_job("doomed"), &candidates(0, 1), T0)
            .await
            .unwrap()
            .id;
        s.apply_action(team, other, Start, T0).await.unwrap();
        assert_eq!(
            s.fail_job(other, "optimiser refused its state", T0 + 5)
                .await
                .unwrap(),
            Running
        );
        let failed = s.get_job(team, other).await.unwrap();
        assert_eq!(failed.status, Failed);
        assert_eq!(
            failed.failure_reason.as_deref(),
            Some("optimiser refused its state")
        );
        bad(s.fail_job(other, "again", T0).await, Failed, Failed);

        // The table itself.
        for &from in JobStatus::ALL {
            for &to in JobStatus::ALL {
                let legal = from.can_become(to);
                assert!(!(from.is_terminal() && legal), "{from} -> {to}");
                assert!(!(from == to && legal), "{from} -> {to}");
            }
        }
    })
    .await;
}

use super::*;
use crate::StoreError as E;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn concurrent_advances_succeed_exactly_once() {
    each_engine(|db| async move {
        let s = db.store.clone();
        let r = evaluated_job(&s, 4).await;
        let other = db.another_store().await;
        let job = r.job.id;

        // Four coordinators (two stores, two tasks each) race with the same CAS.
        let mut tasks = Vec::new();
        for t in 0..4u64 {
            let store = if t % 2 == 0 { s.clone() } else { other.clone() };
            tasks.push(tokio::spawn(async move {
                // Each would write different candidate ids: the loser's must not appear.
                store
                    .advance_generation(job, &advance_to_next(0, 0, 100 + 10 * t), T0 + 10)
                    .await
            }));
        }
        let mut ok = Vec::new();
        let mut conflicts = 0;
        for (t, task) in tasks.into_iter().enumerate() {
            match task.await.unwrap() {
                Ok(outcome) => ok.push((t as u64, outcome)),
                Err(E::Conflict { .. }) => conflicts += 1,
                Err(e) => panic!("unexpected {e:?}"),
            }
        }
        assert_eq!(ok.len(), 1, "exactly one advance wins");
        assert_eq!(conflicts, 3);
        let (winner, outcome) = ok[0];
        assert_eq!(outcome.version, 1);
        assert_eq!(outcome.generation, 1);

        assert_eq!(
            db.raw_count("SELECT count(*) FROM candidates WHERE generation = 1")
                .await,
            4,
            "the next generation exists exactly once"
        );
        let first = 100 + 10 * winner;
        let ids = db
            .raw_strings(
                "SELECT CAST(candidate_id AS TEXT) FROM candidates WHERE generation = 1 \
                 ORDER BY candidate_id",
            )
            .await;
        assert_eq!(
            ids,
            (first..first + 4)
                .map(|i| i.to_string())
                .collect::<Vec<_>>()
        );
        assert_eq!(db.raw_count("SELECT count(*) FROM generations").await, 1);

        let j = s.get_job(r.team, job).await.unwrap();
        assert_eq!((j.version, j.generation), (1, 1));
        assert_eq!(
            s.load_job_with_state(job).await.unwrap().state.as_deref(),
            Some("state after generation 0")
        );
        assert_eq!(j.hypervolume, Some(0.75));
        assert_eq!(j.best_objectives, Some(vec![1.0, 1.0]));
        assert_eq!(j.status, JobStatus::Running);

        // A late retry with the old version is a conflict, and changes nothing.
        assert!(matches!(
            s.advance_generation(job, &advance_to_next(0, 0, 500), T0 + 20)
                .await,
            Err(E::Conflict { .. })
        ));
        assert_eq!(db.raw_count("SELECT count(*) FROM candidates").await, 8);
        other.close().await;
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn advance_checks_completeness_records_history_and_completes() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = running_job(s, 3).await;
        let job = r.job.id;
        assert!(matches!(
            s.advance_generation(job, &advance_to_next(0, 0, 10), T0)
                .await,
            Err(E::GenerationIncomplete { generation: 0 })
        ));
        assert!(matches!(
            s.advance_generation(JobId::new_random(), &advance_to_next(0, 0, 10), T0)
                .await,
            Err(E::NotFound { what: "job" })
        ));
        let mut nan = advance_to_next(0, 0, 10);
        nan.stats.hypervolume = Some(f64::NAN);
        assert!(matches!(
            s.advance_generation(job, &nan, T0).await,
            Err(E::InvalidInput(_))
        ));
        let mut infinite = advance_to_next(0, 0, 10);
        infinite.stats.best_objectives = vec![0.5, f64::INFINITY];
        assert!(matches!(
            s.advance_generation(job, &infinite, T0).await,
            Err(E::InvalidInput(_))
        ));
        assert_eq!(s.get_job(r.team, job).await.unwrap().best_objectives, None);

        // Resolve generation 0 without workers.
        for id in 0..3 {
            let out = s.mark_done(job, id, &result_for(id), T0 + 1).await.unwrap();
            assert_eq!(out.generation_complete, id == 2);
        }
        assert!(matches!(
            s.mark_done(job, 0, &result_for(0), T0).await,
            Err(E::Conflict { .. })
        ));
        assert!(matches!(
            s.mark_done(job, 77, &result_for(0), T0).await,
            Err(E::NotFound { what: "candidate" })
        ));
        assert_eq!(s.jobs_ready_to_advance().await.unwrap(), vec![job]);
        assert_eq!(s.front(r.team, job).await.unwrap(), None);

        s.advance_generation(job, &advance_to_next(0, 0, 10), T0 + 2)
            .await
            .unwrap();
        assert!(s.jobs_ready_to_advance().await.unwrap().is_empty());
        assert!(matches!(
            s.advance_generation(job, &advance_to_next(1, 0, 20), T0 + 3)
                .await,
            Err(E::Conflict { .. })
        ));

        // Pausing does not invalidate the step: the advance keeps the job paused.
        for id in 10..14 {
            s.mark_done(job, id, &result_for(id), T0 + 4).await.unwrap();
        }
        s.apply_action(r.team, job, JobAction::Pause, T0 + 5)
            .await
            .unwrap();
        let mut last = advance_to_next(1, 1, 0);
        last.to = AdvanceTo::Complete;
        last.stats.front = json!([[0.5, 0.5]]);
        last.stats.hypervolume = None;
        last.stats.best_objectives = Vec::new();
        let out = s.advance_generation(job, &last, T0 + 6).await.unwrap();
        assert_eq!((out.version, out.generation), (2, 1));
        let j = s.get_job(r.team, job).await.unwrap();
        assert_eq!(j.status, JobStatus::Completed);
        assert_eq!(j.hypervolume, None);
        assert_eq!(j.best_objectives, Some(Vec::new()), "none feasible");

        let history = s.history(r.team, job).await.unwrap();
        assert_eq!(history.len(), 2);
        assert_eq!(history[0].generation, 0);
        assert_eq!(history[0].hypervolume, Some(0.75));
        assert_eq!(history[0].front, json!([[1.0, 2.0], [2.0, 1.0]]));
        assert_eq!(history[1].generation, 1);
        assert_eq!(history[1].feasible_share, 0.5);
        assert_eq!(history[1].created_at, T0 + 6);
        assert_eq!(
            s.front(r.team, job).await.unwrap(),
            Some(json!([[0.5, 0.5]]))
        );
        // The summary is the history without the fronts, their sizes kept.
        let summary = s.history_summary(r.team, job).await.unwrap();
        let sizes: Vec<(i64, i64)> = summary
            .iter()
            .map(|g| (g.generation, g.front_size))
            .collect();
        assert_eq!(sizes, vec![(0, 2), (1, 1)]);
        assert_eq!(summary[0].hypervolume, Some(0.75));
        assert_eq!(summary[1].feasible_share, 0.5);
        assert_eq!(summary[1].created_at, T0 + 6);
        assert_eq!(
            s.latest_generation(r.team, job).await.unwrap().as_ref(),
            history.last()
        );

        // Completed is terminal for advances too.
        let mut again = advance_to_next(2, 1, 40);
        again.to = AdvanceTo::Complete;
        assert!(matches!(
            s.advance_generation(job, &again, T0 + 7).await,
            Err(E::InvalidTransition {
                from: JobStatus::Completed,
                ..
            })
        ));
        // Empty next generation is refused.
        let mut empty = advance_to_next(2, 1, 40);
        empty.to = AdvanceTo::Next(vec![]);
        assert!(matches!(
            s.advance_generation(job, &empty, T0).await,
            Err(E::InvalidInput(_))
        ));
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancelled_jobs_cannot_advance() {
    each_engine(|db| async move {
        let s = &db.store;
        let r = evaluated_job(s, 2).await;
        s.apply_action(r.team, r.job.id, JobAction::Cancel, T0 + 5)
            .await
            .unwrap();
        assert!(matches!(
            s.advance_generation(r.job.id, &advance_to_next(0, 0, 10), T0 + 6)
                .await,
            Err(E::InvalidTransition {
                from: JobStatus::Cancelled,
                ..
            })
        ));
        assert_eq!(db.raw_count("SELECT count(*) FROM candidates").await, 2);
    })
    .await;
}

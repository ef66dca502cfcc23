use super::*;
use crate::StoreError as E;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn laps_are_kept_per_team_and_change_by_compare_and_swap() {
    each_engine(|db| async move {
        let s = &db.store;
        let red = s.create_team("red", T0).await.unwrap().id;
        let blue = s.create_team("blue", T0).await.unwrap().id;
        let lap = s
            .create_lap(
                red,
                &NewLap {
                    name: "bh".into(),
                    spec: json!({"track": "BrandsHatch", "x": [1.5, 2.5]}),
                    state: json!({"done": []}),
                },
                T0,
            )
            .await
            .unwrap();
        assert_eq!(lap.status, JobStatus::Queued);
        assert_eq!(lap.version, 0);
        assert_eq!(lap.spec["x"][1], 2.5);
        assert_eq!(s.get_lap(red, lap.id).await.unwrap(), lap);
        // Another team sees nothing of it.
        assert!(matches!(
            s.get_lap(blue, lap.id).await,
            Err(E::NotFound { .. })
        ));
        assert!(s.list_laps(Some(blue)).await.unwrap().is_empty());
        assert_eq!(s.list_laps(Some(red)).await.unwrap().len(), 1);
        assert!(matches!(
            s.set_lap_status(blue, lap.id, JobStatus::Cancelled, T0)
                .await,
            Err(E::NotFound { .. })
        ));
        assert_eq!(s.laps_to_drive().await.unwrap(), vec![lap.id]);

        // Two writers that read version 0: the first wins, the second changes nothing.
        let step = |n: i64| LapUpdate {
            status: JobStatus::Running,
            state: json!({"done": [n]}),
            result: None,
            failure_reason: None,
        };
        assert!(s.update_lap(lap.id, 0, &step(1), T0 + 1).await.unwrap());
        assert!(!s.update_lap(lap.id, 0, &step(2), T0 + 2).await.unwrap());
        let now = s.load_lap(lap.id).await.unwrap();
        assert_eq!((now.version, now.state.clone()), (1, json!({"done": [1]})));
        assert_eq!(now.updated_at, T0 + 1);

        // Pause and resume by the team; a terminal lap goes nowhere.
        let paused = s
            .set_lap_status(red, lap.id, JobStatus::Paused, T0 + 3)
            .await
            .unwrap();
        assert_eq!((paused.status, paused.version), (JobStatus::Paused, 2));
        assert!(s.laps_to_drive().await.unwrap().is_empty());
        s.set_lap_status(red, lap.id, JobStatus::Running, T0 + 4)
            .await
            .unwrap();
        let done = LapUpdate {
            status: JobStatus::Completed,
            state: json!({"done": [1, 2]}),
            result: Some(json!({"lap_time_s": 124.5})),
            failure_reason: None,
        };
        assert!(s.update_lap(lap.id, 3, &done, T0 + 5).await.unwrap());
        let finished = s.get_lap(red, lap.id).await.unwrap();
        assert_eq!(finished.result, Some(json!({"lap_time_s": 124.5})));
        assert!(matches!(
            s.set_lap_status(red, lap.id, JobStatus::Running, T0 + 6)
                .await,
            Err(E::InvalidTransition { .. })
        ));
        assert!(s.laps_to_drive().await.unwrap().is_empty());
    })
    .await;
}

//! A small corner job: the baseline is in the first generation, the front
//! matches a local run, and a solution's time series is re-simulated.

use apex_opt::{Nsga2, Settings, Termination};
use apex_problems::{CornerOptions, CornerProblem};
use apex_proto::{JobStatus, Role};
use serde_json::json;

use crate::helpers::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn corner_job_matches_local_and_serves_a_time_series() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let app = spawn_app(test_config(&db)).await;
    let worker_token = app.token("admin", Role::Worker).await;
    let job = app
        .submit(ADMIN_TOKEN, &json!({"name": "corner", "problem": {"name": "corner"}, "algorithm": {"population": 8, "generations": 1, "seed": 3, "preset": "deb"}}))
        .await;
    assert_eq!(
        job.objective_names,
        vec!["w1".to_string(), "w2".to_string()]
    );
    let r = app
        .client
        .post(app.url("/workers"))
        .bearer_auth(&worker_token)
        .json(&apex_proto::WorkerRegistration {
            name: "cw".into(),
            problems: vec!["corner".into()],
            threads: 1,
            worker_id: None,
            evaluation_version: None,
        })
        .send()
        .await
        .unwrap();
    let w = r
        .json::<apex_proto::WorkerRegistered>()
        .await
        .unwrap()
        .worker_id;
    let problem = CornerProblem::new(CornerOptions::default()).expect("corner");
    let mut first = true;
    for _ in 0..100 {
        if let Some(grant) = app.lease(&worker_token, w, 100, 500).await {
            if first {
                assert_eq!(grant.items[0].candidate_id, 0);
                assert_eq!(
                    grant.items[0].x,
                    problem.baseline_x(),
                    "the baseline starts the search"
                );
                first = false;
            }
            let r = app
                .report_raw(&worker_token, w, grant.lease_id, evaluate(&grant))
                .await;
            assert_eq!(r.status(), reqwest::StatusCode::OK);
        }
        if app.job(ADMIN_TOKEN, job.id).await.status == JobStatus::Completed {
            break;
        }
    }
    let view = app.job(ADMIN_TOKEN, job.id).await;
    assert_eq!(view.status, JobStatus::Completed, "{view:?}");
    let opt = Nsga2::with_initial(
        problem_spec(&problem),
        Settings::deb(8),
        3,
        vec![problem.baseline_x().to_vec()],
    )
    .unwrap();
    let local = apex_opt::continue_run(&problem, opt, Termination::Generations(1), |_| {}).unwrap();
    let front = app.front(ADMIN_TOKEN, job.id).await;
    let api: Vec<(u64, Vec<f64>)> = front
        .points
        .iter()
        .map(|p| (p.candidate_id, p.objectives.clone()))
        .collect();
    let want: Vec<(u64, Vec<f64>)> = local
        .front
        .iter()
        .filter(|i| i.objectives().iter().all(|v| v.is_finite()))
        .map(|i| (i.id, i.objectives().to_vec()))
        .collect();
    assert_eq!(api, want);
    assert_eq!(
        front.objective_names,
        vec!["w1".to_string(), "w2".to_string()]
    );
    // Engineer units: the best section time and exit speed against the
    // baseline's, the same numbers the front's metrics hold.
    let (t_base, v_base) = problem.baseline_time_and_speed();
    let drive = view.drive.clone().expect("a corner job shows its drive");
    assert_eq!(drive.baseline_section_time_s, t_base);
    assert_eq!(drive.baseline_exit_speed_kmh, v_base);
    let feasible = front.points.iter().filter(|p| p.violation == 0.0);
    let fastest = feasible
        .clone()
        .map(|p| p.metrics[0])
        .fold(f64::INFINITY, f64::min);
    let quickest_exit = feasible
        .map(|p| p.metrics[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let best_t = drive.best_section_time_s.expect("best time");
    let best_v = drive.best_exit_speed_kmh.expect("best exit speed");
    assert!(
        (best_t - fastest).abs() < 1e-9 * fastest,
        "{best_t} {fastest}"
    );
    assert!(
        (best_v - quickest_exit).abs() < 1e-9 * quickest_exit,
        "{best_v} {quickest_exit}"
    );
    assert!(
        best_t <= t_base && best_v >= v_base,
        "the baseline is in the population: {drive:?}"
    );
    // The list shows the same once the baseline is known (it never waits for it).
    let mut listed = None;
    for _ in 0..50 {
        listed = app
            .jobs(ADMIN_TOKEN)
            .await
            .into_iter()
            .find(|j| j.id == job.id)
            .and_then(|j| j.drive);
        if listed.is_some() {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    assert_eq!(listed.as_ref(), Some(&drive));
    // A benchmark has no drive.
    let zdt = app
        .submit(ADMIN_TOKEN, &json!({"name": "z", "problem": {"name": "zdt1"}, "algorithm": {"population": 8, "generations": 1}}))
        .await;
    assert_eq!(app.job(ADMIN_TOKEN, zdt.id).await.drive, None);
    // The baseline's time series.
    let r = app
        .client
        .get(app.url(&format!("/jobs/{}/solutions/0/timeseries", job.id)))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), reqwest::StatusCode::OK);
    assert!(r.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/csv"));
    let csv = r.text().await.unwrap();
    assert!(csv.starts_with("t_s,"), "{}", &csv[..csv.len().min(200)]);
    assert!(csv.lines().count() > 100, "a row every 10 ms");
    app.stop().await;
    db.drop_db().await;
}

fn problem_spec(p: &CornerProblem) -> apex_opt::ProblemSpec {
    apex_opt::Problem::spec(p).clone()
}

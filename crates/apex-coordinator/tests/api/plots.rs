//! The dashboard's figures and the solution page's data: SVG answers with
//! axes and one hotspot per front point, team isolation, and clear 4xx
//! answers for what a benchmark job does not have.

use apex_proto::{FrontView, JobStatus, Role, VariableRow, WorkerRegistered, WorkerRegistration};
use reqwest::StatusCode;
use serde_json::json;
use uuid::Uuid;

use crate::both_engines;
use crate::helpers::*;

async fn get(app: &TestApp, token: &str, path: &str) -> reqwest::Response {
    app.client
        .get(app.url(path))
        .bearer_auth(token)
        .send()
        .await
        .expect("request")
}

/// A 200 `image/svg+xml` answer; returns the document.
async fn svg(app: &TestApp, token: &str, path: &str) -> String {
    let r = get(app, token, path).await;
    let status = r.status();
    let ct = r
        .headers()
        .get(reqwest::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned();
    let body = r.text().await.expect("body");
    assert_eq!(status, StatusCode::OK, "{path}: {body}");
    assert_eq!(ct, "image/svg+xml", "{path}");
    assert!(
        body.starts_with("<svg"),
        "{path}: {}",
        &body[..body.len().min(100)]
    );
    assert!(body.trim_end().ends_with("</svg>"), "{path}");
    body
}

/// Runs both jobs to completion with a fleet-wide worker.
async fn run_to_completion(app: &TestApp, token: &str, jobs: &[Uuid]) {
    let r = app
        .client
        .post(app.url("/workers"))
        .bearer_auth(FLEET_WORKER_TOKEN)
        .json(&WorkerRegistration {
            name: "plots".into(),
            problems: vec!["corner".into(), "zdt1".into()],
            threads: 1,
            worker_id: None,
            evaluation_version: None,
        })
        .send()
        .await
        .expect("register");
    assert_eq!(r.status(), StatusCode::CREATED);
    let worker = r
        .json::<WorkerRegistered>()
        .await
        .expect("registered")
        .worker_id;
    for _ in 0..200 {
        if let Some(grant) = app.lease(FLEET_WORKER_TOKEN, worker, 100, 300).await {
            let r = app
                .report_raw(FLEET_WORKER_TOKEN, worker, grant.lease_id, evaluate(&grant))
                .await;
            assert_eq!(r.status(), StatusCode::OK);
        }
        let mut done = true;
        for id in jobs {
            done &= app.job(token, *id).await.status == JobStatus::Completed;
        }
        if done {
            return;
        }
    }
    panic!("the jobs did not complete");
}

async fn figures_and_variables(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let team_a = app.token("team-a", Role::Submitter).await;
    let team_b = app.token("team-b", Role::Viewer).await;
    let corner = app
        .submit(&team_a, &json!({"name": "corner", "problem": {"name": "corner"}, "algorithm": {"population": 8, "generations": 2, "seed": 5, "preset": "deb"}}))
        .await;
    let zdt1 = app
        .submit(&team_a, &json!({"name": "zdt1", "problem": {"name": "zdt1"}, "algorithm": {"population": 12, "generations": 2, "seed": 5}}))
        .await;
    run_to_completion(&app, &team_a, &[corner.id, zdt1.id]).await;

    // The front: axes, legend, one hotspot per point of `GET /front`.
    let front: FrontView = app.front(&team_a, corner.id).await;
    assert!(!front.points.is_empty());
    let doc = svg(
        &app,
        &team_a,
        &format!("/jobs/{}/plots/front.svg", corner.id),
    )
    .await;
    assert!(doc.contains("w1 = tAC / tAC,base"), "x axis title");
    assert!(doc.contains("w2 = vC,base / vC"), "y axis title");
    assert!(
        doc.contains("baseline") && doc.contains("Pareto front"),
        "legend"
    );
    assert_eq!(
        doc.matches("<circle class=\"hotspot\"").count(),
        front.points.len()
    );
    for p in &front.points {
        assert!(doc.contains(&format!("data-candidate=\"{}\"", p.candidate_id)));
    }
    let hotspots_at = doc.find("class=\"hotspots\"").expect("hotspot group");
    assert!(
        hotspots_at < doc.rfind("</svg>").expect("end"),
        "inside the SVG"
    );

    let bench_front = app.front(&team_a, zdt1.id).await;
    let doc = svg(&app, &team_a, &format!("/jobs/{}/plots/front.svg", zdt1.id)).await;
    assert!(
        doc.contains("f1 [-]") && doc.contains("f2 [-]"),
        "benchmark axes"
    );
    assert_eq!(
        doc.matches("<circle class=\"hotspot\"").count(),
        bench_front.points.len()
    );

    // The convergence chart.
    let doc = svg(
        &app,
        &team_a,
        &format!("/jobs/{}/plots/hypervolume.svg", corner.id),
    )
    .await;
    assert!(doc.contains("generation [-]") && doc.contains("HV [-]"));
    assert!(doc.contains("feasible [%]"));
    assert!(doc.matches("<polyline").count() >= 2, "two curves");

    // A solution against the baseline.
    let cand = front.points[0].candidate_id;
    let base = format!("/jobs/{}/solutions/{cand}", corner.id);
    let track = svg(&app, &team_a, &format!("{base}/plots/track_map.svg")).await;
    assert!(
        track.contains("x [m]") && track.contains("y [m]"),
        "track axes"
    );
    assert!(track.contains("baseline") && track.contains(&format!("solution {cand}")));
    let times = svg(&app, &team_a, &format!("{base}/plots/time_histories.svg")).await;
    for axis in ["t [s]", "δh [deg]", "vx [km/h]", "βt [deg]"] {
        assert!(times.contains(axis), "{axis}");
    }
    assert!(
        times.matches("<polyline").count() >= 16,
        "8 channels × 2 runs"
    );
    let gg = svg(&app, &team_a, &format!("{base}/plots/gg_diagram.svg")).await;
    assert!(gg.contains("ay [m/s²]") && gg.contains("ax [m/s²]"));

    let rows: Vec<VariableRow> = get(&app, &team_a, &format!("{base}/variables"))
        .await
        .json()
        .await
        .expect("variables");
    assert_eq!(rows.len(), front.variable_names.len());
    for (row, (name, x)) in rows
        .iter()
        .zip(front.variable_names.iter().zip(&front.points[0].x))
    {
        assert_eq!(&row.name, name);
        assert_eq!(row.value, *x);
        let b = row.baseline.expect("the corner has a baseline");
        assert!(row.lower <= b && b <= row.upper, "{row:?}");
    }
    let zrows: Vec<VariableRow> = get(
        &app,
        &team_a,
        &format!(
            "/jobs/{}/solutions/{}/variables",
            zdt1.id, bench_front.points[0].candidate_id
        ),
    )
    .await
    .json()
    .await
    .expect("variables");
    assert!(!zrows.is_empty() && zrows.iter().all(|r| r.baseline.is_none()));

    // A benchmark has nothing to simulate: a clear 422.
    let r = get(
        &app,
        &team_a,
        &format!(
            "/jobs/{}/solutions/{}/plots/track_map.svg",
            zdt1.id, bench_front.points[0].candidate_id
        ),
    )
    .await;
    let p = expect_problem(r, StatusCode::UNPROCESSABLE_ENTITY).await;
    assert!(p.detail.contains("not a drive on a track"), "{}", p.detail);

    // Another team sees none of it; bad ids are 4xx.
    for path in [
        format!("/jobs/{}/plots/front.svg", corner.id),
        format!("/jobs/{}/plots/hypervolume.svg", corner.id),
        format!("{base}/plots/track_map.svg"),
        format!("{base}/variables"),
    ] {
        let r = get(&app, &team_b, &path).await;
        expect_problem(r, StatusCode::NOT_FOUND).await;
    }
    let r = get(
        &app,
        &team_a,
        &format!("/jobs/{}/solutions/99999/plots/gg_diagram.svg", corner.id),
    )
    .await;
    expect_problem(r, StatusCode::NOT_FOUND).await;
    let r = get(
        &app,
        &team_a,
        &format!("/jobs/{}/solutions/x/plots/gg_diagram.svg", corner.id),
    )
    .await;
    expect_problem(r, StatusCode::BAD_REQUEST).await;
    let r = app
        .client
        .get(app.url(&format!("/jobs/{}/plots/front.svg", corner.id)))
        .send()
        .await
        .expect("request");
    expect_problem(r, StatusCode::UNAUTHORIZED).await;

    // The list shows the best of each objective; workers their rate.
    let listed = app.jobs(&team_a).await;
    let c = listed.iter().find(|j| j.id == corner.id).expect("listed");
    assert_eq!(c.best_objectives.len(), 2);
    let lowest_w1 = front
        .points
        .iter()
        .filter(|p| p.violation == 0.0)
        .map(|p| p.objectives[0])
        .fold(f64::INFINITY, f64::min);
    if lowest_w1.is_finite() {
        assert!(
            c.best_objectives[0] <= lowest_w1,
            "{:?} vs {lowest_w1}",
            c.best_objectives
        );
    }
    let workers: Vec<apex_proto::WorkerView> = get(&app, &team_a, "/workers")
        .await
        .json()
        .await
        .expect("workers");
    assert!(workers
        .iter()
        .all(|w| w.evaluations_per_s.is_finite() && w.evaluations_per_s >= 0.0));

    // The dashboard itself is served beside the API.
    let r = app
        .client
        .get(format!("{}/", app.address))
        .send()
        .await
        .expect("page");
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.text().await.expect("html").contains("/assets/app.js"));
    let r = app
        .client
        .get(format!("{}/api/v1/nope", app.address))
        .send()
        .await
        .expect("unknown");
    expect_problem(r, StatusCode::NOT_FOUND).await;
    app.stop().await;
}

both_engines!(
    figures_and_variables_sqlite,
    figures_and_variables_postgres,
    figures_and_variables
);

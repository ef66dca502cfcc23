//! Laps through the service: sections leased to workers like any candidates,
//! the lap the same as a local run's with one worker or four, paused,
//! resumed and cancelled, and kept from other teams.

use std::collections::HashMap;

use apex_opt::{Problem, Settings, Termination};
use apex_problems::lap::{lap_sections, optimise_locally, LapReport, LapSearch, LapSettings};
use apex_problems::section::{LapBasis, SectionOptions};
use apex_proto::{JobStatus, LapView, Role};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use reqwest::StatusCode;
use serde_json::{json, Value};
use uuid::Uuid;

use crate::both_engines;
use crate::helpers::*;

const POPULATION: usize = 8;
const EVALUATIONS: u64 = 16;
const SEED: u64 = 3;
const SECTIONS: [[f64; 2]; 3] = [[0.0, 800.0], [800.0, 1500.0], [1500.0, 2294.43]];

fn options() -> Value {
    json!({"track": "Norisring", "knot_spacing_m": 150.0})
}

fn lap_body(name: &str) -> Value {
    json!({
        "name": name,
        "problem": {"name": "section", "options": options()},
        "lap": {"sections": SECTIONS},
        "algorithm": {"population": POPULATION, "evaluations": EVALUATIONS, "seed": SEED}
    })
}

/// The local run of the same lap (`apex lap optimize` with these settings).
fn local_lap() -> (f64, Vec<Vec<f64>>) {
    let template: SectionOptions = serde_json::from_value(options()).unwrap();
    let basis = LapBasis::new(&template).unwrap();
    let sections = lap_sections(
        &basis,
        &LapSettings {
            sections: Some(SECTIONS.to_vec()),
            ..LapSettings::default()
        },
    )
    .unwrap();
    let search = LapSearch {
        settings: Settings::gamultiobj(POPULATION),
        termination: Termination::Evaluations(EVALUATIONS),
        seed: SEED,
    };
    let (state, _) = optimise_locally(&template, &basis, sections, search, |_, _, _| {}).unwrap();
    (
        state.time_s(),
        state.done.iter().map(|c| c.x.clone()).collect(),
    )
}

async fn submit_lap(app: &TestApp, token: &str, body: &Value) -> reqwest::Response {
    app.client
        .post(app.url("/laps"))
        .bearer_auth(token)
        .json(body)
        .send()
        .await
        .expect("submit lap")
}

async fn lap(app: &TestApp, token: &str, id: Uuid) -> LapView {
    app.get_json(token, &format!("/laps/{id}")).await
}

async fn act(app: &TestApp, id: Uuid, action: &str) -> LapView {
    let r = app
        .client
        .post(app.url(&format!("/laps/{id}/{action}")))
        .bearer_auth(ADMIN_TOKEN)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK, "{action}");
    r.json().await.unwrap()
}

/// Workers that lease small batches in turn and report in a shuffled order,
/// building each problem once (as a worker caches them), until the lap ends.
async fn work_lap(app: &TestApp, token: &str, workers: &[Uuid], id: Uuid, batch: u32) -> LapView {
    let mut problems: HashMap<String, Box<dyn Problem>> = HashMap::new();
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    for round in 0..20_000 {
        let w = workers[round % workers.len()];
        if let Some(grant) = app.lease(token, w, batch, 50).await {
            let mut results: Vec<apex_proto::ReportItem> = grant
                .items
                .iter()
                .map(|item| {
                    let key = format!("{}{}", item.problem.name, item.problem.options);
                    let p = problems.entry(key).or_insert_with(|| {
                        apex_problems::build(&item.problem.name, &item.problem.options)
                            .expect("problem")
                    });
                    apex_proto::ReportItem {
                        job_id: item.job_id,
                        candidate_id: item.candidate_id,
                        evaluation: p.evaluate(&item.x),
                    }
                })
                .collect();
            results.shuffle(&mut rng);
            let r = app.report_raw(token, w, grant.lease_id, results).await;
            assert_eq!(
                r.status(),
                StatusCode::OK,
                "{}",
                r.text().await.unwrap_or_default()
            );
        }
        let v = lap(app, ADMIN_TOKEN, id).await;
        assert_ne!(v.status, JobStatus::Failed, "lap failed: {:?}", v.failure);
        if v.status == JobStatus::Completed {
            return v;
        }
    }
    panic!("the lap did not finish");
}

async fn laps_match_a_local_run(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let token = app.token("admin", Role::Worker).await;
    // The same lap twice: with one worker, and with four taking turns.
    let one = submit_lap(&app, ADMIN_TOKEN, &lap_body("one worker")).await;
    assert_eq!(
        one.status(),
        StatusCode::CREATED,
        "{}",
        one.text().await.unwrap_or_default()
    );
    let one: LapView = one.json().await.unwrap();
    assert_eq!(one.sections.len(), 3);
    assert_eq!(one.track, "Norisring");
    let w1 = app.register_for(&token, "w1", &["section"]).await;
    let done_one = work_lap(&app, &token, &[w1], one.id, 8).await;

    let four: LapView = submit_lap(&app, ADMIN_TOKEN, &lap_body("four workers"))
        .await
        .json()
        .await
        .unwrap();
    let mut ws = Vec::new();
    for i in 0..4 {
        ws.push(
            app.register_for(&token, &format!("v{i}"), &["section"])
                .await,
        );
    }
    let done_four = work_lap(&app, &token, &ws, four.id, 2).await;

    let (local_time, local_x) = local_lap();
    for v in [&done_one, &done_four] {
        assert_eq!(v.lap_time_s, Some(local_time), "the lap of a local run");
        assert!(v
            .sections
            .iter()
            .all(|s| s.state == "done" && s.job_id.is_some()));
        let chained: f64 = v.sections.iter().map(|s| s.time_s.unwrap()).sum();
        assert_eq!(chained, local_time);
        assert_eq!(v.progress, 1.0);
        let report: LapReport = app
            .get_json(ADMIN_TOKEN, &format!("/laps/{}/result", v.id))
            .await;
        assert!(report.feasible, "{:?}", report.violations);
        let resim = report.resimulated_lap_time_s.unwrap();
        assert!((resim - local_time).abs() < 1e-3, "{resim} vs {local_time}");
        let xs: Vec<Vec<f64>> = report
            .sections
            .iter()
            .map(|s| s.decision.values().map(|x| x.as_f64().unwrap()).collect())
            .collect();
        assert_eq!(xs.len(), local_x.len());
        for (section, (api, local)) in report.sections.iter().zip(xs.iter().zip(&local_x)) {
            // The decision is keyed by name (sorted); compare as sets of values.
            let mut a = api.clone();
            let mut b = local.clone();
            a.sort_by(f64::total_cmp);
            b.sort_by(f64::total_cmp);
            assert_eq!(a, b, "section {}–{}", section.from_m, section.to_m);
        }
        // The figures of a finished lap.
        for name in ["map.svg", "fronts.svg", "speed.svg"] {
            let r = app
                .get(ADMIN_TOKEN, &format!("/laps/{}/plots/{name}", v.id))
                .await;
            assert_eq!(r.status(), StatusCode::OK, "{name}");
            assert!(r.text().await.unwrap().starts_with("<svg"), "{name}");
        }
    }
    // The sections' jobs are ordinary jobs of the team.
    let job = app
        .job(ADMIN_TOKEN, done_one.sections[1].job_id.unwrap())
        .await;
    assert_eq!(job.problem.name, "section");
    assert_eq!(job.status, JobStatus::Completed);
    app.stop().await;
}

both_engines!(
    laps_match_a_local_run_sqlite,
    laps_match_a_local_run_postgres,
    laps_match_a_local_run
);

async fn laps_pause_resume_cancel_and_stay_with_their_team(db: &TestDb) {
    let app = spawn_app(test_config(db)).await;
    let v: LapView = submit_lap(&app, ADMIN_TOKEN, &lap_body("paused"))
        .await
        .json()
        .await
        .unwrap();
    // It starts, and its first section gets a job.
    let mut job = None;
    for _ in 0..400 {
        let now = lap(&app, ADMIN_TOKEN, v.id).await;
        if let Some(id) = now.sections[0].job_id {
            assert_eq!(now.status, JobStatus::Running);
            job = Some(id);
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    let job = job.expect("the first section's job");
    let paused = act(&app, v.id, "pause").await;
    assert_eq!(paused.status, JobStatus::Paused);
    assert_eq!(app.job(ADMIN_TOKEN, job).await.status, JobStatus::Paused);
    let resumed = act(&app, v.id, "resume").await;
    assert_eq!(resumed.status, JobStatus::Running);
    assert_eq!(app.job(ADMIN_TOKEN, job).await.status, JobStatus::Running);
    // Another team sees nothing of it.
    let other = app.token("blue", Role::Submitter).await;
    let r = app.get(&other, &format!("/laps/{}", v.id)).await;
    expect_problem(r, StatusCode::NOT_FOUND).await;
    let mine: Vec<LapView> = app.get_json(&other, "/laps").await;
    assert!(mine.is_empty());
    let r = app
        .client
        .post(app.url(&format!("/laps/{}/cancel", v.id)))
        .bearer_auth(&other)
        .send()
        .await
        .unwrap();
    expect_problem(r, StatusCode::NOT_FOUND).await;
    // Not finished: no report yet.
    let r = app
        .get(ADMIN_TOKEN, &format!("/laps/{}/result", v.id))
        .await;
    expect_problem(r, StatusCode::CONFLICT).await;
    let cancelled = act(&app, v.id, "cancel").await;
    assert_eq!(cancelled.status, JobStatus::Cancelled);
    assert_eq!(app.job(ADMIN_TOKEN, job).await.status, JobStatus::Cancelled);
    // Bad laps are refused, naming what is wrong, and nothing is written.
    for (body, expect) in [
        (
            json!({"name": "x", "problem": {"name": "corner"}}),
            "section",
        ),
        (
            json!({"name": "x", "problem": {"name": "section", "options": {"track": "Nowhere"}}}),
            "Nowhere",
        ),
        (
            json!({"name": "x", "problem": {"name": "section", "options": {"track": "Norisring"}},
                   "lap": {"sections": [[0.0, 500.0], [600.0, 2294.43]]}}),
            "sections[1]",
        ),
        (
            json!({"name": "x", "problem": {"name": "section", "options": {"track": "Norisring",
                   "vehicle_parameters": ["brakes.front_bias"]}}}),
            "one car",
        ),
        (
            json!({"name": "x", "problem": {"name": "section", "options": {"track": "Norisring"}},
                   "lap": {"min_section_m": 9.5}}),
            "min_section_m",
        ),
        (
            json!({"name": "x", "problem": {"name": "section", "options": {"track": "Norisring"}},
                   "lap": {"sections": vec![[0.0, 10.0]; 201]}}),
            "at most 200",
        ),
        (
            json!({"name": "x", "problem": {"name": "section", "options": {"track": "Norisring"}},
                   "algorithm": {"population": 2}}),
            "population",
        ),
    ] {
        let r = submit_lap(&app, ADMIN_TOKEN, &body).await;
        let status = r.status();
        let text = r.text().await.unwrap();
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{expect}: {text}");
        let p: apex_proto::ProblemDetails = serde_json::from_str(&text).unwrap();
        assert!(p.detail.contains(expect), "{expect}: {}", p.detail);
    }
    let all: Vec<LapView> = app.get_json(ADMIN_TOKEN, "/laps").await;
    assert_eq!(all.len(), 1);
    // The default budget fits the default limits: a section's job costs what
    // its length does, not the lap's.
    let team = app.token("green", Role::Submitter).await;
    let default_lap = json!({"name": "default", "problem": {"name": "section", "options": {"track": "Norisring"}}});
    let r = submit_lap(&app, &team, &default_lap).await;
    assert_eq!(
        r.status(),
        StatusCode::CREATED,
        "{}",
        r.text().await.unwrap_or_default()
    );
    let created: LapView = r.json().await.unwrap();
    let r = app
        .client
        .post(app.url(&format!("/laps/{}/cancel", created.id)))
        .bearer_auth(&team)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    // Under a tight cost limit the lap is refused whole, naming the limit.
    let r = crate::tenancy::set_limits(&app, "green", json!({"max_job_cost": 1_000_000})).await;
    assert_eq!(r.status(), StatusCode::OK);
    let p = expect_problem(
        submit_lap(&app, &team, &default_lap).await,
        StatusCode::FORBIDDEN,
    )
    .await;
    assert_eq!(p.limit.as_deref(), Some("max_job_cost"), "{p:?}");
    let theirs: Vec<LapView> = app.get_json(&team, "/laps").await;
    assert_eq!(theirs.len(), 1, "nothing written");
    app.stop().await;
}

both_engines!(
    laps_pause_resume_cancel_and_stay_with_their_team_sqlite,
    laps_pause_resume_cancel_and_stay_with_their_team_postgres,
    laps_pause_resume_cancel_and_stay_with_their_team
);

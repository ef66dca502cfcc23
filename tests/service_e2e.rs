//! End to end with real processes: `apex serve` on SQLite, tokens and jobs
//! through the client commands, an `apex worker` doing the evaluations.

#![cfg(unix)]

mod common;

use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const ADMIN: &str = "e2e-admin-token-0123456789abcdef0123456789";

/// Kills the process when the test ends, however it ends.
struct Proc(Option<Child>);

impl Proc {
    fn terminate(&mut self, limit: Duration) -> std::process::ExitStatus {
        let child = self.0.as_mut().unwrap();
        let _ = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status();
        let start = Instant::now();
        loop {
            if let Some(s) = child.try_wait().unwrap() {
                self.0 = None;
                return s;
            }
            assert!(start.elapsed() < limit, "process did not stop in {limit:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn apex(url: &str, token: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_apex"))
        .args(args)
        .env("APEX_URL", url)
        .env("APEX_TOKEN", token)
        .output()
        .unwrap()
}

fn ok(o: Output) -> String {
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn last_line(s: &str) -> String {
    s.lines().last().unwrap_or_default().trim().to_string()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Starts `apex serve` on SQLite in `dir`; answers its URL once it listens.
///
/// The port comes from binding port 0 and letting it go, so another test may
/// take the same port in between: then our coordinator fails to bind and exits
/// while the other one answers. A coordinator that is gone shortly after the
/// port answers is therefore not ours, and we start again on a new port.
fn start_coordinator(dir: &std::path::Path, lease_ms: &str) -> (Proc, String) {
    for _attempt in 0..5 {
        let port = free_port();
        let url = format!("http://127.0.0.1:{port}");
        let db = format!("sqlite://{}/apex.db?mode=rwc", dir.display());
        let mut serve = Proc(Some(
            Command::new(env!("CARGO_BIN_EXE_apex"))
                .args([
                    "serve",
                    "--database",
                    &db,
                    "--bind",
                    &format!("127.0.0.1:{port}"),
                    "--lease-ms",
                    lease_ms,
                    "--heartbeat-ms",
                    "200",
                ])
                .env("APEX_ADMIN_TOKEN", ADMIN)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap(),
        ));
        let start = Instant::now();
        let mut exited = false;
        // It listens at once and turns ready when its database is open.
        while !common::is_ready(([127, 0, 0, 1], port).into()) {
            exited = serve.0.as_mut().unwrap().try_wait().unwrap().is_some();
            if exited {
                break;
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "the coordinator is not ready"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        std::thread::sleep(Duration::from_millis(200));
        if !exited && serve.0.as_mut().unwrap().try_wait().unwrap().is_none() {
            return (serve, url);
        }
    }
    panic!("the coordinator could not bind a free port in 5 attempts");
}

fn spawn_worker(url: &str, token: &str) -> Proc {
    Proc(Some(
        Command::new(env!("CARGO_BIN_EXE_apex"))
            .args([
                "worker",
                "--coordinator",
                url,
                "--threads",
                "2",
                "--batch",
                "8",
                "--lease-wait-ms",
                "500",
            ])
            .env("APEX_TOKEN", token)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ))
}

fn show(url: &str, token: &str, id: &str) -> serde_json::Value {
    serde_json::from_str(&ok(apex(url, token, &["job", "show", id, "--json"]))).unwrap()
}

#[test]
fn a_job_runs_to_completion_on_a_real_coordinator_and_worker() {
    let dir = tempfile::tempdir().unwrap();
    let (mut serve, url) = start_coordinator(dir.path(), "5000");

    let submitter = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "e2e", "--role", "submitter"],
    )));
    let worker_token = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "e2e", "--role", "worker"],
    )));
    assert!(!submitter.is_empty() && submitter != worker_token);

    let job_file = dir.path().join("job.json");
    std::fs::write(
        &job_file,
        r#"{"name": "zdt1-e2e", "problem": {"name": "zdt1"}, "algorithm": {"population": 12, "generations": 3, "seed": 1}}"#,
    )
    .unwrap();
    let id = last_line(&ok(apex(
        &url,
        &submitter,
        &["job", "submit", job_file.to_str().unwrap()],
    )));
    assert!(uuid::Uuid::parse_str(&id).is_ok(), "{id}");

    let mut worker = spawn_worker(&url, &worker_token);

    let start = Instant::now();
    let job = loop {
        let v: serde_json::Value =
            serde_json::from_str(&ok(apex(&url, &submitter, &["job", "show", &id, "--json"])))
                .unwrap();
        if v["status"] == "completed" || v["status"] == "failed" {
            break v;
        }
        assert!(
            start.elapsed() < Duration::from_secs(90),
            "job not done: {v}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(job["status"], "completed", "{job}");

    let csv = ok(apex(&url, &submitter, &["job", "front", &id, "--csv"]));
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("f1,f2,"), "{header}");
    assert!(header.contains("violation"), "{header}");
    assert!(csv.lines().count() >= 2, "{csv}");
    // The same front as `apex optimize` with the same settings, in the same
    // CSV to the character (the rows may come in another order).
    let local = dir.path().join("local");
    ok(apex(
        &url,
        &submitter,
        &[
            "optimize",
            "--problem",
            "zdt1",
            "--population",
            "12",
            "--generations",
            "3",
            "--seed",
            "1",
            "--out",
            local.to_str().unwrap(),
        ],
    ));
    let local_csv = std::fs::read_to_string(local.join("front.csv")).unwrap();
    let sorted = |text: &str| {
        let mut lines: Vec<String> = text.lines().skip(1).map(str::to_string).collect();
        lines.sort();
        (text.lines().next().map(str::to_string), lines)
    };
    assert_eq!(
        sorted(&local_csv),
        sorted(&csv),
        "local:\n{local_csv}\njob:\n{csv}"
    );
    let listed = ok(apex(
        &url,
        &submitter,
        &["job", "list", "--status", "completed"],
    ));
    assert!(listed.contains(&id), "{listed}");

    // A second, long job, cancelled.
    let long_file = dir.path().join("long.json");
    std::fs::write(
        &long_file,
        r#"{"name": "zdt1-long", "problem": {"name": "zdt1"}, "algorithm": {"population": 100, "generations": 2000, "seed": 2}}"#,
    )
    .unwrap();
    let second = last_line(&ok(apex(
        &url,
        &submitter,
        &["job", "submit", long_file.to_str().unwrap()],
    )));
    ok(apex(&url, &submitter, &["job", "cancel", &second]));
    let v: serde_json::Value = serde_json::from_str(&ok(apex(
        &url,
        &submitter,
        &["job", "show", &second, "--json"],
    )))
    .unwrap();
    assert_eq!(v["status"], "cancelled", "{v}");

    // The minimal corner file is accepted as it stands.
    let corner_file = dir.path().join("corner.json");
    std::fs::write(
        &corner_file,
        r#"{"name": "corner-demo", "problem": {"name": "corner"}, "algorithm": {"population": 100, "generations": 50, "seed": 1}}"#,
    )
    .unwrap();
    let corner = last_line(&ok(apex(
        &url,
        &submitter,
        &["job", "submit", corner_file.to_str().unwrap()],
    )));
    let v = show(&url, &submitter, &corner);
    assert_eq!(v["objective_names"], serde_json::json!(["w1", "w2"]), "{v}");
    ok(apex(&url, &submitter, &["job", "cancel", &corner]));

    // The coordinator's problem+json refusals: exit 2 with its title and detail.
    let o = apex(
        &url,
        &submitter,
        &["job", "show", &uuid::Uuid::new_v4().to_string()],
    );
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with("error: "), "{err}");
    let o = apex(&url, "not-a-token", &["job", "list"]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    assert!(worker.terminate(Duration::from_secs(20)).success());
    let _ = serve.terminate(Duration::from_secs(20));
}

/// Issue 13 from the command line: tokens that expire, are listed and
/// revoked; team limits set by the admin and their refusals (exit 2 naming
/// the limit); a worker reading its token from a file; a coordinator that
/// refuses to start with an example admin token.
#[test]
fn tokens_teams_and_token_files_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let (mut serve, url) = start_coordinator(dir.path(), "5000");
    let created = ok(apex(
        &url,
        ADMIN,
        &[
            "token",
            "create",
            "--team",
            "red",
            "--role",
            "submitter",
            "--label",
            "ci",
            "--expires",
            "30d",
        ],
    ));
    assert!(created.contains("expires"), "{created}");
    let submitter = last_line(&created);
    let worker_token = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "red", "--role", "worker"],
    )));
    let o = apex(
        &url,
        ADMIN,
        &[
            "token",
            "create",
            "--team",
            "red",
            "--role",
            "viewer",
            "--expires",
            "soon",
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    let listed = ok(apex(&url, ADMIN, &["token", "list"]));
    assert!(listed.contains("ci") && listed.contains("red"), "{listed}");
    assert!(
        !listed.contains(&submitter),
        "a secret was listed: {listed}"
    );
    let tokens: Vec<serde_json::Value> =
        serde_json::from_str(&ok(apex(&url, ADMIN, &["token", "list", "--json"]))).unwrap();
    let ci = tokens.iter().find(|t| t["label"] == "ci").expect("listed");
    assert!(ci["expires_at_ms"].as_i64().is_some(), "{ci}");

    // Limits: one active job for red.
    let set = ok(apex(
        &url,
        ADMIN,
        &[
            "team",
            "set-limits",
            "--team",
            "red",
            "--max-active-jobs",
            "1",
        ],
    ));
    assert!(set.contains("0/1"), "{set}");
    let o = apex(
        &url,
        &submitter,
        &["team", "set-limits", "--team", "red", "--weight", "9"],
    );
    assert_eq!(o.status.code(), Some(2), "only the operator");
    let o = apex(&url, ADMIN, &["team", "set-limits", "--team", "red"]);
    assert_eq!(o.status.code(), Some(2), "nothing to set");
    let job_file = dir.path().join("job.json");
    std::fs::write(
        &job_file,
        r#"{"name": "zdt1-red", "problem": {"name": "zdt1"}, "algorithm": {"population": 12, "generations": 3, "seed": 1}}"#,
    )
    .unwrap();
    let job = job_file.to_str().unwrap();
    let id = last_line(&ok(apex(&url, &submitter, &["job", "submit", job])));
    let o = apex(&url, &submitter, &["job", "submit", job]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("max_active_jobs"), "{err}");

    // A worker with its token in a file runs red's job to the end.
    let token_file = dir.path().join("worker-token");
    std::fs::write(&token_file, format!("{worker_token}\n")).unwrap();
    let mut worker = Proc(Some(
        Command::new(env!("CARGO_BIN_EXE_apex"))
            .args([
                "worker",
                "--coordinator",
                &url,
                "--token-file",
                token_file.to_str().unwrap(),
                "--threads",
                "1",
                "--lease-wait-ms",
                "500",
            ])
            .env_remove("APEX_TOKEN")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    ));
    let start = Instant::now();
    while show(&url, &submitter, &id)["status"] != "completed" {
        assert!(start.elapsed() < Duration::from_secs(60), "not done");
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(worker.terminate(Duration::from_secs(20)).success());
    ok(apex(&url, &submitter, &["job", "delete", &id]));
    let o = apex(
        &url,
        "",
        &[
            "worker",
            "--coordinator",
            &url,
            "--token-file",
            "/nonexistent/token",
        ],
    );
    assert_eq!(o.status.code(), Some(2));

    // Revoked: the next request is refused (exit 2).
    let ci_id = ci["id"].as_str().unwrap().to_owned();
    ok(apex(&url, ADMIN, &["token", "revoke", &ci_id]));
    let o = apex(&url, &submitter, &["job", "list"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("revoked"));
    let _ = serve.terminate(Duration::from_secs(20));

    // An example admin token: the coordinator does not start.
    let o = Command::new(env!("CARGO_BIN_EXE_apex"))
        .args([
            "serve",
            "--database",
            &format!("sqlite://{}/weak.db?mode=rwc", dir.path().display()),
            "--bind",
            "127.0.0.1:0",
        ])
        .env("APEX_ADMIN_TOKEN", "replace-with-a-long-random-admin-token")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("APEX_ADMIN_TOKEN") && err.contains("example"),
        "{err}"
    );
}

#[test]
fn a_killed_worker_loses_its_lease_and_another_worker_finishes_the_job() {
    let dir = tempfile::tempdir().unwrap();
    let (mut serve, url) = start_coordinator(dir.path(), "1000");
    let submitter = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "e2e", "--role", "submitter"],
    )));
    let worker_token = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "e2e", "--role", "worker"],
    )));
    let job_file = dir.path().join("job.json");
    std::fs::write(
        &job_file,
        r#"{"name": "zdt1-kill", "problem": {"name": "zdt1"}, "algorithm": {"population": 40, "generations": 100, "seed": 3}}"#,
    )
    .unwrap();
    let id = last_line(&ok(apex(
        &url,
        &submitter,
        &["job", "submit", job_file.to_str().unwrap()],
    )));

    let mut first = spawn_worker(&url, &worker_token);
    let start = Instant::now();
    loop {
        let v = show(&url, &submitter, &id);
        if v["evaluations"].as_u64().unwrap_or(0) > 0 {
            assert_ne!(v["status"], "completed", "too quick to kill mid-job: {v}");
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no progress: {v}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // kill -9: no release, no report; its lease must expire.
    if let Some(c) = first.0.as_mut() {
        c.kill().unwrap();
        c.wait().unwrap();
    }
    first.0 = None;

    let mut second = spawn_worker(&url, &worker_token);
    let start = Instant::now();
    let job = loop {
        let v = show(&url, &submitter, &id);
        if v["status"] == "completed" || v["status"] == "failed" {
            break v;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "job not done: {v}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(job["status"], "completed", "{job}");
    assert_eq!(job["evaluations"], job["budget_evaluations"], "{job}");
    assert!(second.terminate(Duration::from_secs(20)).success());
    let _ = serve.terminate(Duration::from_secs(20));
}

fn lap_show(url: &str, token: &str, id: &str) -> serde_json::Value {
    serde_json::from_str(&ok(apex(url, token, &["lap", "show", id, "--json"]))).unwrap()
}

/// Waits until `done` holds for the lap as `apex lap show --json` prints it.
fn wait_lap(
    url: &str,
    token: &str,
    id: &str,
    limit: Duration,
    done: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let start = Instant::now();
    loop {
        let v = lap_show(url, token, id);
        assert_ne!(v["status"], "failed", "{v}");
        if done(&v) {
            return v;
        }
        assert!(start.elapsed() < limit, "lap not there in {limit:?}: {v}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

#[test]
fn a_lap_from_the_command_line_survives_a_coordinator_kill_and_matches_a_local_run() {
    let dir = tempfile::tempdir().unwrap();
    let (mut serve, url) = start_coordinator(dir.path(), "5000");
    let submitter = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "laps", "--role", "submitter"],
    )));
    let worker_token = last_line(&ok(apex(
        &url,
        ADMIN,
        &["token", "create", "--team", "laps", "--role", "worker"],
    )));
    let lap_file = dir.path().join("lap.json");
    std::fs::write(
        &lap_file,
        r#"{"name": "nori", "problem": {"name": "section", "options": {"track": "Norisring", "knot_spacing_m": 150}},
            "lap": {"sections": [[0, 800], [800, 1500], [1500, 2294.43]]},
            "algorithm": {"population": 8, "evaluations": 16, "seed": 3}}"#,
    )
    .unwrap();
    // A bad lap file is refused before anything is sent.
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        r#"{"name": "x", "problem": {"name": "section"}, "laps": 1}"#,
    )
    .unwrap();
    let o = apex(&url, &submitter, &["lap", "submit", bad.to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("laps"));

    let out = ok(apex(
        &url,
        &submitter,
        &["lap", "submit", lap_file.to_str().unwrap()],
    ));
    assert!(out.contains("3 sections"), "{out}");
    let id = last_line(&out);
    assert!(uuid::Uuid::parse_str(&id).is_ok(), "{id}");
    assert!(ok(apex(&url, &submitter, &["lap", "list"])).contains(&id));
    assert!(ok(apex(&url, &submitter, &["lap", "pause", &id])).contains("paused"));
    assert!(ok(apex(&url, &submitter, &["lap", "resume", &id])).contains("running"));

    // The first section done, the coordinator is killed (SIGKILL) mid-lap.
    let mut worker = spawn_worker(&url, &worker_token);
    let mid = wait_lap(&url, &submitter, &id, Duration::from_secs(120), |v| {
        v["sections"][0]["state"] == "done"
    });
    assert_ne!(
        mid["status"], "completed",
        "too quick to kill mid-lap: {mid}"
    );
    serve.0.as_mut().unwrap().kill().unwrap();
    serve.0.as_mut().unwrap().wait().unwrap();
    serve.0 = None;
    worker.terminate(Duration::from_secs(30));

    // Restarted on the same database, it carries the lap on to the end.
    let (mut serve, url) = start_coordinator(dir.path(), "5000");
    let mut worker = spawn_worker(&url, &worker_token);
    let done = wait_lap(&url, &submitter, &id, Duration::from_secs(240), |v| {
        v["status"] == "completed"
    });
    let table = ok(apex(&url, &submitter, &["lap", "show", &id]));
    assert!(
        table.contains("completed") && table.contains("QSS bound"),
        "{table}"
    );
    let res = dir.path().join("service");
    ok(apex(
        &url,
        &submitter,
        &["lap", "result", &id, "--out", res.to_str().unwrap()],
    ));
    let service: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(res.join("lap.json")).unwrap()).unwrap();
    assert_eq!(service["lap_time_s"], done["lap_time_s"]);
    worker.terminate(Duration::from_secs(30));
    serve.terminate(Duration::from_secs(30));

    // The same lap run locally by `apex lap optimize`.
    let sections = dir.path().join("sections.csv");
    std::fs::write(&sections, "# from_m,to_m\n0,800\n800,1500\n1500,2294.43\n").unwrap();
    let track = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/tracks/racetrack-database/Norisring.csv"
    );
    let local = dir.path().join("local");
    let o = Command::new(env!("CARGO_BIN_EXE_apex"))
        .args([
            "lap",
            "optimize",
            "--track",
            track,
            "--sections",
            sections.to_str().unwrap(),
            "--population",
            "8",
            "--evaluations-per-section",
            "16",
            "--seed",
            "3",
            "--knot-spacing",
            "150",
            "--out",
            local.to_str().unwrap(),
        ])
        .env("APEX_CACHE_DIR", dir.path().join("cache"))
        .output()
        .unwrap();
    ok(o);
    let local: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(local.join("lap.json")).unwrap()).unwrap();
    assert_eq!(
        service["lap_time_s"], local["lap_time_s"],
        "the service's lap is the local run's"
    );
    assert_eq!(
        service["resimulated_lap_time_s"],
        local["resimulated_lap_time_s"]
    );
    for k in 0..3 {
        assert_eq!(
            service["sections"][k]["decision"], local["sections"][k]["decision"],
            "section {k}"
        );
    }
}

//! Determinism across the fleet, with real processes, on SQLite and on
//! PostgreSQL: the same ZDT1 job gives a bit-identical final front (the
//! `apex job front ID --csv` text) whether one worker or four evaluate it,
//! when a worker is `kill -9`ed while it holds a lease, and when the
//! coordinator is `kill -9`ed mid-job and restarted on the same database;
//! and on PostgreSQL with two coordinators sharing the database and the
//! workers split between them (each generation advanced once, no candidate
//! evaluated twice).
//!
//! PostgreSQL: a fresh database per test on `APEX_TEST_POSTGRES_URL`
//! (default `postgres://postgres@127.0.0.1:5432/test`), created and dropped
//! with `psql`. When it is not reachable the PostgreSQL tests are skipped
//! with a notice, unless `CI=true`, where they fail.

#![cfg(unix)]

mod common;

use std::fs::File;
use std::io::{Read, Write};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use common::{free_port, postgres_admin_url, psql};

const ADMIN: &str = "fleet-admin-token-0123456789abcdef0123456789";
/// Short, so that a killed worker's lease runs out quickly.
const LEASE_MS: &str = "1500";
const HEARTBEAT_MS: &str = "300";
/// Longest wait for one job to finish.
const JOB_LIMIT: Duration = Duration::from_secs(60);
/// Longest wait for one client command.
const CLI_LIMIT: Duration = Duration::from_secs(30);

const ZDT1_JOB: &str = r#"{"name": "zdt1-fleet", "problem": {"name": "zdt1"}, "algorithm": {"population": 20, "generations": 15, "seed": 5}}"#;
const CORNER_JOB: &str = r#"{"name": "corner-fleet", "problem": {"name": "corner"}, "algorithm": {"population": 8, "generations": 2, "seed": 1}}"#;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Engine {
    Sqlite,
    Postgres,
}

// ---------------------------------------------------------------- databases

/// A fresh, empty database; a PostgreSQL one is dropped with `self`, even
/// when the test panics.
struct TestDb {
    url: String,
    pg: Option<(String, String)>,
    _dir: Option<tempfile::TempDir>,
}

impl TestDb {
    /// `None`: PostgreSQL is not reachable and this is not CI (skip).
    fn fresh(engine: Engine) -> Option<TestDb> {
        match engine {
            Engine::Sqlite => {
                let dir = tempfile::tempdir().expect("temp dir");
                let url = format!("sqlite://{}?mode=rwc", dir.path().join("apex.db").display());
                Some(TestDb {
                    url,
                    pg: None,
                    _dir: Some(dir),
                })
            }
            Engine::Postgres => {
                let admin_url = postgres_admin_url();
                if let Err(e) = psql(&admin_url, "SELECT 1") {
                    if std::env::var("CI").as_deref() == Ok("true") {
                        panic!("CI=true but PostgreSQL at {admin_url} is not reachable: {e}");
                    }
                    eprintln!(
                        "NOTICE: PostgreSQL not reachable ({e}); skipping this PostgreSQL test"
                    );
                    return None;
                }
                let name = format!("apex_fleet_{}", uuid::Uuid::new_v4().simple());
                psql(&admin_url, &format!("CREATE DATABASE {name}"))
                    .unwrap_or_else(|e| panic!("create database {name}: {e}"));
                let base = admin_url
                    .rsplit_once('/')
                    .map_or(admin_url.as_str(), |(b, _)| b);
                Some(TestDb {
                    url: format!("{base}/{name}"),
                    pg: Some((admin_url, name)),
                    _dir: None,
                })
            }
        }
    }
}

impl Drop for TestDb {
    fn drop(&mut self) {
        if let Some((admin_url, name)) = &self.pg {
            if let Err(e) = psql(
                admin_url,
                &format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"),
            ) {
                eprintln!("warning: could not drop the test database {name}: {e}");
            }
        }
    }
}

// ---------------------------------------------------------------- processes

/// A child process whose stderr goes to a file; killed when dropped.
struct Proc {
    name: String,
    child: Option<Child>,
}

impl Proc {
    fn pid(&self) -> String {
        self.child
            .as_ref()
            .map(|c| c.id().to_string())
            .unwrap_or_default()
    }

    fn signal(&self, sig: &str) {
        if self.child.is_some() {
            let _ = Command::new("kill")
                .args([&format!("-{sig}"), &self.pid()])
                .status();
        }
    }

    /// `kill -9` and reap.
    fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Exited already? Its status, if so.
    fn exited(&mut self) -> Option<std::process::ExitStatus> {
        self.child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// One coordinator (restartable on the same port and database), its
/// workers, the tokens, and the logs of every process.
struct Fleet {
    // Fields drop in order: the processes go before the database.
    workers: Vec<Proc>,
    coordinator: Option<Proc>,
    /// A second coordinator on the same database (two-coordinator runs).
    second: Option<(Proc, u16)>,
    db: TestDb,
    dir: tempfile::TempDir,
    logs: Vec<(String, PathBuf)>,
    port: u16,
    url: String,
    submitter: String,
    worker_token: String,
    counter: AtomicUsize,
}

impl Fleet {
    fn start(db: TestDb) -> Fleet {
        let port = free_port();
        let mut fleet = Fleet {
            workers: Vec::new(),
            coordinator: None,
            second: None,
            db,
            dir: tempfile::tempdir().expect("temp dir"),
            logs: Vec::new(),
            port,
            url: format!("http://127.0.0.1:{port}"),
            submitter: String::new(),
            worker_token: String::new(),
            counter: AtomicUsize::new(0),
        };
        fleet.start_coordinator();
        fleet.submitter = last_line(&fleet.cli(
            ADMIN,
            &["token", "create", "--team", "fleet", "--role", "submitter"],
        ));
        fleet.worker_token = last_line(&fleet.cli(
            ADMIN,
            &["token", "create", "--team", "fleet", "--role", "worker"],
        ));
        fleet
    }

    fn spawn(&mut self, name: &str, args: &[&str], envs: &[(&str, &str)]) -> Proc {
        let log = self.dir.path().join(format!("{name}.stderr"));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_apex"));
        cmd.args(args)
            .env_remove("APEX_URL")
            .env_remove("APEX_TOKEN")
            .env_remove("APEX_DATABASE_URL")
            .env_remove("APEX_BIND")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(File::create(&log).expect("log file"));
        for (k, v) in envs {
            cmd.env(k, v);
        }
        let child = cmd.spawn().unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        self.logs.push((name.to_owned(), log));
        Proc {
            name: name.to_owned(),
            child: Some(child),
        }
    }

    /// Every process's stderr, for a failure message.
    fn dump(&self) -> String {
        let mut s = String::new();
        for (name, path) in &self.logs {
            let text = std::fs::read_to_string(path).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(40).collect();
            s.push_str(&format!(
                "\n----- {name} stderr (last {} lines) -----\n",
                tail.len()
            ));
            for l in tail.into_iter().rev() {
                s.push_str(l);
                s.push('\n');
            }
        }
        s
    }

    fn fail(&self, msg: &str) -> ! {
        panic!("{msg}\n(database {}){}", self.db.url, self.dump());
    }

    /// Starts `apex serve` on the fleet's port and database; returns once it listens.
    fn start_coordinator(&mut self) {
        assert!(self.coordinator.is_none());
        let proc = self.launch_coordinator(self.port);
        self.coordinator = Some(proc);
    }

    /// Starts a second `apex serve` on the same database, on a port of its own.
    fn start_second_coordinator(&mut self) -> String {
        let port = free_port();
        let proc = self.launch_coordinator(port);
        self.second = Some((proc, port));
        format!("http://127.0.0.1:{port}")
    }

    /// `apex serve` on `port` and the fleet's database, once it listens.
    fn launch_coordinator(&mut self, port: u16) -> Proc {
        let n = self
            .logs
            .iter()
            .filter(|(n, _)| n.starts_with("coordinator"))
            .count()
            + 1;
        let bind = format!("127.0.0.1:{port}");
        let db = self.db.url.clone();
        let mut proc = self.spawn(
            &format!("coordinator-{n}"),
            &[
                "serve",
                "--database",
                &db,
                "--bind",
                &bind,
                "--lease-ms",
                LEASE_MS,
                "--heartbeat-ms",
                HEARTBEAT_MS,
            ],
            &[("APEX_ADMIN_TOKEN", ADMIN)],
        );
        let start = Instant::now();
        while !common::is_ready(([127, 0, 0, 1], port).into()) {
            if let Some(status) = proc.exited() {
                drop(proc);
                self.fail(&format!(
                    "the coordinator exited before it was ready: {status}"
                ));
            }
            if start.elapsed() > Duration::from_secs(30) {
                drop(proc);
                self.fail("the coordinator is not ready after 30 s");
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        // The port was found by binding port 0 and letting it go: if another
        // test took it meanwhile, our coordinator cannot bind and exits while
        // the other one answers. Say so plainly rather than talk to a stranger.
        std::thread::sleep(Duration::from_millis(200));
        if let Some(status) = proc.exited() {
            drop(proc);
            self.fail(&format!(
                "the coordinator exited after its port answered (port taken by another process?): {status}"
            ));
        }
        proc
    }

    fn kill9_coordinator(&mut self) {
        if let Some(mut c) = self.coordinator.take() {
            c.kill9();
        }
    }

    fn spawn_worker(&mut self) -> Proc {
        let url = self.url.clone();
        self.spawn_worker_at(&url)
    }

    fn spawn_worker_at(&mut self, url: &str) -> Proc {
        let name = format!("worker-{}", self.logs.len());
        let url = url.to_owned();
        let token = self.worker_token.clone();
        self.spawn(
            &name,
            &[
                "worker",
                "--coordinator",
                &url,
                "--token",
                &token,
                "--threads",
                "1",
                "--batch",
                "4",
                "--lease-wait-ms",
                "500",
                "--name",
                &name,
            ],
            &[],
        )
    }

    fn add_workers(&mut self, n: usize) {
        for _ in 0..n {
            let w = self.spawn_worker();
            self.workers.push(w);
        }
    }

    /// Runs a client command (bounded); its stdout, or a failure with every log.
    fn cli(&self, token: &str, args: &[&str]) -> String {
        let k = self.counter.fetch_add(1, Ordering::Relaxed);
        let out_path = self.dir.path().join(format!("cli-{k}.out"));
        let err_path = self.dir.path().join(format!("cli-{k}.err"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_apex"))
            .args(args)
            .env("APEX_URL", &self.url)
            .env("APEX_TOKEN", token)
            .stdin(Stdio::null())
            .stdout(File::create(&out_path).unwrap())
            .stderr(File::create(&err_path).unwrap())
            .spawn()
            .unwrap();
        let start = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break s;
            }
            if start.elapsed() > CLI_LIMIT {
                let _ = child.kill();
                let _ = child.wait();
                self.fail(&format!(
                    "`apex {}` took more than {CLI_LIMIT:?}",
                    args.join(" ")
                ));
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let out = std::fs::read_to_string(&out_path).unwrap_or_default();
        if !status.success() {
            let err = std::fs::read_to_string(&err_path).unwrap_or_default();
            self.fail(&format!(
                "`apex {}` failed ({status}):\n{out}\n{err}",
                args.join(" ")
            ));
        }
        out
    }

    fn submit(&self, job: &str) -> String {
        let k = self.counter.fetch_add(1, Ordering::Relaxed);
        let file = self.dir.path().join(format!("job-{k}.json"));
        std::fs::write(&file, job).unwrap();
        let id = last_line(&self.cli(&self.submitter, &["job", "submit", file.to_str().unwrap()]));
        if uuid::Uuid::parse_str(&id).is_err() {
            self.fail(&format!("not a job id: {id:?}"));
        }
        id
    }

    fn show(&self, id: &str) -> serde_json::Value {
        let text = self.cli(&self.submitter, &["job", "show", id, "--json"]);
        serde_json::from_str(&text)
            .unwrap_or_else(|e| self.fail(&format!("job show --json: {e}: {text}")))
    }

    /// Waits until the job is running and has evaluations, not yet done.
    fn wait_mid_job(&self, id: &str) {
        let start = Instant::now();
        loop {
            let v = self.show(id);
            if v["evaluations"].as_u64().unwrap_or(0) > 0 && v["status"] == "running" {
                return;
            }
            if v["status"] != "running" && v["status"] != "queued" {
                self.fail(&format!("expected the job mid-way, it is: {v}"));
            }
            if start.elapsed() > JOB_LIMIT {
                self.fail(&format!("no progress in {JOB_LIMIT:?}: {v}"));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits for the job's end; answers its JSON view (status `completed`).
    fn wait_completed(&self, id: &str) -> serde_json::Value {
        let start = Instant::now();
        loop {
            let v = self.show(id);
            match v["status"].as_str() {
                Some("completed") => return v,
                Some("running") | Some("queued") => {}
                _ => self.fail(&format!("the job did not complete: {v}")),
            }
            if start.elapsed() > JOB_LIMIT {
                self.fail(&format!("the job is not done after {JOB_LIMIT:?}: {v}"));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    fn front_csv(&self, id: &str) -> String {
        self.cli(&self.submitter, &["job", "front", id, "--csv"])
    }

    /// A GET over plain HTTP/1.0 (bounded); the whole answer, headers included.
    fn http_get(&self, path: &str, token: Option<&str>) -> Option<String> {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", self.port)).ok()?;
        s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
        s.set_write_timeout(Some(Duration::from_secs(5))).ok()?;
        let auth = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
        let req =
            format!("GET {path} HTTP/1.0\r\nHost: 127.0.0.1\r\n{auth}Connection: close\r\n\r\n");
        s.write_all(req.as_bytes()).ok()?;
        let mut answer = String::new();
        s.read_to_string(&mut answer).ok()?;
        Some(answer)
    }

    /// One gauge or counter of `/metrics`.
    fn metric(&self, name: &str) -> Option<u64> {
        self.http_get("/metrics", None)?
            .lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.trim().parse().ok())
    }

    /// How many registered workers had results accepted.
    fn contributing_workers(&self) -> usize {
        let answer = self
            .http_get("/api/v1/workers", Some(&self.submitter))
            .unwrap_or_default();
        let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
        let workers: serde_json::Value = serde_json::from_str(body)
            .unwrap_or_else(|e| self.fail(&format!("GET /api/v1/workers: {e}: {answer}")));
        workers.as_array().map_or(0, |a| {
            a.iter()
                .filter(|w| w["evaluations"].as_u64().unwrap_or(0) > 0)
                .count()
        })
    }
}

/// What a worker says of its work when it stops.
#[derive(Debug, Default, Clone, Copy)]
struct WorkerTally {
    evaluations: u64,
    accepted: u64,
    refused: u64,
}

impl Fleet {
    /// Stops every worker with SIGTERM and adds up the tallies they print
    /// ("worker stopped: L leases, E evaluations, A results accepted, R
    /// reports refused, …").
    fn stop_workers_and_tally(&mut self) -> WorkerTally {
        for w in &self.workers {
            w.signal("TERM");
        }
        let start = Instant::now();
        for w in &mut self.workers {
            while w.exited().is_none() {
                if start.elapsed() > Duration::from_secs(30) {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        let mut total = WorkerTally::default();
        let mut found = 0;
        for (name, path) in &self.logs {
            if !name.starts_with("worker") {
                continue;
            }
            let text = std::fs::read_to_string(path).unwrap_or_default();
            let Some(line) = text.lines().find(|l| l.starts_with("worker stopped:")) else {
                continue;
            };
            found += 1;
            let number_before = |what: &str| -> u64 {
                line.split(',')
                    .find(|part| part.trim_end().ends_with(what))
                    .and_then(|part| part.split_whitespace().rev().nth(what.split(' ').count()))
                    .and_then(|n| n.parse().ok())
                    .unwrap_or(0)
            };
            total.evaluations += number_before("evaluations");
            total.accepted += number_before("results accepted");
            total.refused += number_before("reports refused");
        }
        if found != self.workers.len() {
            self.fail(&format!(
                "{found} of {} workers printed their tally on SIGTERM",
                self.workers.len()
            ));
        }
        total
    }

    /// The job's history (`GET /api/v1/jobs/{id}/history`).
    fn history(&self, id: &str) -> serde_json::Value {
        let answer = self
            .http_get(&format!("/api/v1/jobs/{id}/history"), Some(&self.submitter))
            .unwrap_or_default();
        let body = answer.split_once("\r\n\r\n").map_or("", |(_, b)| b);
        serde_json::from_str(body)
            .unwrap_or_else(|e| self.fail(&format!("GET history: {e}: {answer}")))
    }
}

fn last_line(s: &str) -> String {
    s.lines().last().unwrap_or_default().trim().to_string()
}

// ---------------------------------------------------------------- scenarios

#[derive(Clone, Copy, Debug)]
enum Scenario {
    OneWorker,
    FourWorkers,
    WorkerKilled,
    CoordinatorKilled,
    /// Two coordinators on one database, two workers at each.
    TwoCoordinators,
}

/// Runs the ZDT1 job through a fresh fleet on a fresh database; answers its
/// final front as CSV (`None`: PostgreSQL skipped).
fn run_zdt1(engine: Engine, scenario: Scenario) -> Option<String> {
    let db = TestDb::fresh(engine)?;
    let began = Instant::now();
    let mut fleet = Fleet::start(db);
    if let Scenario::FourWorkers = scenario {
        // All four wait for work before the job arrives, so that they share it.
        fleet.add_workers(4);
        let start = Instant::now();
        while fleet.metric("apex_workers_alive").unwrap_or(0) < 4 {
            if start.elapsed() > Duration::from_secs(30) {
                fleet.fail("the four workers did not register in 30 s");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
    let id = fleet.submit(ZDT1_JOB);
    match scenario {
        Scenario::TwoCoordinators => {
            let a = fleet.url.clone();
            let b = fleet.start_second_coordinator();
            for url in [&a, &b, &a, &b] {
                let w = fleet.spawn_worker_at(url);
                fleet.workers.push(w);
            }
        }
        Scenario::OneWorker => fleet.add_workers(1),
        Scenario::FourWorkers => {}
        Scenario::WorkerKilled => kill_a_worker_holding_a_lease(&mut fleet, &id),
        Scenario::CoordinatorKilled => {
            fleet.add_workers(2);
            fleet.wait_mid_job(&id);
            // Freeze the workers so that the kill is surely mid-job.
            for w in &fleet.workers {
                w.signal("STOP");
            }
            let before = fleet.show(&id);
            if before["status"] != "running"
                || before["evaluations"] == before["budget_evaluations"]
            {
                fleet.fail(&format!(
                    "the job ended before the coordinator could be killed: {before}"
                ));
            }
            fleet.kill9_coordinator();
            std::thread::sleep(Duration::from_millis(300));
            fleet.start_coordinator();
            let after = fleet.show(&id);
            if after["status"] != "running" {
                fleet.fail(&format!(
                    "after the restart the job is not running: {after}"
                ));
            }
            for w in &fleet.workers {
                w.signal("CONT");
            }
        }
    }
    let job = fleet.wait_completed(&id);
    if job["evaluations"] != job["budget_evaluations"] || job["generation"] != 15 {
        fleet.fail(&format!("{scenario:?}: unexpected final counts: {job}"));
    }
    if let Some(dead) = fleet.workers.iter_mut().find_map(|w| {
        let name = w.name.clone();
        w.exited().map(|s| (name, s))
    }) {
        fleet.fail(&format!(
            "{scenario:?}: {} exited early: {}",
            dead.0, dead.1
        ));
    }
    if let Scenario::TwoCoordinators = scenario {
        check_two_coordinators(&mut fleet, &id, &job);
    }
    if let Scenario::FourWorkers = scenario {
        let n = fleet.contributing_workers();
        if n < 2 {
            fleet.fail(&format!("only {n} of the four workers evaluated anything"));
        }
        eprintln!("{engine:?}/{scenario:?}: {n} workers contributed");
    }
    let csv = fleet.front_csv(&id);
    let header = csv.lines().next().unwrap_or_default();
    if !header.starts_with("f1,f2,") || csv.lines().count() < 2 {
        fleet.fail(&format!("{scenario:?}: unexpected front:\n{csv}"));
    }
    eprintln!(
        "{engine:?}/{scenario:?}: {} front rows in {:.1} s",
        csv.lines().count() - 1,
        began.elapsed().as_secs_f64()
    );
    Some(csv)
}

/// Two coordinators shared the work: each generation was advanced once
/// (one history row per generation, in order, and exactly the budget told),
/// no candidate was evaluated under two live leases (every evaluation any
/// worker made was accepted, none refused, and they add up to the job's
/// evaluations), and both coordinators' workers contributed.
fn check_two_coordinators(fleet: &mut Fleet, id: &str, job: &serde_json::Value) {
    let history = fleet.history(id);
    let generations: Vec<u64> = history
        .as_array()
        .map(|rows| {
            rows.iter()
                .filter_map(|r| r["generation"].as_u64())
                .collect()
        })
        .unwrap_or_default();
    let expected: Vec<u64> = (1..=15).collect();
    let starts_at_zero: Vec<u64> = (0..=15).collect();
    if generations != expected && generations != starts_at_zero {
        fleet.fail(&format!(
            "history generations are not each advanced once: {generations:?}"
        ));
    }
    let n = fleet.contributing_workers();
    if n < 2 {
        fleet.fail(&format!("only {n} of the four workers evaluated anything"));
    }
    let tally = fleet.stop_workers_and_tally();
    let told = job["evaluations"].as_u64().unwrap_or(0);
    if tally.refused != 0 || tally.evaluations != tally.accepted || tally.accepted != told {
        fleet.fail(&format!(
            "a candidate was evaluated twice or lost: {tally:?}, the job told {told}"
        ));
    }
    eprintln!("two coordinators: {n} workers contributed, {tally:?}, history {generations:?}");
}

/// The only worker is frozen (SIGSTOP) until the coordinator shows a leased
/// candidate — necessarily its lease — then `kill -9`ed; two fresh workers
/// must wait for that lease to run out and redo it.
fn kill_a_worker_holding_a_lease(fleet: &mut Fleet, id: &str) {
    let mut victim = fleet.spawn_worker();
    fleet.wait_mid_job(id);
    let start = Instant::now();
    loop {
        victim.signal("STOP");
        let frozen = Instant::now();
        // Leased for 250 ms on end while frozen: not a report still in flight.
        let mut held = false;
        let mut since: Option<Instant> = None;
        while frozen.elapsed() < Duration::from_millis(800) {
            if fleet.metric("apex_candidates_leased").unwrap_or(0) > 0 {
                let t0 = *since.get_or_insert_with(Instant::now);
                if t0.elapsed() >= Duration::from_millis(250) {
                    held = true;
                    break;
                }
            } else {
                since = None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if held {
            break;
        }
        victim.signal("CONT");
        let v = fleet.show(id);
        if v["status"] != "running" {
            victim.kill9();
            fleet.fail(&format!(
                "the job ended before a worker could be killed: {v}"
            ));
        }
        if start.elapsed() > JOB_LIMIT {
            victim.kill9();
            fleet.fail("never caught the worker holding a lease");
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    let expired_before = fleet.metric("apex_leases_expired_total").unwrap_or(0);
    // kill -9 while frozen with a lease: no report, no release.
    victim.kill9();
    fleet.add_workers(2);
    let job = fleet.wait_completed(id);
    let expired = fleet.metric("apex_leases_expired_total").unwrap_or(0);
    if expired <= expired_before {
        fleet.fail(&format!(
            "the killed worker's lease never expired ({expired_before} -> {expired}): {job}"
        ));
    }
}

// ---------------------------------------------------------------- tests

static SQLITE_REFERENCE: OnceLock<Option<String>> = OnceLock::new();
static POSTGRES_REFERENCE: OnceLock<Option<String>> = OnceLock::new();

/// The front with one worker on a fresh database, computed once per engine.
fn reference(engine: Engine) -> Option<String> {
    let cell = match engine {
        Engine::Sqlite => &SQLITE_REFERENCE,
        Engine::Postgres => &POSTGRES_REFERENCE,
    };
    cell.get_or_init(|| run_zdt1(engine, Scenario::OneWorker))
        .clone()
}

fn assert_same_front(engine: Engine, scenario: Scenario) {
    let Some(expected) = reference(engine) else {
        return;
    };
    let Some(got) = run_zdt1(engine, scenario) else {
        return;
    };
    assert!(
        got == expected,
        "{engine:?}/{scenario:?}: the front differs from the one-worker front\n\
         --- one worker ---\n{expected}\n--- {scenario:?} ---\n{got}"
    );
}

macro_rules! fleet_tests {
    ($engine:expr, $one:ident, $four:ident, $worker:ident, $coord:ident) => {
        #[test]
        fn $one() {
            assert_same_front($engine, Scenario::OneWorker);
        }

        #[test]
        fn $four() {
            assert_same_front($engine, Scenario::FourWorkers);
        }

        #[test]
        fn $worker() {
            assert_same_front($engine, Scenario::WorkerKilled);
        }

        #[test]
        fn $coord() {
            assert_same_front($engine, Scenario::CoordinatorKilled);
        }
    };
}

fleet_tests!(
    Engine::Sqlite,
    sqlite_one_worker_again_gives_the_same_front,
    sqlite_four_workers_give_the_one_worker_front,
    sqlite_a_worker_killed_holding_a_lease_changes_nothing,
    sqlite_a_coordinator_killed_and_restarted_changes_nothing
);

fleet_tests!(
    Engine::Postgres,
    postgres_one_worker_again_gives_the_same_front,
    postgres_four_workers_give_the_one_worker_front,
    postgres_a_worker_killed_holding_a_lease_changes_nothing,
    postgres_a_coordinator_killed_and_restarted_changes_nothing
);

#[test]
fn postgres_two_coordinators_give_the_one_worker_front() {
    assert_same_front(Engine::Postgres, Scenario::TwoCoordinators);
}

#[test]
fn sqlite_and_postgres_give_the_same_front() {
    let Some(pg) = reference(Engine::Postgres) else {
        return;
    };
    let sqlite = reference(Engine::Sqlite).expect("sqlite");
    assert!(
        sqlite == pg,
        "SQLite and PostgreSQL fronts differ\n--- SQLite ---\n{sqlite}\n--- PostgreSQL ---\n{pg}"
    );
}

#[test]
fn postgres_a_corner_job_runs_to_completion() {
    let Some(db) = TestDb::fresh(Engine::Postgres) else {
        return;
    };
    let mut fleet = Fleet::start(db);
    let id = fleet.submit(CORNER_JOB);
    fleet.add_workers(2);
    let job = fleet.wait_completed(&id);
    if job["objective_names"] != serde_json::json!(["w1", "w2"]) {
        fleet.fail(&format!("objective names: {job}"));
    }
    let csv = fleet.front_csv(&id);
    let header = csv.lines().next().unwrap_or_default();
    if !header.starts_with("w1,w2") || csv.lines().count() < 2 {
        fleet.fail(&format!("unexpected corner front:\n{csv}"));
    }
}

//! `apex up` as a user runs it: one per data folder, one worker identity
//! across restarts, a clean stop that deregisters the in-process workers,
//! prints its stop lines even when stdout's reader is gone, and leaves the
//! SQLite WAL checkpointed.

#![cfg(unix)]

mod common;

use std::io::{BufRead, BufReader};
use std::net::SocketAddr;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{free_port, http_get, wait_listening, Proc};

const APEX: &str = env!("CARGO_BIN_EXE_apex");

fn up_command(data: &Path, port: u16) -> Command {
    let mut cmd = Command::new(APEX);
    cmd.args(["up", "--threads", "1", "--data"])
        .arg(data)
        .args(["--bind", &format!("127.0.0.1:{port}")])
        .env_remove("APEX_ADMIN_TOKEN")
        .env_remove("APEX_BIND");
    cmd
}

fn start_up(name: &str, data: &Path, logs: &Path) -> (Proc, SocketAddr) {
    let port = free_port();
    let addr: SocketAddr = ([127, 0, 0, 1], port).into();
    let mut proc = Proc::spawn(
        name,
        up_command(data, port),
        &logs.join(format!("{name}.log")),
    );
    if let Err(e) = wait_listening(&mut proc, addr, Duration::from_secs(60)) {
        panic!("{e}{}", proc.log_tail(30));
    }
    (proc, addr)
}

fn token(data: &Path) -> String {
    std::fs::read_to_string(data.join("admin-token"))
        .expect("DIR/admin-token")
        .trim()
        .to_owned()
}

/// The workers `GET /api/v1/workers` lists, as JSON.
fn workers(addr: SocketAddr, token: &str) -> Vec<serde_json::Value> {
    let (status, body) = http_get(addr, "/api/v1/workers", Some(token)).expect("GET /workers");
    assert_eq!(status, 200, "{body}");
    serde_json::from_str(&body).expect("a JSON list")
}

/// Waits until the list has `n` workers; returns it.
fn wait_workers(addr: SocketAddr, token: &str, n: usize) -> Vec<serde_json::Value> {
    let start = Instant::now();
    loop {
        let w = workers(addr, token);
        if w.len() == n {
            return w;
        }
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "expected {n} workers, have {w:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn interrupt_and_wait(proc: &mut Proc) -> std::process::ExitStatus {
    proc.signal("INT");
    proc.wait_exit(Duration::from_secs(60))
        .unwrap_or_else(|| panic!("apex up did not stop on SIGINT{}", proc.log_tail(30)))
}

#[test]
fn a_second_apex_up_on_the_same_folder_says_so_and_exits_2() {
    let dir = tempfile::tempdir().expect("temp dir");
    let data = dir.path().join("data");
    let (mut first, _) = start_up("first", &data, dir.path());
    let out = up_command(&data, free_port())
        .stdin(Stdio::null())
        .output()
        .expect("run the second apex up");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("in use by another `apex up`")
            && err.contains(&format!("process {}", first.pid().expect("pid"))),
        "{err}"
    );
    assert!(first.exited().is_none(), "the first one stopped");
    assert!(interrupt_and_wait(&mut first).success());
    // The lock went with the process: the folder is free again.
    let (mut again, _) = start_up("again", &data, dir.path());
    assert!(interrupt_and_wait(&mut again).success());
}

#[test]
fn restarts_keep_one_worker_identity_and_a_clean_stop_deregisters() {
    let dir = tempfile::tempdir().expect("temp dir");
    let data = dir.path().join("data");
    let (mut up, addr) = start_up("up-1", &data, dir.path());
    let admin = token(&data);
    let first = wait_workers(addr, &admin, 1);
    let id = first[0]["id"].as_str().expect("worker id").to_owned();
    assert_eq!(
        std::fs::read_to_string(data.join("worker-id"))
            .expect("DIR/worker-id")
            .trim(),
        id
    );
    // Killed, not stopped: no deregistration; the restart is the same worker.
    up.kill9();
    let (mut up, addr) = start_up("up-2", &data, dir.path());
    let again = wait_workers(addr, &admin, 1);
    assert_eq!(again[0]["id"].as_str(), Some(id.as_str()), "{again:?}");
    assert_eq!(again[0]["alive"], true, "{again:?}");
    // A clean stop takes the worker off the list.
    assert!(interrupt_and_wait(&mut up).success());
    let log = up.log_text();
    assert!(log.contains("deregistered"), "{log}");
    let serve_port = free_port();
    let serve_addr: SocketAddr = ([127, 0, 0, 1], serve_port).into();
    let mut cmd = Command::new(APEX);
    cmd.args(["serve", "--bind", &serve_addr.to_string(), "--database"])
        .arg(format!(
            "sqlite://{}?mode=rwc",
            data.join("apex.db").display()
        ))
        .env("APEX_ADMIN_TOKEN", &admin);
    let mut serve = Proc::spawn("serve", cmd, &dir.path().join("serve.log"));
    if let Err(e) = wait_listening(&mut serve, serve_addr, Duration::from_secs(30)) {
        panic!("{e}{}", serve.log_tail(30));
    }
    assert_eq!(workers(serve_addr, &admin), Vec::<serde_json::Value>::new());
}

#[test]
fn ctrl_c_with_stdout_gone_still_prints_the_stop_lines_and_checkpoints_the_wal() {
    let dir = tempfile::tempdir().expect("temp dir");
    let data = dir.path().join("data");
    let port = free_port();
    let log = dir.path().join("up.log");
    // stdout into a pipe whose reader goes away, as `apex up | tee` when
    // Ctrl-C ends tee too.
    let mut child = up_command(&data, port)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("spawn apex up");
    let stdout = child.stdout.take().expect("stdout");
    let mut lines = BufReader::new(stdout).lines();
    let first = lines.next().expect("a banner line").expect("read");
    assert_eq!(first, "Apex is up.");
    drop(lines);
    let addr: SocketAddr = ([127, 0, 0, 1], port).into();
    let (status, _) = http_get(addr, "/readyz", None).expect("ready");
    assert_eq!(status, 200);
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let start = Instant::now();
    let exit = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "apex up did not stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let err = std::fs::read_to_string(&log).expect("log");
    assert!(exit.success(), "{exit:?}\n{err}");
    assert!(
        err.contains("workers stopped:") && err.contains("apex up stopped"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    // One whole file: the WAL folded back.
    let wal = data.join("apex.db-wal");
    let wal_len = std::fs::metadata(&wal).map_or(0, |m| m.len());
    assert_eq!(
        wal_len,
        0,
        "{} is {wal_len} bytes after a clean stop",
        wal.display()
    );
}

#[test]
fn ctrl_c_with_stdout_and_stderr_gone_still_stops_cleanly() {
    // `apex up 2>&1 | tee log`, tee ended by the same Ctrl-C: nothing can be
    // printed any more, and the stop must still run to the end.
    let dir = tempfile::tempdir().expect("temp dir");
    let data = dir.path().join("data");
    let port = free_port();
    let mut child = up_command(&data, port)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn apex up");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    assert_eq!(lines.next().expect("a line").expect("read"), "Apex is up.");
    drop(lines);
    drop(child.stderr.take());
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let start = Instant::now();
    let exit = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "apex up did not stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(exit.success(), "{exit:?}");
    let wal = data.join("apex.db-wal");
    assert_eq!(std::fs::metadata(&wal).map_or(0, |m| m.len()), 0);
}

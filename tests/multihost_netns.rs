//! A real multi-host run on one machine: Linux network namespaces joined by
//! veth pairs to a bridge in the root namespace, one namespace per host.
//!
//! ```text
//!  root namespace: bridge 10.213.N.1 ── TCP relay ──► PostgreSQL 127.0.0.1:5432
//!     │ veth          │ veth          │ veth      │ veth      │ veth
//!  coord-a .10     coord-b .11      w1 .21      w2 .22      w3 .23
//! ```
//!
//! PostgreSQL listens on 127.0.0.1 of the root namespace only, so the test
//! relays the bridge address to it (a thread per connection).
//!
//! 1. **A link cut.** One coordinator, three workers. Mid-job, while the
//!    worker in `w1` holds a lease, its link goes down (`ip link set … down`):
//!    its lease expires, the other two finish the job, and the front is
//!    bit-identical to a single-host run (one worker, no namespaces, its own
//!    fresh database). The link comes back: the worker (which ran all along)
//!    has its late report refused and takes new leases; the database shows no
//!    result counted twice.
//! 2. **A coordinator stopped.** Two coordinators on one database, the workers
//!    given both URLs. Mid-job the first coordinator gets SIGTERM: the workers
//!    fail over to the second and the job completes with the same front.
//!
//! 3. **A lap on two worker hosts.** One coordinator, workers in `w1` and
//!    `w2`: a lap of three sections submitted with `apex lap submit` gives the
//!    same lap, section by section, as `apex lap optimize` on one host.
//!
//! The namespaces, links and processes are removed by guards, also when the
//! test fails; left-overs of earlier runs that died are removed at start.
//! Without the rights to create namespaces the test is skipped with a notice,
//! except with `CI=true`, where it fails (as it does without PostgreSQL).

#![cfg(target_os = "linux")]

mod common;

use std::fs::File;
use std::io::{Read, Write};
use std::net::{Ipv4Addr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::{http_get, in_ci, metric, now_ms, wait_listening, PgDb, Proc};

const APEX: &str = env!("CARGO_BIN_EXE_apex");
const ADMIN: &str = "netns-admin-token-0123456789abcdef01234567";
/// The coordinators' fleet-wide worker token (`APEX_WORKER_TOKEN`).
const WORKER_TOKEN: &str = "netns-fleet-worker-token-0123456789abcdef0123";
/// Short, so that the cut-off worker's lease runs out quickly.
const LEASE_MS: &str = "1500";
const HEARTBEAT_MS: &str = "300";
const PORT: u16 = 8080;
/// The corner problem: each evaluation is a real manoeuvre, so a worker
/// spends most of its time holding a lease. 4 leases of 8 per generation.
const JOB: &str = r#"{"name": "netns", "problem": {"name": "corner"}, "algorithm": {"population": 32, "generations": 24, "seed": 7}}"#;
const BATCH: &str = "8";
const JOB_LIMIT: Duration = Duration::from_secs(90);
const CLI_LIMIT: Duration = Duration::from_secs(30);

// ---------------------------------------------------------------- ip

fn ip(args: &[&str]) -> Result<String, String> {
    let out = Command::new("ip")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run ip: {e}"))?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!(
            "`ip {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

const NS_PREFIX: &str = "apexnt";
const BRIDGE_PREFIX: &str = "axb";
const VETH_PREFIX: &str = "axv";

/// Whether `pid` is a live run of this test (not a recycled pid).
fn run_alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .is_ok_and(|c| c.trim().starts_with("multihost_netns"))
}

fn leading_pid(s: &str) -> Option<u32> {
    let digits: String = s.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

/// Removes the namespaces and links of earlier runs whose process is gone.
fn remove_stale() {
    let me = std::process::id();
    for line in ip(&["netns", "list"]).unwrap_or_default().lines() {
        let name = line.split_whitespace().next().unwrap_or_default();
        if let Some(pid) = name.strip_prefix(NS_PREFIX).and_then(leading_pid) {
            if pid != me && !run_alive(pid) {
                // Its processes outlived the run that started them.
                for p in ip(&["netns", "pids", name])
                    .unwrap_or_default()
                    .split_whitespace()
                {
                    let _ = Command::new("kill").args(["-9", p]).status();
                }
                eprintln!("removing the stale namespace {name}");
                let _ = ip(&["netns", "del", name]);
            }
        }
    }
    for line in ip(&["-o", "link", "show"]).unwrap_or_default().lines() {
        // "12: axb1234: <…" or "13: axv1234h2@if5: <…"
        let Some(name) = line
            .split(": ")
            .nth(1)
            .map(|n| n.split('@').next().unwrap_or(n))
        else {
            continue;
        };
        let pid = name
            .strip_prefix(BRIDGE_PREFIX)
            .or_else(|| name.strip_prefix(VETH_PREFIX))
            .and_then(leading_pid);
        if let Some(pid) = pid {
            if pid != me && !run_alive(pid) {
                eprintln!("removing the stale link {name}");
                let _ = ip(&["link", "del", name]);
            }
        }
    }
}

/// Drops the databases of earlier runs that died (named `apex_netns_*_PID_*`).
fn remove_stale_databases() {
    let admin = common::postgres_admin_url();
    let names = common::psql(
        &admin,
        "SELECT datname FROM pg_database WHERE datname LIKE 'apex_netns_%'",
    )
    .unwrap_or_default();
    for name in names.lines().map(str::trim) {
        let pid = name.split('_').find_map(|part| part.parse::<u32>().ok());
        if pid.is_some_and(|p| p != std::process::id() && !run_alive(p)) {
            eprintln!("dropping the stale database {name}");
            let _ = common::psql(
                &admin,
                &format!("DROP DATABASE IF EXISTS {name} WITH (FORCE)"),
            );
        }
    }
}

/// One host: a namespace with one veth to the bridge.
struct Host {
    role: &'static str,
    ns: String,
    /// The root-namespace end (the one that is cut).
    veth: String,
    addr: Ipv4Addr,
}

/// The whole network; removed when dropped.
struct Net {
    bridge: String,
    gateway: Ipv4Addr,
    hosts: Vec<Host>,
    made_ns: Vec<String>,
    made_links: Vec<String>,
}

impl Net {
    fn host(&self, role: &str) -> &Host {
        self.hosts
            .iter()
            .find(|h| h.role == role)
            .unwrap_or_else(|| panic!("no host {role}"))
    }

    /// Builds the bridge and the hosts. `Err` names the first step that failed.
    fn create(roles: &[(&'static str, u8)]) -> Result<Net, String> {
        remove_stale();
        let pid = std::process::id();
        let used = ip(&["-4", "-o", "addr", "show"])?;
        let subnet = (0..200u32)
            .map(|k| 20 + (pid + k) % 200)
            .find(|n| !used.contains(&format!("10.213.{n}.")))
            .ok_or("no free 10.213.N.0/24 subnet")? as u8;
        let mut net = Net {
            bridge: format!("{BRIDGE_PREFIX}{pid}"),
            gateway: Ipv4Addr::new(10, 213, subnet, 1),
            hosts: Vec::new(),
            made_ns: Vec::new(),
            made_links: Vec::new(),
        };
        let br = net.bridge.clone();
        ip(&["link", "add", &br, "type", "bridge"])?;
        net.made_links.push(br.clone());
        ip(&["addr", "add", &format!("{}/24", net.gateway), "dev", &br])?;
        ip(&["link", "set", &br, "up"])?;
        for (i, (role, last)) in roles.iter().enumerate() {
            let ns = format!("{NS_PREFIX}{pid}-{role}");
            let veth = format!("{VETH_PREFIX}{pid}h{i}");
            let peer = format!("axp{pid}h{i}");
            let addr = Ipv4Addr::new(10, 213, subnet, *last);
            ip(&["netns", "add", &ns])?;
            net.made_ns.push(ns.clone());
            ip(&["link", "add", &veth, "type", "veth", "peer", "name", &peer])?;
            net.made_links.push(veth.clone());
            ip(&["link", "set", &peer, "netns", &ns])?;
            ip(&["link", "set", &veth, "master", &br])?;
            ip(&["link", "set", &veth, "up"])?;
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
            ip(&[
                "-n",
                &ns,
                "addr",
                "add",
                &format!("{addr}/24"),
                "dev",
                &peer,
            ])?;
            ip(&["-n", &ns, "link", "set", &peer, "up"])?;
            net.hosts.push(Host {
                role,
                ns,
                veth,
                addr,
            });
        }
        Ok(net)
    }

    fn set_link(&self, role: &str, up: bool) {
        let h = self.host(role);
        ip(&["link", "set", &h.veth, if up { "up" } else { "down" }])
            .unwrap_or_else(|e| panic!("{e}"));
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for ns in self.made_ns.iter().rev() {
            if let Err(e) = ip(&["netns", "del", ns]) {
                eprintln!("warning: {e}");
            }
        }
        // The veths went with their namespaces; the bridge is left.
        for link in self.made_links.iter().rev() {
            let _ = ip(&["link", "del", link]);
        }
    }
}

// ---------------------------------------------------------------- relay

/// Forwards connections to one address on to another, a thread per direction.
struct Relay {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Relay {
    fn start(listen: Ipv4Addr, target: SocketAddr) -> Relay {
        let listener = TcpListener::bind((listen, 0)).expect("bind the relay");
        let addr = listener.local_addr().expect("relay address");
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let thread = std::thread::spawn(move || {
            for conn in listener.incoming() {
                if flag.load(Ordering::SeqCst) {
                    break;
                }
                let Ok(inbound) = conn else { continue };
                let Ok(outbound) = TcpStream::connect(target) else {
                    let _ = inbound.shutdown(Shutdown::Both);
                    continue;
                };
                pipe(&inbound, &outbound);
                pipe(&outbound, &inbound);
            }
        });
        Relay {
            addr,
            stop,
            thread: Some(thread),
        }
    }
}

/// Copies `from` into `to` on a thread until either side closes.
fn pipe(from: &TcpStream, to: &TcpStream) {
    let (Ok(mut from), Ok(mut to)) = (from.try_clone(), to.try_clone()) else {
        return;
    };
    std::thread::spawn(move || {
        let mut buf = [0u8; 16 * 1024];
        loop {
            match from.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => {
                    if to.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
            }
        }
        let _ = to.shutdown(Shutdown::Write);
        let _ = from.shutdown(Shutdown::Read);
    });
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        // Wake the accept loop.
        let _ = TcpStream::connect_timeout(&self.addr, Duration::from_secs(1));
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

// ---------------------------------------------------------------- a cluster

/// The processes of one scenario, their logs, the client's view.
struct Cluster<'a> {
    // Fields drop in order: processes first.
    procs: Vec<Proc>,
    db: &'a PgDb,
    dir: tempfile::TempDir,
    /// Where the client commands go.
    client: SocketAddr,
    submitter: String,
    counter: AtomicUsize,
}

impl<'a> Cluster<'a> {
    fn new(db: &'a PgDb) -> Cluster<'a> {
        Cluster {
            procs: Vec::new(),
            db,
            dir: tempfile::tempdir().expect("temp dir"),
            client: SocketAddr::from(([127, 0, 0, 1], 0)),
            submitter: String::new(),
            counter: AtomicUsize::new(0),
        }
    }

    fn fail(&self, msg: &str) -> ! {
        let mut logs = String::new();
        for p in &self.procs {
            logs.push_str(&p.log_tail(30));
        }
        panic!("{msg}\n(database {}){logs}", self.db.url);
    }

    fn proc(&mut self, name: &str) -> &mut Proc {
        let i = self
            .procs
            .iter()
            .position(|p| p.name == name)
            .unwrap_or_else(|| panic!("no process {name}"));
        &mut self.procs[i]
    }

    /// Spawns `apex args…`, in namespace `ns` when given.
    fn spawn(&mut self, name: &str, ns: Option<&str>, args: &[&str]) {
        let mut cmd = match ns {
            Some(ns) => {
                let mut c = Command::new("ip");
                c.args(["netns", "exec", ns, APEX]);
                c
            }
            None => Command::new(APEX),
        };
        cmd.args(args)
            .env_remove("APEX_URL")
            .env_remove("APEX_TOKEN")
            .env_remove("APEX_DATABASE_URL")
            .env_remove("APEX_BIND")
            .env("APEX_ADMIN_TOKEN", ADMIN)
            .env("APEX_WORKER_TOKEN", WORKER_TOKEN);
        let log = self.dir.path().join(format!("{name}.stderr"));
        self.procs.push(Proc::spawn(name, cmd, &log));
    }

    /// Starts a coordinator listening on `addr`, on `db_url`.
    fn coordinator(&mut self, name: &str, ns: Option<&str>, addr: SocketAddr, db_url: &str) {
        let bind = addr.to_string();
        self.spawn(
            name,
            ns,
            &[
                "serve",
                "--database",
                db_url,
                "--bind",
                &bind,
                "--lease-ms",
                LEASE_MS,
                "--heartbeat-ms",
                HEARTBEAT_MS,
            ],
        );
        let res = wait_listening(self.proc(name), addr, Duration::from_secs(30));
        if let Err(e) = res {
            self.fail(&e);
        }
    }

    fn worker(&mut self, name: &str, ns: Option<&str>, urls: &str) {
        self.spawn(
            name,
            ns,
            &[
                "worker",
                "--coordinator",
                urls,
                "--token",
                WORKER_TOKEN,
                "--threads",
                "1",
                "--batch",
                BATCH,
                "--lease-wait-ms",
                "500",
                "--grace-s",
                "2",
                "--name",
                name,
            ],
        );
    }

    /// A client command against `self.client` (bounded); its stdout.
    fn cli(&self, token: &str, args: &[&str]) -> String {
        let k = self.counter.fetch_add(1, Ordering::Relaxed);
        let out_path = self.dir.path().join(format!("cli-{k}.out"));
        let err_path = self.dir.path().join(format!("cli-{k}.err"));
        let mut child = Command::new(APEX)
            .args(args)
            .env("APEX_URL", format!("http://{}", self.client))
            .env("APEX_TOKEN", token)
            .stdin(Stdio::null())
            .stdout(File::create(&out_path).expect("cli out"))
            .stderr(File::create(&err_path).expect("cli err"))
            .spawn()
            .expect("spawn apex");
        let start = Instant::now();
        let status = loop {
            if let Ok(Some(s)) = child.try_wait() {
                break s;
            }
            if start.elapsed() > CLI_LIMIT {
                let _ = child.kill();
                let _ = child.wait();
                self.fail(&format!(
                    "`apex {}` took over {CLI_LIMIT:?}",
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

    fn make_submitter(&mut self) {
        let out = self.cli(
            ADMIN,
            &["token", "create", "--team", "netns", "--role", "submitter"],
        );
        self.submitter = out.lines().last().unwrap_or_default().trim().to_owned();
    }

    fn submit(&self) -> String {
        let file = self.dir.path().join("job.json");
        std::fs::write(&file, JOB).expect("write job");
        let out = self.cli(&self.submitter, &["job", "submit", path_str(&file)]);
        let id = out.lines().last().unwrap_or_default().trim().to_owned();
        if uuid::Uuid::parse_str(&id).is_err() {
            self.fail(&format!("not a job id: {id:?}"));
        }
        id
    }

    fn show(&self, id: &str) -> serde_json::Value {
        let text = self.cli(&self.submitter, &["job", "show", id, "--json"]);
        serde_json::from_str(&text).unwrap_or_else(|e| self.fail(&format!("job show: {e}: {text}")))
    }

    fn wait_workers(&self, n: f64) {
        let start = Instant::now();
        loop {
            let page = http_get(self.client, "/metrics", None)
                .map(|(_, b)| b)
                .unwrap_or_default();
            if metric(&page, "apex_workers_alive").unwrap_or(0.0) >= n {
                return;
            }
            if start.elapsed() > Duration::from_secs(30) {
                self.fail(&format!("fewer than {n} workers registered in 30 s"));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn wait_mid_job(&self, id: &str) -> serde_json::Value {
        let start = Instant::now();
        loop {
            let v = self.show(id);
            if v["status"] == "running" && v["evaluations"].as_u64().unwrap_or(0) > 0 {
                return v;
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

    fn front(&self, id: &str) -> String {
        let csv = self.cli(&self.submitter, &["job", "front", id, "--csv"]);
        if !csv.starts_with("w1,w2") || csv.lines().count() < 2 {
            self.fail(&format!("unexpected front:\n{csv}"));
        }
        csv
    }

    fn sql(&self, q: &str) -> String {
        self.db
            .query(q)
            .unwrap_or_else(|e| self.fail(&format!("psql: {e}\n{q}")))
            .trim()
            .to_owned()
    }

    /// How many results were accepted and kept, for the duplicate check.
    fn ledger(&self, id: &str) -> Ledger {
        let row = self.sql(&format!(
            "SELECT (SELECT count(*) FROM candidates WHERE job_id = '{id}'), \
                    (SELECT count(*) FROM candidates WHERE job_id = '{id}' AND status = 'done'), \
                    (SELECT coalesce(sum(evaluations), 0) FROM workers), \
                    (SELECT evaluations FROM jobs WHERE id = '{id}'), \
                    (SELECT cache_hits FROM jobs WHERE id = '{id}')"
        ));
        let n: Vec<i64> = row
            .split('|')
            .map(|x| {
                x.trim()
                    .parse()
                    .unwrap_or_else(|e| self.fail(&format!("ledger {row:?}: {e}")))
            })
            .collect();
        if n.len() != 5 {
            self.fail(&format!("ledger: {row:?}"));
        }
        Ledger {
            candidates: n[0],
            done: n[1],
            worker_results: n[2],
            job_evaluations: n[3],
            cache_hits: n[4],
        }
    }

    /// Fails if any process has exited.
    fn all_alive(&mut self, what: &str) {
        let dead: Vec<String> = self
            .procs
            .iter_mut()
            .filter_map(|p| p.exited().map(|s| format!("{} ({s})", p.name)))
            .collect();
        if !dead.is_empty() {
            self.fail(&format!("{what}: exited early: {dead:?}"));
        }
    }

    /// SIGTERM to a worker; its "reports refused" and "leases lost" counts
    /// from the final line.
    fn stop_worker(&mut self, name: &str) -> (u64, u64) {
        let p = self.proc(name);
        p.signal("TERM");
        let status = p.wait_exit(Duration::from_secs(10));
        let log = p.log_text();
        if status.is_none() {
            self.fail(&format!("{name} did not stop on SIGTERM in 10 s"));
        }
        let line = log.lines().rev().find(|l| l.starts_with("worker stopped:"));
        let count = |what: &str| {
            line.and_then(|l| {
                l.split(", ")
                    .find(|part| part.ends_with(what))
                    .and_then(|part| part.split_whitespace().next())
                    .and_then(|n| n.parse().ok())
            })
        };
        match (count("reports refused"), count("leases lost")) {
            (Some(refused), Some(lost)) => (refused, lost),
            _ => self.fail(&format!("{name}: no final statistics line")),
        }
    }
}

#[derive(Debug, PartialEq, Eq, Clone, Copy)]
struct Ledger {
    candidates: i64,
    done: i64,
    worker_results: i64,
    job_evaluations: i64,
    cache_hits: i64,
}

fn path_str(p: &Path) -> &str {
    p.to_str().expect("a UTF-8 path")
}

fn sock(addr: Ipv4Addr) -> SocketAddr {
    SocketAddr::from((addr, PORT))
}

/// Checks that every candidate was decided once: all done, and the results
/// accepted from workers are the evaluations less the cache hits, as many as
/// in the reference run.
fn check_ledger(c: &Cluster<'_>, id: &str, what: &str, reference: &Ledger) {
    let l = c.ledger(id);
    if l.done != l.candidates
        || l.worker_results != l.job_evaluations - l.cache_hits
        || l != *reference
    {
        c.fail(&format!(
            "{what}: results counted twice or lost: {l:?}, the reference run had {reference:?}"
        ));
    }
}

// ---------------------------------------------------------------- scenarios

/// One coordinator and one worker on 127.0.0.1, no namespaces.
fn reference_run() -> Option<(String, Ledger)> {
    let db = PgDb::fresh("apex_netns_ref")?;
    let began = Instant::now();
    let mut c = Cluster::new(&db);
    let port = common::free_port();
    c.client = SocketAddr::from(([127, 0, 0, 1], port));
    let addr = c.client;
    let url = db.url.clone();
    c.coordinator("reference-coordinator", None, addr, &url);
    c.make_submitter();
    let id = c.submit();
    c.worker("reference-worker", None, &format!("http://{addr}"));
    c.wait_completed(&id);
    let front = c.front(&id);
    let ledger = c.ledger(&id);
    eprintln!(
        "reference: {} front rows, {ledger:?}, {:.1} s",
        front.lines().count() - 1,
        began.elapsed().as_secs_f64()
    );
    Some((front, ledger))
}

/// Scenario 1: cut w1's link while it holds a lease.
fn link_cut(net: &Net, relay: &Relay, reference: &(String, Ledger)) {
    let db = PgDb::fresh("apex_netns_cut").expect("PostgreSQL answered a moment ago");
    let began = Instant::now();
    let mut c = Cluster::new(&db);
    let coord = sock(net.host("coord-a").addr);
    c.client = coord;
    let db_url = db.url_via(relay.addr);
    c.coordinator(
        "coordinator-a",
        Some(&net.host("coord-a").ns),
        coord,
        &db_url,
    );
    c.make_submitter();
    let url = format!("http://{coord}");
    for w in ["w1", "w2", "w3"] {
        let ns = net.host(w).ns.clone();
        c.worker(w, Some(&ns), &url);
    }
    c.wait_workers(3.0);
    let id = c.submit();
    c.wait_mid_job(&id);

    // Catch w1 holding a lease, cut its link, and make sure the lease was
    // still held after the cut (not reported just before it).
    let held_by_w1 = "SELECT l.id FROM leases l JOIN workers w ON w.id = l.worker_id \
                      WHERE w.name = 'w1' AND l.state = 'active' ORDER BY l.created_at DESC LIMIT 1";
    let start = Instant::now();
    let lease = loop {
        let lease = c.sql(held_by_w1);
        if !lease.is_empty() {
            net.set_link("w1", false);
            std::thread::sleep(Duration::from_millis(300));
            let state = c.sql(&format!("SELECT state FROM leases WHERE id = '{lease}'"));
            if state == "active" {
                break lease;
            }
            net.set_link("w1", true);
        }
        let v = c.show(&id);
        if v["status"] != "running" {
            c.fail(&format!(
                "the job ended before w1 was caught holding a lease: {v}"
            ));
        }
        if start.elapsed() > Duration::from_secs(30) {
            c.fail("never caught w1 holding a lease");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let cut_at = Instant::now();
    // Its lease runs out; the others go on.
    loop {
        let state = c.sql(&format!("SELECT state FROM leases WHERE id = '{lease}'"));
        if state == "expired" {
            break;
        }
        if state != "active" {
            c.fail(&format!(
                "w1's lease {lease} became {state:?} while its link was down"
            ));
        }
        if cut_at.elapsed() > Duration::from_secs(20) {
            c.fail(&format!("w1's lease {lease} did not expire in 20 s"));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let v = c.show(&id);
    if v["status"] != "running" {
        c.fail(&format!(
            "the job ended while w1 was cut off (make it longer): {v}"
        ));
    }
    c.all_alive("while w1 was cut off");
    eprintln!(
        "link cut: w1's lease expired {:.1} s after the cut, at {} of {} evaluations",
        cut_at.elapsed().as_secs_f64(),
        v["evaluations"],
        v["budget_evaluations"]
    );
    // Back online: the late report is refused, w1 works again.
    let restored_ms = now_ms();
    net.set_link("w1", true);
    let job = c.wait_completed(&id);
    c.all_alive("after the job");
    let front = c.front(&id);
    if front != reference.0 {
        c.fail(&format!(
            "link cut: the front differs from the single-host front\n--- single host ---\n{}\n--- three hosts ---\n{front}",
            reference.0
        ));
    }
    check_ledger(&c, &id, "link cut", &reference.1);
    let rejoined = c.sql(&format!(
        "SELECT count(*) FROM leases l JOIN workers w ON w.id = l.worker_id \
         WHERE w.name = 'w1' AND l.state = 'completed' AND l.created_at > {restored_ms}"
    ));
    if rejoined.parse::<u64>().unwrap_or(0) == 0 {
        c.fail(&format!(
            "w1 did not complete a lease after its link came back: {job}"
        ));
    }
    // The lease that expired while w1 was cut off is never accepted (the
    // ledger above holds exactly-once): either w1 reported it late and was
    // refused, or a heartbeat told it the lease was gone first and it
    // abandoned it. Which one depends on whether that batch was finished when
    // the link came back: a pipelined worker may hold the next lease behind
    // the one it runs.
    let (refused, lost) = c.stop_worker("w1");
    if refused + lost == 0 {
        c.fail("w1's expired lease was neither refused nor abandoned (0 reports refused, 0 leases lost)");
    }
    for w in ["w2", "w3"] {
        c.stop_worker(w);
    }
    eprintln!(
        "link cut: same front, w1 had {refused} report(s) refused and {rejoined} lease(s) done after rejoining; {:.1} s",
        began.elapsed().as_secs_f64()
    );
}

/// Scenario 2: two coordinators, the first stopped mid-job.
fn coordinator_stop(net: &Net, relay: &Relay, reference: &(String, Ledger)) {
    let db = PgDb::fresh("apex_netns_two").expect("PostgreSQL answered a moment ago");
    let began = Instant::now();
    let mut c = Cluster::new(&db);
    let a = sock(net.host("coord-a").addr);
    let b = sock(net.host("coord-b").addr);
    let db_url = db.url_via(relay.addr);
    c.coordinator("coordinator-a", Some(&net.host("coord-a").ns), a, &db_url);
    c.coordinator("coordinator-b", Some(&net.host("coord-b").ns), b, &db_url);
    // The client talks to B throughout; the workers prefer A.
    c.client = b;
    c.make_submitter();
    let urls = format!("http://{a},http://{b}");
    for w in ["w1", "w2", "w3"] {
        let ns = net.host(w).ns.clone();
        c.worker(w, Some(&ns), &urls);
    }
    c.wait_workers(3.0);
    let id = c.submit();
    c.wait_mid_job(&id);
    let before = c.show(&id);
    if before["evaluations"] == before["budget_evaluations"] {
        c.fail(&format!(
            "the job ended before coordinator A could be stopped: {before}"
        ));
    }
    let a_proc = c.proc("coordinator-a");
    a_proc.signal("TERM");
    let graceful = a_proc.wait_exit(Duration::from_secs(10)).is_some();
    if !graceful {
        a_proc.kill9();
    }
    let after_stop = c.show(&id);
    if after_stop["status"] != "running" {
        c.fail(&format!("the job ended before A was gone: {after_stop}"));
    }
    let job = c.wait_completed(&id);
    let front = c.front(&id);
    if front != reference.0 {
        c.fail(&format!(
            "coordinator stop: the front differs from the single-host front\n--- single host ---\n{}\n--- after the fail-over ---\n{front}",
            reference.0
        ));
    }
    check_ledger(&c, &id, "coordinator stop", &reference.1);
    let moved: Vec<&str> = ["w1", "w2", "w3"]
        .into_iter()
        .filter(|w| {
            c.procs.iter().any(|p| {
                p.name == *w
                    && p.log_text()
                        .contains("failing over to the next coordinator")
            })
        })
        .collect();
    if moved.is_empty() {
        c.fail(&format!("no worker logged a fail-over: {job}"));
    }
    for w in ["w1", "w2", "w3"] {
        if c.proc(w).exited().is_some() {
            c.fail(&format!("{w} exited during the fail-over"));
        }
        c.stop_worker(w);
    }
    eprintln!(
        "coordinator stop: A stopped ({}) at {} of {} evaluations; {moved:?} failed over; same front; {:.1} s",
        if graceful { "SIGTERM" } else { "SIGTERM, then kill -9" },
        after_stop["evaluations"],
        after_stop["budget_evaluations"],
        began.elapsed().as_secs_f64()
    );
}

/// A small lap: three sections of the Norisring, two generations of 16 each.
const LAP: &str = r#"{"name": "netns-lap", "problem": {"name": "section", "options": {"track": "Norisring", "knot_spacing_m": 150}},
  "lap": {"sections": [[0, 800], [800, 1500], [1500, 2294.43]]},
  "algorithm": {"population": 16, "evaluations": 32, "seed": 5}}"#;

/// Scenario 3: a lap's sections evaluated on two worker hosts.
fn lap_on_two_hosts(net: &Net, relay: &Relay) {
    let db = PgDb::fresh("apex_netns_lap").expect("PostgreSQL answered a moment ago");
    let began = Instant::now();
    let mut c = Cluster::new(&db);
    let coord = sock(net.host("coord-a").addr);
    c.client = coord;
    let db_url = db.url_via(relay.addr);
    c.coordinator(
        "coordinator-a",
        Some(&net.host("coord-a").ns),
        coord,
        &db_url,
    );
    c.make_submitter();
    for w in ["w1", "w2"] {
        let ns = net.host(w).ns.clone();
        c.worker(w, Some(&ns), &format!("http://{coord}"));
    }
    c.wait_workers(2.0);
    let file = c.dir.path().join("lap.json");
    std::fs::write(&file, LAP).expect("write lap");
    let out = c.cli(&c.submitter, &["lap", "submit", path_str(&file)]);
    let id = out.lines().last().unwrap_or_default().trim().to_owned();
    let start = Instant::now();
    loop {
        let text = c.cli(&c.submitter, &["lap", "show", &id, "--json"]);
        let v: serde_json::Value = serde_json::from_str(&text)
            .unwrap_or_else(|e| c.fail(&format!("lap show: {e}: {text}")));
        match v["status"].as_str() {
            Some("completed") => break,
            Some("running") | Some("queued") => {}
            _ => c.fail(&format!("the lap did not complete: {v}")),
        }
        if start.elapsed() > Duration::from_secs(180) {
            c.fail(&format!("the lap is not done after 180 s: {v}"));
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let text = c.cli(&c.submitter, &["lap", "result", &id]);
    let service: serde_json::Value =
        serde_json::from_str(&text).unwrap_or_else(|e| c.fail(&format!("lap result: {e}: {text}")));
    let busy = c.sql("SELECT count(*) FROM workers WHERE evaluations > 0");
    if busy != "2" {
        c.fail(&format!(
            "both worker hosts should have evaluated, {busy} did"
        ));
    }
    // The same lap on this host alone, without a coordinator.
    let sections = c.dir.path().join("sections.csv");
    std::fs::write(&sections, "0,800\n800,1500\n1500,2294.43\n").expect("sections");
    let local_dir = c.dir.path().join("local");
    let track = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/tracks/racetrack-database/Norisring.csv"
    );
    let o = Command::new(APEX)
        .args([
            "lap",
            "optimize",
            "--track",
            track,
            "--sections",
            path_str(&sections),
            "--population",
            "16",
            "--evaluations-per-section",
            "32",
            "--seed",
            "5",
            "--knot-spacing",
            "150",
            "--out",
            path_str(&local_dir),
        ])
        .env("APEX_CACHE_DIR", c.dir.path().join("cache"))
        .output()
        .expect("apex lap optimize");
    if !o.status.success() {
        c.fail(&format!(
            "apex lap optimize: {}",
            String::from_utf8_lossy(&o.stderr)
        ));
    }
    let local: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(local_dir.join("lap.json")).unwrap_or_default(),
    )
    .unwrap_or_else(|e| c.fail(&format!("local lap.json: {e}")));
    for key in ["lap_time_s", "resimulated_lap_time_s", "evaluations"] {
        if service[key] != local[key] {
            c.fail(&format!(
                "lap on two hosts: {key} {} against {} on one host",
                service[key], local[key]
            ));
        }
    }
    for k in 0..3 {
        if service["sections"][k]["decision"] != local["sections"][k]["decision"] {
            c.fail(&format!(
                "lap on two hosts: section {} chose another solution",
                k + 1
            ));
        }
    }
    for w in ["w1", "w2"] {
        c.stop_worker(w);
    }
    eprintln!(
        "lap on two hosts: {} s, the same as one host; {:.1} s",
        service["lap_time_s"],
        began.elapsed().as_secs_f64()
    );
}

fn running_as_root() -> bool {
    std::fs::read_to_string("/proc/self/status").is_ok_and(|s| {
        s.lines()
            .find(|l| l.starts_with("Uid:"))
            .and_then(|l| l.split_whitespace().nth(2))
            == Some("0")
    })
}

#[test]
fn worker_hosts_survive_a_cut_link_and_a_stopped_coordinator_and_drive_a_lap() {
    let roles = [
        ("coord-a", 10),
        ("coord-b", 11),
        ("w1", 21),
        ("w2", 22),
        ("w3", 23),
    ];
    let net = if running_as_root() {
        Net::create(&roles)
    } else {
        Err("not running as root".to_owned())
    };
    let net = match net {
        Ok(net) => net,
        Err(e) if !in_ci() => {
            eprintln!(
                "NOTICE: cannot create network namespaces ({e}); skipping the multi-host test"
            );
            return;
        }
        Err(e) => panic!("CI=true but network namespaces cannot be created: {e}"),
    };
    let began = Instant::now();
    remove_stale_databases();
    let Some(reference) = reference_run() else {
        return;
    };
    let relay = Relay::start(net.gateway, common::postgres_addr());
    link_cut(&net, &relay, &reference);
    coordinator_stop(&net, &relay, &reference);
    lap_on_two_hosts(&net, &relay);
    eprintln!(
        "multi-host test: {:.1} s in all",
        began.elapsed().as_secs_f64()
    );
    // `relay` and then `net` are dropped here (or while unwinding).
    drop(relay);
    drop(net);
}

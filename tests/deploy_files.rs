//! Keeps the deployment files honest without Docker or Kubernetes: the
//! `Dockerfile`, `docker-compose.yml` (+ `.env.example`) and the manifests
//! under `deploy/` are parsed, and what they ask of Apex is checked against
//! the real binary:
//!
//! - every `apex` subcommand and `--flag` exists (`apex <sub> --help`), every
//!   required option is given, every `APEX_*` variable they set is one the
//!   subcommand documents;
//! - ports agree (bind = EXPOSE = containerPort = targetPort = probe port =
//!   compose port), Services select the pods, references to ConfigMaps and
//!   Secrets resolve, the workers' coordinator URLs name real coordinators;
//! - the probe paths answer 200 from a real `apex serve` started with the
//!   manifests' own arguments;
//! - images agree across files and name the Dockerfile's image, whose build
//!   stage is new enough for the workspace and whose runtime is not root;
//! - the KEDA query runs on the real PostgreSQL schema (a fresh database
//!   migrated by `apex serve`) and counts the queue of a submitted job.
//!
//! PostgreSQL: `APEX_TEST_POSTGRES_URL` (default
//! `postgres://postgres@127.0.0.1:5432/test`); unreachable, the database test
//! is skipped with a notice, except with `CI=true`, where it fails.

#![cfg(unix)]

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use common::{free_port, http_get, metric, wait_listening, PgDb, Proc};
use serde_yaml_ng::Value;

const APEX: &str = env!("CARGO_BIN_EXE_apex");

// ---------------------------------------------------------------- files

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(rel: &str) -> String {
    let path = root().join(rel);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()))
}

/// Every document of a YAML file, merge keys (`<<`) applied.
fn yaml_docs(rel: &str) -> Vec<Value> {
    let text = read(rel);
    let mut docs = Vec::new();
    for de in serde_yaml_ng::Deserializer::from_str(&text) {
        let mut v: Value = serde::Deserialize::deserialize(de)
            .unwrap_or_else(|e| panic!("{rel}: not valid YAML: {e}"));
        v.apply_merge()
            .unwrap_or_else(|e| panic!("{rel}: bad merge key: {e}"));
        if !v.is_null() {
            docs.push(v);
        }
    }
    docs
}

/// Every Kubernetes object of `deploy/` (the alternatives included), with its file.
fn manifests() -> Vec<(String, Value)> {
    let mut files = Vec::new();
    for dir in ["deploy", "deploy/alternatives"] {
        let entries = std::fs::read_dir(root().join(dir)).unwrap_or_else(|e| panic!("{dir}: {e}"));
        for e in entries {
            let name = e
                .expect("dir entry")
                .file_name()
                .to_string_lossy()
                .into_owned();
            if name.ends_with(".yaml") && name != "kustomization.yaml" {
                files.push(format!("{dir}/{name}"));
            }
        }
    }
    files.sort();
    assert!(
        files.len() >= 6,
        "too few manifests under deploy/: {files:?}"
    );
    let mut out = Vec::new();
    for f in files {
        for doc in yaml_docs(&f) {
            assert!(
                doc["apiVersion"].is_string() && doc["kind"].is_string(),
                "{f}: a document without apiVersion/kind: {doc:?}"
            );
            out.push((f.clone(), doc));
        }
    }
    out
}

fn kind_named<'a>(m: &'a [(String, Value)], kind: &str, name: &str) -> &'a Value {
    m.iter()
        .map(|(_, v)| v)
        .find(|v| v["kind"] == kind && v["metadata"]["name"] == name)
        .unwrap_or_else(|| panic!("no {kind} named {name} under deploy/"))
}

fn of_kind<'a>(m: &'a [(String, Value)], kind: &str) -> Vec<&'a Value> {
    m.iter()
        .map(|(_, v)| v)
        .filter(|v| v["kind"] == kind)
        .collect()
}

/// A scalar as text (YAML numbers and booleans too).
fn text(v: &Value) -> Option<String> {
    match v {
        Value::String(s) => Some(s.clone()),
        Value::Number(n) => Some(n.to_string()),
        Value::Bool(b) => Some(b.to_string()),
        _ => None,
    }
}

fn strings(v: &Value) -> Vec<String> {
    match v {
        Value::Sequence(items) => items
            .iter()
            .map(|i| text(i).unwrap_or_else(|| panic!("not a scalar: {i:?}")))
            .collect(),
        Value::String(s) => s.split_whitespace().map(str::to_owned).collect(),
        Value::Null => Vec::new(),
        other => panic!("expected a list of strings: {other:?}"),
    }
}

/// `KEY=value` lines of an env file.
fn env_file(rel: &str) -> BTreeMap<String, String> {
    read(rel)
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| {
            let (k, v) = l
                .split_once('=')
                .unwrap_or_else(|| panic!("{rel}: not KEY=value: {l:?}"));
            (k.trim().to_owned(), v.trim().to_owned())
        })
        .collect()
}

fn workspace_package() -> toml::Value {
    let text = read("Cargo.toml");
    let v: toml::Value = toml::from_str(&text).expect("the workspace Cargo.toml parses");
    v["workspace"]["package"].clone()
}

// ---------------------------------------------------------------- the CLI

/// `apex [sub] --help`, cached.
fn help(sub: &str) -> String {
    static CACHE: OnceLock<Mutex<BTreeMap<String, String>>> = OnceLock::new();
    let cache = CACHE.get_or_init(|| Mutex::new(BTreeMap::new()));
    let mut map = cache.lock().expect("help cache");
    map.entry(sub.to_owned())
        .or_insert_with(|| {
            let mut cmd = Command::new(APEX);
            if !sub.is_empty() {
                cmd.arg(sub);
            }
            let out = cmd.arg("--help").output().expect("run apex --help");
            assert!(
                out.status.success(),
                "`apex {sub} --help` failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            String::from_utf8_lossy(&out.stdout).into_owned()
        })
        .clone()
}

fn subcommands() -> BTreeSet<String> {
    let h = help("");
    let section = h
        .split_once("Commands:")
        .map(|(_, rest)| rest)
        .expect("`apex --help` lists its commands");
    section
        .lines()
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect()
}

/// The `--flags` of `apex <sub> --help`, with the env variable of each.
fn flags(sub: &str) -> BTreeMap<String, Option<String>> {
    let mut out = BTreeMap::new();
    for line in help(sub).lines() {
        let t = line.trim_start();
        let t = t.strip_prefix("-h, ").unwrap_or(t);
        let t = t
            .split_once(", --")
            .map_or(t.to_owned(), |(_, r)| format!("--{r}"));
        let Some(rest) = t.strip_prefix("--") else {
            continue;
        };
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        let env = line.split_once("[env: ").map(|(_, r)| {
            r.chars()
                .take_while(|c| c.is_ascii_uppercase() || *c == '_')
                .collect()
        });
        out.insert(format!("--{name}"), env);
    }
    out
}

/// The options that the usage line of `apex <sub> --help` requires.
fn required_flags(sub: &str) -> Vec<String> {
    let h = help(sub);
    let usage = h
        .lines()
        .find(|l| l.starts_with("Usage:"))
        .unwrap_or_else(|| panic!("`apex {sub} --help` has no usage line"));
    usage
        .split_whitespace()
        .filter(|w| w.starts_with("--"))
        .map(str::to_owned)
        .collect()
}

/// Whether `apex <sub> --help` names the environment variable.
fn documents_env(sub: &str, var: &str) -> bool {
    let h = help(sub);
    h.match_indices(var).any(|(i, _)| {
        let after = h[i + var.len()..].chars().next();
        let before = h[..i].chars().next_back();
        !after.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
            && !before.is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
    })
}

/// One way the files run `apex`: where, the arguments after `apex`, and the
/// environment it gets (values where the file says them).
#[derive(Debug, Clone)]
struct Invocation {
    origin: String,
    args: Vec<String>,
    env: BTreeMap<String, Option<String>>,
}

impl Invocation {
    fn sub(&self) -> &str {
        self.args.first().map_or("", String::as_str)
    }

    /// The value of `--flag VALUE` or `--flag=VALUE`.
    fn flag(&self, name: &str) -> Option<String> {
        let mut it = self.args.iter();
        while let Some(a) = it.next() {
            if a == name {
                return it.next().cloned();
            }
            if let Some(v) = a.strip_prefix(&format!("{name}=")) {
                return Some(v.to_owned());
            }
        }
        None
    }

    /// Checks the subcommand, the flags, the required options and the
    /// environment against the CLI.
    fn check(&self) {
        let o = &self.origin;
        let sub = self.sub();
        assert!(
            subcommands().contains(sub),
            "{o}: `apex {sub}` is not a subcommand of apex (have {:?})",
            subcommands()
        );
        let known = flags(sub);
        for a in self.args.iter().filter(|a| a.starts_with("--")) {
            let name = a.split_once('=').map_or(a.as_str(), |(n, _)| n);
            assert!(
                known.contains_key(name),
                "{o}: `apex {sub}` has no flag {name}; `apex {sub} --help`:\n{}",
                help(sub)
            );
        }
        for req in required_flags(sub) {
            let env = known.get(&req).cloned().flatten();
            let given =
                self.flag(&req).is_some() || env.as_ref().is_some_and(|e| self.env.contains_key(e));
            assert!(
                given,
                "{o}: `apex {sub}` requires {req} (or {env:?}), which is not given"
            );
        }
        for var in self.env.keys().filter(|k| k.starts_with("APEX_")) {
            assert!(
                documents_env(sub, var),
                "{o}: sets {var}, which `apex {sub} --help` does not document:\n{}",
                help(sub)
            );
        }
    }

    /// The port `apex serve` listens on: `--bind`, else `APEX_BIND`.
    fn bind_port(&self) -> u16 {
        let bind = self
            .flag("--bind")
            .or_else(|| self.env.get("APEX_BIND").cloned().flatten())
            .unwrap_or_else(|| panic!("{}: `apex serve` without --bind or APEX_BIND (it would listen on 127.0.0.1 only)", self.origin));
        let (host, port) = bind
            .rsplit_once(':')
            .unwrap_or_else(|| panic!("{}: --bind {bind} has no port", self.origin));
        assert!(
            host == "0.0.0.0" || host == "[::]",
            "{}: in a container the coordinator must listen on all addresses, not {host}",
            self.origin
        );
        port.parse()
            .unwrap_or_else(|e| panic!("{}: --bind {bind}: {e}", self.origin))
    }
}

// ---------------------------------------------------------------- the Dockerfile

struct Dockerfile {
    build_from: String,
    build_run: String,
    runtime_from: String,
    user: String,
    expose: Vec<u16>,
    entrypoint: Vec<String>,
    cmd: Vec<String>,
    labels: BTreeMap<String, String>,
}

fn json_list(s: &str, what: &str) -> Vec<String> {
    serde_json::from_str(s.trim())
        .unwrap_or_else(|e| panic!("Dockerfile {what}: not a JSON list ({e}): {s}"))
}

fn dockerfile() -> Dockerfile {
    // Join continuation lines, drop comments.
    let raw = read("Dockerfile");
    let mut lines = Vec::new();
    let mut cur = String::new();
    for l in raw.lines() {
        let t = l.trim();
        if t.starts_with('#') || (t.is_empty() && cur.is_empty()) {
            continue;
        }
        if let Some(head) = t.strip_suffix('\\') {
            cur.push_str(head);
            cur.push(' ');
        } else {
            cur.push_str(t);
            if !cur.trim().is_empty() {
                lines.push(std::mem::take(&mut cur));
            }
            cur.clear();
        }
    }
    let mut stages: Vec<Vec<(String, String)>> = Vec::new();
    for l in lines {
        let (ins, rest) = l.split_once(' ').unwrap_or((&l, ""));
        let ins = ins.to_ascii_uppercase();
        if ins == "FROM" {
            stages.push(Vec::new());
        }
        stages
            .last_mut()
            .expect("the Dockerfile starts with FROM")
            .push((ins, rest.trim().to_owned()));
    }
    assert!(stages.len() >= 2, "the Dockerfile must be multi-stage");
    let get = |stage: &[(String, String)], ins: &str| -> Vec<String> {
        stage
            .iter()
            .filter(|(i, _)| i == ins)
            .map(|(_, r)| r.clone())
            .collect()
    };
    let build = &stages[0];
    let runtime = stages.last().expect("a runtime stage");
    let last = |stage: &[(String, String)], ins: &str| get(stage, ins).last().cloned();
    let mut labels = BTreeMap::new();
    for l in get(runtime, "LABEL") {
        // key="value" pairs.
        let mut rest = l.as_str();
        while let Some((k, r)) = rest.split_once("=\"") {
            let (v, r) = r.split_once('"').expect("a closing quote in LABEL");
            labels.insert(k.trim().to_owned(), v.to_owned());
            rest = r;
        }
    }
    Dockerfile {
        build_from: last(build, "FROM").expect("FROM"),
        build_run: get(build, "RUN").join("\n"),
        runtime_from: last(runtime, "FROM").expect("FROM"),
        user: last(runtime, "USER").unwrap_or_default(),
        expose: get(runtime, "EXPOSE")
            .iter()
            .flat_map(|e| {
                e.split_whitespace()
                    .map(|p| p.trim_end_matches("/tcp").parse().expect("EXPOSE port"))
                    .collect::<Vec<u16>>()
            })
            .collect(),
        entrypoint: last(runtime, "ENTRYPOINT").map_or(Vec::new(), |e| json_list(&e, "ENTRYPOINT")),
        cmd: last(runtime, "CMD").map_or(Vec::new(), |e| json_list(&e, "CMD")),
        labels,
    }
}

/// `title:version` of the Dockerfile's labels: the image every file must name.
fn image_name() -> String {
    let d = dockerfile();
    let title = d
        .labels
        .get("org.opencontainers.image.title")
        .expect("LABEL org.opencontainers.image.title");
    let version = d
        .labels
        .get("org.opencontainers.image.version")
        .expect("LABEL org.opencontainers.image.version");
    format!("{title}:{version}")
}

fn version_tuple(s: &str) -> Vec<u32> {
    s.split('.')
        .map(|p| p.parse().unwrap_or_else(|e| panic!("version {s}: {e}")))
        .collect()
}

#[test]
fn dockerfile_builds_apex_on_a_new_enough_rust_and_runs_it_as_non_root() {
    let d = dockerfile();
    let ws = workspace_package();
    let rust_version = ws["rust-version"].as_str().expect("workspace rust-version");
    let (image, _stage) = d
        .build_from
        .split_once(" AS ")
        .or_else(|| d.build_from.split_once(" as "))
        .expect("the build stage is named (FROM … AS build)");
    let tag = image
        .strip_prefix("rust:")
        .unwrap_or_else(|| panic!("the build stage is not an official Rust image: {image}"));
    let ver: String = tag
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    assert!(
        version_tuple(&ver) >= version_tuple(rust_version),
        "the build stage's Rust {ver} is older than the workspace's rust-version {rust_version}"
    );
    assert!(
        d.build_run
            .contains("cargo build --release --locked -p apex"),
        "the build stage does not run `cargo build --release --locked -p apex`:\n{}",
        d.build_run
    );
    assert!(
        d.runtime_from.starts_with("debian:") && d.runtime_from.contains("slim"),
        "the runtime is not a slim Debian: {}",
        d.runtime_from
    );
    let uid = d.user.split(':').next().unwrap_or_default();
    assert!(
        !uid.is_empty() && uid != "root" && uid != "0",
        "the runtime stage runs as root (USER {:?})",
        d.user
    );
    assert_eq!(d.entrypoint, ["apex"], "ENTRYPOINT");
    assert_eq!(
        d.labels
            .get("org.opencontainers.image.version")
            .map(String::as_str),
        ws["version"].as_str(),
        "the image version label is not the workspace version"
    );
    assert!(!image_name().is_empty());
    let ignore = read(".dockerignore");
    for needed in ["target", ".git"] {
        assert!(
            ignore
                .lines()
                .any(|l| l.trim().trim_end_matches('/') == needed),
            ".dockerignore does not leave out {needed}"
        );
    }
    // The default command is a real invocation that listens on the exposed port.
    let inv = Invocation {
        origin: "Dockerfile CMD".into(),
        args: d.cmd.clone(),
        env: BTreeMap::new(),
    };
    inv.check();
    assert_eq!(inv.sub(), "serve");
    assert_eq!(
        d.expose,
        [inv.bind_port()],
        "EXPOSE is not the port of the default command"
    );
}

/// The rust-version of every package in the locked dependency graph
/// (`cargo metadata --locked`), with the package's name and version.
fn locked_rust_versions() -> Vec<(Vec<u32>, String)> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(&cargo)
        .args(["metadata", "--format-version", "1", "--locked"])
        .current_dir(root())
        .output()
        .unwrap_or_else(|e| panic!("run {cargo} metadata: {e}"));
    assert!(
        out.status.success(),
        "cargo metadata --locked failed (is Cargo.lock up to date?):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value =
        serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let packages = meta["packages"].as_array().expect("metadata.packages");
    assert!(
        packages.len() > 50,
        "cargo metadata lists only {} packages: not the resolved graph",
        packages.len()
    );
    packages
        .iter()
        .filter_map(|p| {
            let rv = p["rust_version"].as_str()?;
            let name = format!("{} {}", p["name"].as_str()?, p["version"].as_str()?);
            Some((version_tuple(rv), name))
        })
        .collect()
}

/// Pads `1.89` to `1.89.0` so that `1.89` and `1.89.0` compare equal.
fn padded(mut v: Vec<u32>) -> Vec<u32> {
    v.resize(3, 0);
    v
}

#[test]
fn locked_dependencies_build_on_the_workspace_rust_version_and_the_dockerfile_toolchain() {
    let ws = workspace_package();
    let rust_version = ws["rust-version"].as_str().expect("workspace rust-version");
    let ws_v = padded(version_tuple(rust_version));
    let locked = locked_rust_versions();
    let too_new: Vec<String> = locked
        .iter()
        .filter(|(v, _)| padded(v.clone()) > ws_v)
        .map(|(v, name)| {
            let v: Vec<String> = v.iter().map(u32::to_string).collect();
            format!("{name} (rust-version {})", v.join("."))
        })
        .collect();
    assert!(
        too_new.is_empty(),
        "Cargo.lock pins packages that need a newer Rust than the workspace's rust-version \
         {rust_version}: {too_new:?}; raise rust-version (Cargo.toml, README, Dockerfile) or \
         pin older versions"
    );
    // The workspace's own packages inherit it: one of them carries it.
    assert!(
        locked
            .iter()
            .any(|(v, name)| name.starts_with("apex ") && padded(v.clone()) == ws_v),
        "the apex package does not carry the workspace rust-version {rust_version}"
    );
    // The image's toolchain: `rust:X.Y-…` at least the workspace's.
    let image = dockerfile()
        .build_from
        .split_whitespace()
        .next()
        .unwrap_or_default()
        .to_owned();
    let tag = image
        .strip_prefix("rust:")
        .unwrap_or_else(|| panic!("the build stage is not an official Rust image: {image}"));
    let ver: String = tag
        .chars()
        .take_while(|c| c.is_ascii_digit() || *c == '.')
        .collect();
    assert!(
        padded(version_tuple(ver.trim_end_matches('.'))) >= ws_v,
        "the Dockerfile builds with Rust {ver}, older than the workspace's rust-version {rust_version}"
    );
    // What the README tells a new user to install.
    let readme = read("README.md");
    let said: Vec<&str> = readme
        .match_indices("Rust toolchain (")
        .map(|(i, m)| {
            let rest = &readme[i + m.len()..];
            rest.split_whitespace().next().unwrap_or_default()
        })
        .collect();
    assert!(
        !said.is_empty(),
        "README.md names no Rust toolchain version"
    );
    for v in said {
        assert_eq!(
            padded(version_tuple(v)),
            ws_v,
            "README.md asks for Rust {v}, the workspace's rust-version is {rust_version}"
        );
    }
}

/// Top-level folders and files of the repository that the build reads:
/// target paths of the manifests and `include_str!`/`include_bytes!` files.
fn build_inputs() -> BTreeSet<String> {
    let root = root().canonicalize().expect("repository root");
    let mut out: BTreeSet<String> = ["Cargo.toml", "Cargo.lock", "crates"]
        .map(String::from)
        .into();
    let mut files = Vec::new();
    let mut stack = vec![root.join("crates")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
            let path = e.expect("dir entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "rs" || x == "toml") {
                files.push(path);
            }
        }
    }
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap_or_default();
        let dir = file.parent().expect("a folder");
        let mut refs = Vec::new();
        for marker in ["include_str!(\"", "include_bytes!(\"", "path = \""] {
            for piece in text.split(marker).skip(1) {
                if let Some(r) = piece.split('"').next() {
                    refs.push(r.to_owned());
                }
            }
        }
        for r in refs {
            let Ok(full) = dir.join(&r).canonicalize() else {
                continue;
            };
            if let Ok(rel) = full.strip_prefix(&root) {
                if let Some(first) = rel.components().next() {
                    out.insert(first.as_os_str().to_string_lossy().into_owned());
                }
            }
        }
    }
    out
}

#[test]
fn dockerignore_keeps_what_the_build_reads() {
    let ignored: BTreeSet<String> = read(".dockerignore")
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| l.trim_end_matches('/').to_owned())
        .collect();
    let inputs = build_inputs();
    for needed in ["tests", "migrations", "data"] {
        assert!(
            inputs.contains(needed),
            "the build should read {needed}/ (found {inputs:?})"
        );
    }
    for input in &inputs {
        assert!(
            !ignored.contains(input),
            ".dockerignore leaves out {input}, which `cargo build -p apex` reads"
        );
    }
}

// ---------------------------------------------------------------- compose

fn compose() -> Value {
    let mut docs = yaml_docs("docker-compose.yml");
    assert_eq!(docs.len(), 1, "docker-compose.yml is one document");
    docs.remove(0)
}

fn compose_env(svc: &Value) -> BTreeMap<String, Option<String>> {
    let mut env = BTreeMap::new();
    for f in strings(&svc["env_file"]) {
        assert_eq!(f, ".env", "env_file is .env (copied from .env.example)");
        for (k, v) in env_file(".env.example") {
            env.insert(k, Some(v));
        }
    }
    match &svc["environment"] {
        Value::Mapping(m) => {
            for (k, v) in m {
                env.insert(text(k).expect("env name"), text(v));
            }
        }
        Value::Sequence(items) => {
            for i in items {
                let s = text(i).expect("env entry");
                let (k, v) = s.split_once('=').map_or((s.clone(), None), |(k, v)| {
                    (k.to_owned(), Some(v.to_owned()))
                });
                env.insert(k, v);
            }
        }
        Value::Null => {}
        other => panic!("environment: {other:?}"),
    }
    env
}

/// The compose services that run apex, with their invocation.
fn compose_apex_services(c: &Value) -> Vec<(String, Value, Invocation)> {
    let image = image_name();
    let Value::Mapping(services) = &c["services"] else {
        panic!("docker-compose.yml has no services")
    };
    let mut out = Vec::new();
    for (name, svc) in services {
        let name = text(name).expect("service name");
        let uses_apex = svc["image"] == image.as_str() || !svc["build"].is_null();
        if !uses_apex {
            continue;
        }
        assert_eq!(
            svc["image"].as_str(),
            Some(image.as_str()),
            "compose service {name}: image"
        );
        assert!(
            svc["entrypoint"].is_null(),
            "compose service {name}: keep the image's ENTRYPOINT (apex)"
        );
        let inv = Invocation {
            origin: format!("docker-compose.yml service {name}"),
            args: strings(&svc["command"]),
            env: compose_env(svc),
        };
        out.push((name, svc.clone(), inv));
    }
    out
}

#[test]
fn compose_file_uses_real_commands_flags_variables_and_ports() {
    let c = compose();
    let d = dockerfile();
    let example = env_file(".env.example");
    // Every ${VAR} the file interpolates is in .env.example.
    let raw = read("docker-compose.yml");
    for piece in raw.split("${").skip(1) {
        let var: String = piece
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        assert!(
            example.contains_key(&var),
            "docker-compose.yml uses ${{{var}}}, which .env.example does not define"
        );
    }
    let apex = compose_apex_services(&c);
    let coordinators: Vec<_> = apex.iter().filter(|(_, _, i)| i.sub() == "serve").collect();
    let workers: Vec<_> = apex
        .iter()
        .filter(|(_, _, i)| i.sub() == "worker")
        .collect();
    assert!(
        !coordinators.is_empty() && !workers.is_empty(),
        "compose needs coordinators and workers: {:?}",
        apex.iter().map(|a| &a.0).collect::<Vec<_>>()
    );
    let mut coordinator_addrs = BTreeSet::new();
    for (name, svc, inv) in &coordinators {
        inv.check();
        let port = inv.bind_port();
        assert_eq!(
            d.expose,
            [port],
            "{name}: bind port vs the Dockerfile's EXPOSE"
        );
        for p in strings(&svc["ports"]) {
            let container = p
                .rsplit(':')
                .next()
                .unwrap_or_default()
                .trim_end_matches("/tcp");
            assert_eq!(
                container,
                port.to_string(),
                "{name}: ports entry {p} does not reach the bind port {port}"
            );
        }
        let db = inv
            .env
            .get("APEX_DATABASE_URL")
            .cloned()
            .flatten()
            .or_else(|| inv.flag("--database"))
            .unwrap_or_else(|| panic!("{name}: no database"));
        assert!(
            db.starts_with("postgres://"),
            "{name}: not on PostgreSQL: {db}"
        );
        let pg_host = db
            .rsplit_once('@')
            .map(|(_, h)| h)
            .and_then(|h| h.split([':', '/']).next())
            .unwrap_or_default()
            .to_owned();
        let pg = &c["services"][pg_host.as_str()];
        assert!(
            pg["image"]
                .as_str()
                .is_some_and(|i| i.starts_with("postgres:")),
            "{name}: database host {pg_host} is not a postgres service"
        );
        let user_db = db.split("://").nth(1).unwrap_or_default();
        let user = user_db.split([':', '@']).next().unwrap_or_default();
        let dbname = db
            .rsplit('/')
            .next()
            .unwrap_or_default()
            .split('?')
            .next()
            .unwrap_or_default();
        assert_eq!(
            pg["environment"]["POSTGRES_USER"].as_str(),
            Some(user),
            "{name}: database user"
        );
        assert_eq!(
            pg["environment"]["POSTGRES_DB"].as_str(),
            Some(dbname),
            "{name}: database name"
        );
        assert_eq!(
            svc["depends_on"][pg_host.as_str()]["condition"].as_str(),
            Some("service_healthy"),
            "{name}: must wait for a healthy database"
        );
        let hc = strings(&svc["healthcheck"]["test"]).join(" ");
        if !hc.is_empty() {
            assert!(
                hc.contains(&format!("/dev/tcp/127.0.0.1/{port}")) && hc.contains("/readyz"),
                "{name}: the health check does not ask /readyz on port {port}: {hc}"
            );
        }
        coordinator_addrs.insert(format!("http://{name}:{port}"));
    }
    for (name, svc, inv) in &workers {
        inv.check();
        assert!(
            svc["container_name"].is_null(),
            "{name}: container_name prevents --scale"
        );
        assert!(svc["ports"].is_null(), "{name}: host ports prevent --scale");
        assert!(
            !inv.env.contains_key("APEX_ADMIN_TOKEN"),
            "{name}: workers must not get the admin token"
        );
        let urls = inv
            .flag("--coordinator")
            .or_else(|| inv.env.get("APEX_URL").cloned().flatten())
            .expect("worker coordinator URLs");
        for u in urls.split(',') {
            assert!(coordinator_addrs.contains(u), "{name}: coordinator URL {u} is not a coordinator service's bind address ({coordinator_addrs:?})");
        }
        // The worker's token is the fleet-wide one the coordinators accept.
        let token = inv
            .env
            .get("APEX_TOKEN")
            .cloned()
            .flatten()
            .expect("worker APEX_TOKEN");
        assert!(
            token.contains("APEX_WORKER_TOKEN"),
            "{name}: APEX_TOKEN should be ${{APEX_WORKER_TOKEN}}, is {token}"
        );
        for (cname, _, cinv) in &coordinators {
            assert!(
                cinv.env.contains_key("APEX_WORKER_TOKEN"),
                "{cname}: does not get APEX_WORKER_TOKEN"
            );
        }
    }
    // PostgreSQL: health check, named volume.
    let pg = &c["services"]["postgres"];
    assert!(
        strings(&pg["healthcheck"]["test"])
            .iter()
            .any(|s| s == "pg_isready"),
        "postgres: health check is not pg_isready"
    );
    let vol = strings(&pg["volumes"])
        .first()
        .and_then(|v| v.split(':').next().map(str::to_owned))
        .expect("postgres volume");
    assert!(
        c["volumes"].get(vol.as_str()).is_some(),
        "postgres: volume {vol} is not a named volume"
    );
    // Same PostgreSQL image as the Kubernetes reference.
    let m = manifests();
    let sts = kind_named(&m, "StatefulSet", "postgres");
    assert_eq!(
        pg["image"], sts["spec"]["template"]["spec"]["containers"][0]["image"],
        "compose and deploy/postgres.yaml use different PostgreSQL images"
    );
}

// ---------------------------------------------------------------- Kubernetes

/// Keys of a ConfigMap or Secret.
fn keys(m: &[(String, Value)], kind: &str, name: &str) -> BTreeMap<String, Option<String>> {
    let obj = kind_named(m, kind, name);
    let mut out = BTreeMap::new();
    for field in ["data", "stringData"] {
        if let Value::Mapping(map) = &obj[field] {
            for (k, v) in map {
                out.insert(text(k).expect("key"), text(v));
            }
        }
    }
    out
}

/// The apex containers of every workload, with their invocation and their
/// pod's labels.
fn k8s_apex_containers(m: &[(String, Value)]) -> Vec<(String, Value, Value, Invocation)> {
    let image = image_name();
    let mut out = Vec::new();
    for (file, obj) in m {
        let pod = &obj["spec"]["template"];
        let Value::Sequence(containers) = &pod["spec"]["containers"] else {
            continue;
        };
        for c in containers {
            let img = c["image"].as_str().unwrap_or_default();
            if !img.starts_with("apex") {
                continue;
            }
            let origin = format!(
                "{file}: {} {} container {}",
                obj["kind"].as_str().unwrap_or("?"),
                obj["metadata"]["name"].as_str().unwrap_or("?"),
                c["name"].as_str().unwrap_or("?")
            );
            assert_eq!(img, image, "{origin}: image");
            let command = strings(&c["command"]);
            assert!(
                command.is_empty() || command == ["apex"],
                "{origin}: command {command:?} is not apex"
            );
            let mut env = BTreeMap::new();
            if let Value::Sequence(vars) = &c["env"] {
                for v in vars {
                    let name = text(&v["name"]).expect("env name");
                    let value = if let Some(s) = text(&v["value"]) {
                        Some(s)
                    } else if let Some(r) = v["valueFrom"].get("configMapKeyRef") {
                        keys(m, "ConfigMap", r["name"].as_str().expect("name"))
                            .get(r["key"].as_str().expect("key"))
                            .cloned()
                            .unwrap_or_else(|| {
                                panic!(
                                    "{origin}: {name}: no key {:?} in ConfigMap {:?}",
                                    r["key"], r["name"]
                                )
                            })
                    } else if let Some(r) = v["valueFrom"].get("secretKeyRef") {
                        let found = keys(m, "Secret", r["name"].as_str().expect("name"))
                            .get(r["key"].as_str().expect("key"))
                            .cloned();
                        // An optional key the example Secret leaves out: unset.
                        if found.is_none() && r["optional"].as_bool() == Some(true) {
                            continue;
                        }
                        found.unwrap_or_else(|| {
                            panic!(
                                "{origin}: {name}: no key {:?} in Secret {:?}",
                                r["key"], r["name"]
                            )
                        })
                    } else {
                        panic!("{origin}: env {name} has neither value nor a known valueFrom")
                    };
                    env.insert(name, value);
                }
            }
            if let Value::Sequence(from) = &c["envFrom"] {
                for f in from {
                    let (kind, r) = if let Some(r) = f.get("configMapRef") {
                        ("ConfigMap", r)
                    } else {
                        ("Secret", &f["secretRef"])
                    };
                    for (k, v) in keys(m, kind, r["name"].as_str().expect("name")) {
                        env.insert(k, v);
                    }
                }
            }
            let inv = Invocation {
                origin: origin.clone(),
                args: strings(&c["args"]),
                env,
            };
            out.push((origin, obj.clone(), c.clone(), inv));
        }
    }
    out
}

/// A probe's or Service's port: a number, or the name of a container port.
fn resolve_port(container: &Value, port: &Value) -> u16 {
    if let Some(n) = port.as_u64() {
        return u16::try_from(n).expect("a port number");
    }
    let name = port
        .as_str()
        .unwrap_or_else(|| panic!("not a port: {port:?}"));
    let Value::Sequence(ports) = &container["ports"] else {
        panic!("port {name}: the container has no ports")
    };
    ports
        .iter()
        .find(|p| p["name"] == name)
        .and_then(|p| p["containerPort"].as_u64())
        .map(|n| u16::try_from(n).expect("a port number"))
        .unwrap_or_else(|| panic!("no container port named {name}"))
}

#[test]
fn manifests_use_real_commands_flags_variables_ports_and_images() {
    let m = manifests();
    let d = dockerfile();
    // kustomization: lists real files, and every manifest but the alternatives.
    let k = yaml_docs("deploy/kustomization.yaml").remove(0);
    let listed: BTreeSet<String> = strings(&k["resources"]).into_iter().collect();
    let files: BTreeSet<String> = m
        .iter()
        .map(|(f, _)| f.clone())
        .filter(|f| !f.starts_with("deploy/alternatives/"))
        .map(|f| f.trim_start_matches("deploy/").to_owned())
        .collect();
    assert_eq!(
        listed, files,
        "deploy/kustomization.yaml resources vs the manifests in deploy/"
    );
    let ns = k["namespace"].as_str().expect("kustomization namespace");
    kind_named(&m, "Namespace", ns);
    for (f, obj) in &m {
        if obj["kind"] != "Namespace" {
            assert_eq!(
                obj["metadata"]["namespace"].as_str(),
                Some(ns),
                "{f}: {} {:?} is not in namespace {ns}",
                obj["kind"].as_str().unwrap_or("?"),
                obj["metadata"]["name"]
            );
        }
    }
    let uid: u64 = d
        .user
        .split(':')
        .next()
        .and_then(|u| u.parse().ok())
        .expect("a numeric USER in the Dockerfile");

    let apex = k8s_apex_containers(&m);
    let coords: Vec<_> = apex.iter().filter(|a| a.3.sub() == "serve").collect();
    let workers: Vec<_> = apex.iter().filter(|a| a.3.sub() == "worker").collect();
    assert_eq!(coords.len(), 1, "one coordinator container");
    assert_eq!(workers.len(), 1, "one worker container");
    for (origin, obj, c, inv) in &apex {
        inv.check();
        let pod = &obj["spec"]["template"]["spec"];
        assert_eq!(
            pod["securityContext"]["runAsNonRoot"].as_bool(),
            Some(true),
            "{origin}: runAsNonRoot"
        );
        assert_eq!(
            pod["securityContext"]["runAsUser"].as_u64(),
            Some(uid),
            "{origin}: runAsUser vs the Dockerfile's USER"
        );
        for r in ["cpu", "memory"] {
            assert!(
                c["resources"]["requests"][r].is_string(),
                "{origin}: no {r} request"
            );
        }
        // The pod labels the Deployment selects.
        let Value::Mapping(sel) = &obj["spec"]["selector"]["matchLabels"] else {
            panic!("{origin}: no selector")
        };
        for (key, v) in sel {
            assert_eq!(
                &obj["spec"]["template"]["metadata"]["labels"][key], v,
                "{origin}: the selector does not match the pod labels"
            );
        }
    }

    // The coordinator: replicas, ports, probes, Service.
    let (origin, dep, c, inv) = coords[0];
    assert!(
        dep["spec"]["replicas"].as_u64().unwrap_or(0) >= 2,
        "{origin}: fewer than 2 replicas"
    );
    let port = inv.bind_port();
    assert_eq!(
        d.expose,
        [port],
        "{origin}: bind port vs the Dockerfile's EXPOSE"
    );
    let Value::Sequence(ports) = &c["ports"] else {
        panic!("{origin}: no ports")
    };
    assert!(
        ports
            .iter()
            .any(|p| p["containerPort"].as_u64() == Some(u64::from(port))),
        "{origin}: no containerPort {port}"
    );
    for r in ["cpu", "memory"] {
        assert!(
            c["resources"]["limits"][r].is_string(),
            "{origin}: no {r} limit"
        );
    }
    for (probe, path) in [("readinessProbe", "/readyz"), ("livenessProbe", "/healthz")] {
        let p = &c[probe]["httpGet"];
        assert_eq!(p["path"].as_str(), Some(path), "{origin}: {probe} path");
        assert_eq!(resolve_port(c, &p["port"]), port, "{origin}: {probe} port");
    }
    let svc = of_kind(&m, "Service")
        .into_iter()
        .find(|s| {
            let Value::Mapping(sel) = &s["spec"]["selector"] else {
                return false;
            };
            sel.iter()
                .all(|(key, v)| &dep["spec"]["template"]["metadata"]["labels"][key] == v)
        })
        .unwrap_or_else(|| panic!("no Service selects {origin}"));
    let svc_port = &svc["spec"]["ports"][0];
    assert_eq!(
        resolve_port(c, &svc_port["targetPort"]),
        port,
        "Service targetPort"
    );
    // The workers' APEX_URL is that Service.
    let (worigin, _, _, winv) = workers[0];
    let url = winv
        .env
        .get("APEX_URL")
        .cloned()
        .flatten()
        .or_else(|| winv.flag("--coordinator"))
        .unwrap_or_else(|| panic!("{worigin}: no coordinator URL"));
    let svc_name = svc["metadata"]["name"].as_str().expect("Service name");
    let expected = format!(
        "http://{svc_name}.{ns}.svc.cluster.local:{}",
        svc_port["port"].as_u64().expect("Service port")
    );
    assert!(
        url == expected
            || url
                == format!(
                    "http://{svc_name}:{}",
                    svc_port["port"].as_u64().unwrap_or(0)
                ),
        "{worigin}: APEX_URL {url} is not the coordinators' Service ({expected})"
    );
    // The worker's token is the coordinators' fleet-wide worker token.
    assert_eq!(
        winv.env.get("APEX_TOKEN"),
        inv.env.get("APEX_WORKER_TOKEN"),
        "{worigin}: APEX_TOKEN is not the coordinators' APEX_WORKER_TOKEN"
    );
    assert!(
        !winv.env.contains_key("APEX_ADMIN_TOKEN"),
        "{worigin}: workers must not get the admin token"
    );

    // The autoscalers point at the worker Deployment.
    let worker_name = workers[0].1["metadata"]["name"]
        .as_str()
        .expect("worker name");
    let so = of_kind(&m, "ScaledObject");
    assert_eq!(so.len(), 1, "one KEDA ScaledObject");
    assert_eq!(
        so[0]["spec"]["scaleTargetRef"]["name"].as_str(),
        Some(worker_name),
        "ScaledObject target"
    );
    let trig = &so[0]["spec"]["triggers"][0];
    assert_eq!(
        trig["type"].as_str(),
        Some("postgresql"),
        "KEDA trigger type"
    );
    let auth = kind_named(
        &m,
        "TriggerAuthentication",
        trig["authenticationRef"]["name"]
            .as_str()
            .expect("authenticationRef"),
    );
    let Value::Sequence(refs) = &auth["spec"]["secretTargetRef"] else {
        panic!("TriggerAuthentication without secretTargetRef")
    };
    for r in refs {
        let secret = keys(&m, "Secret", r["name"].as_str().expect("secret name"));
        let value = secret
            .get(r["key"].as_str().expect("key"))
            .cloned()
            .flatten()
            .unwrap_or_else(|| {
                panic!(
                    "TriggerAuthentication: no key {:?} in Secret {:?}",
                    r["key"], r["name"]
                )
            });
        if r["parameter"] == "connection" {
            assert_eq!(
                Some(&Some(value)),
                inv.env.get("APEX_DATABASE_URL"),
                "KEDA polls another database than the coordinators'"
            );
        }
    }
    for hpa in of_kind(&m, "HorizontalPodAutoscaler") {
        assert_eq!(
            hpa["spec"]["scaleTargetRef"]["name"].as_str(),
            Some(worker_name),
            "HPA target"
        );
    }
    // Placeholder secrets say so.
    for s in of_kind(&m, "Secret") {
        let Value::Mapping(data) = &s["stringData"] else {
            continue;
        };
        for (k, v) in data {
            let v = text(v).unwrap_or_default();
            if k.as_str()
                .is_some_and(|k| k.contains("TOKEN") || k.contains("PASSWORD"))
            {
                assert!(
                    v.contains("REPLACE-ME"),
                    "Secret {:?} key {k:?}: example values must be marked REPLACE-ME",
                    s["metadata"]["name"]
                );
            }
        }
    }
}

// ---------------------------------------------------------------- operations

/// The host address of a compose `ports` entry (`HOST:PUBLISHED:CONTAINER`),
/// with `${VAR:-default}` read as its default.
fn published_host(entry: &str) -> String {
    let host = if let Some(rest) = entry.strip_prefix("${") {
        let (var, _) = rest.split_once('}').expect("a closing brace");
        var.split_once(":-")
            .map(|(_, d)| d)
            .unwrap_or("")
            .to_owned()
    } else {
        let parts: Vec<&str> = entry.split(':').collect();
        if parts.len() == 3 {
            parts[0].to_owned()
        } else {
            String::new()
        }
    };
    host
}

#[test]
fn compose_publishes_on_loopback_limits_resources_and_keeps_the_password_out_of_the_url() {
    let c = compose();
    let example = env_file(".env.example");
    let apex = compose_apex_services(&c);
    let Value::Mapping(services) = &c["services"] else {
        panic!("no services")
    };
    for (name, svc) in services {
        let name = text(name).expect("service name");
        // Resource limits everywhere.
        let limits = &svc["deploy"]["resources"]["limits"];
        assert!(
            text(&limits["cpus"]).is_some() && text(&limits["memory"]).is_some(),
            "{name}: no deploy.resources.limits (cpus and memory)"
        );
        // Published ports: loopback unless the operator says otherwise.
        for p in strings(&svc["ports"]) {
            let host = published_host(&p);
            assert_eq!(
                host, "127.0.0.1",
                "{name}: port {p} is published on {host:?} by default, not 127.0.0.1 only"
            );
            if let Some(rest) = p.strip_prefix("${") {
                let var: String = rest
                    .chars()
                    .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                    .collect();
                assert_eq!(
                    example.get(&var).map(String::as_str),
                    Some("127.0.0.1"),
                    "{name}: .env.example sets {var} to another address than the default"
                );
            }
        }
    }
    let coordinators: Vec<&(String, Value, Invocation)> =
        apex.iter().filter(|a| a.2.sub() == "serve").collect();
    for (name, _, inv) in &coordinators {
        // The password is not in the URL: PGPASSWORD carries it.
        let url = inv
            .env
            .get("APEX_DATABASE_URL")
            .cloned()
            .flatten()
            .expect("APEX_DATABASE_URL");
        let userinfo = url
            .split_once("://")
            .and_then(|(_, rest)| rest.split_once('@'))
            .map(|(u, _)| u)
            .unwrap_or_default();
        assert!(
            !userinfo.contains(':') && !url.contains("PASSWORD"),
            "{name}: the database URL holds the password ({url}); pass it as PGPASSWORD"
        );
        let pw = inv.env.get("PGPASSWORD").cloned().flatten();
        assert!(
            pw.as_deref()
                .is_some_and(|p| p.contains("${POSTGRES_PASSWORD")),
            "{name}: PGPASSWORD is not the database's POSTGRES_PASSWORD: {pw:?}"
        );
        assert!(
            help("serve").contains("PGPASSWORD"),
            "`apex serve --help` does not say it reads PGPASSWORD"
        );
    }
    for (name, svc, inv) in apex.iter().filter(|a| a.2.sub() == "worker") {
        // Threads from the environment, and as many CPUs.
        let threads = inv
            .flag("--threads")
            .unwrap_or_else(|| panic!("{name}: no --threads (it would take every host core)"));
        assert!(
            threads.starts_with("${") && threads.contains(":-"),
            "{name}: --threads {threads} is not taken from the environment (${{VAR:-default}})"
        );
        let var: String = threads[2..]
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        let n: usize = example
            .get(&var)
            .unwrap_or_else(|| panic!(".env.example does not set {var}"))
            .parse()
            .unwrap_or_else(|e| panic!(".env.example {var}: {e}"));
        assert!(n >= 1);
        assert_eq!(
            text(&svc["deploy"]["resources"]["limits"]["cpus"]).as_deref(),
            Some(threads.as_str()),
            "{name}: the CPU limit is not the thread count"
        );
        // Waits for healthy coordinators, each of which has a health check.
        for (cname, csvc, _) in &coordinators {
            assert_eq!(
                svc["depends_on"][cname.as_str()]["condition"].as_str(),
                Some("service_healthy"),
                "{name}: does not wait for a healthy {cname}"
            );
            assert!(
                !csvc["healthcheck"]["test"].is_null(),
                "{cname}: no health check to wait for"
            );
        }
        // Its own health check reads the --alive-file it writes.
        let alive = inv
            .flag("--alive-file")
            .unwrap_or_else(|| panic!("{name}: no --alive-file for its health check"));
        let hc = strings(&svc["healthcheck"]["test"]).join(" ");
        assert!(
            hc.contains(&alive),
            "{name}: the health check does not read {alive}: {hc}"
        );
    }
}

/// Does `selector` (matchLabels) select a pod with `labels`?
fn selects(selector: &Value, labels: &Value) -> bool {
    let Value::Mapping(sel) = &selector["matchLabels"] else {
        return false;
    };
    !sel.is_empty() && sel.iter().all(|(k, v)| &labels[k] == v)
}

#[test]
fn kubernetes_spreads_coordinators_waits_for_their_start_and_fences_the_database() {
    let m = manifests();
    let apex = k8s_apex_containers(&m);
    let (origin, dep, c, _) = apex
        .iter()
        .find(|a| a.3.sub() == "serve")
        .expect("a coordinator");
    let pod_labels = &dep["spec"]["template"]["metadata"]["labels"];
    let pod = &dep["spec"]["template"]["spec"];
    // Over nodes: a hard topology spread (or required anti-affinity) on the
    // node name, selecting the coordinators themselves.
    let spread = match &pod["topologySpreadConstraints"] {
        Value::Sequence(cs) => cs.iter().any(|t| {
            t["topologyKey"] == "kubernetes.io/hostname"
                && t["whenUnsatisfiable"] == "DoNotSchedule"
                && t["maxSkew"].as_u64() == Some(1)
                && selects(&t["labelSelector"], pod_labels)
        }),
        _ => false,
    };
    let anti = match &pod["affinity"]["podAntiAffinity"]
        ["requiredDuringSchedulingIgnoredDuringExecution"]
    {
        Value::Sequence(rs) => rs.iter().any(|r| {
            r["topologyKey"] == "kubernetes.io/hostname" && selects(&r["labelSelector"], pod_labels)
        }),
        _ => false,
    };
    assert!(
        spread || anti,
        "{origin}: the coordinators are not spread over nodes"
    );
    // The disruption budget covers them.
    assert!(
        of_kind(&m, "PodDisruptionBudget")
            .iter()
            .any(|p| selects(&p["spec"]["selector"], pod_labels)),
        "{origin}: no PodDisruptionBudget"
    );
    // A startup probe on /readyz holds the liveness probe off while the
    // database is opened (the coordinator listens at once).
    let sp = &c["startupProbe"];
    assert_eq!(
        sp["httpGet"]["path"].as_str(),
        Some("/readyz"),
        "{origin}: no startupProbe on /readyz"
    );
    let budget =
        sp["periodSeconds"].as_u64().unwrap_or(10) * sp["failureThreshold"].as_u64().unwrap_or(3);
    assert!(
        budget >= 60,
        "{origin}: the startup probe gives the database only {budget} s"
    );

    // The worker: a liveness probe that reads the file it writes, on a
    // writable volume (the root filesystem is read-only).
    let (worigin, _, wc, winv) = apex
        .iter()
        .find(|a| a.3.sub() == "worker")
        .expect("a worker");
    let alive = winv
        .flag("--alive-file")
        .unwrap_or_else(|| panic!("{worigin}: no --alive-file"));
    let probe = strings(&wc["livenessProbe"]["exec"]["command"]).join(" ");
    assert!(
        probe.contains(&alive),
        "{worigin}: the liveness probe does not read {alive}: {probe}"
    );
    let Value::Sequence(mounts) = &wc["volumeMounts"] else {
        panic!("{worigin}: no volume for the alive file")
    };
    assert!(
        mounts.iter().any(|v| v["mountPath"]
            .as_str()
            .is_some_and(|p| alive.starts_with(&format!("{}/", p.trim_end_matches('/'))))),
        "{worigin}: {alive} is on the read-only root filesystem"
    );

    // The database answers only the coordinators (and KEDA's operator).
    let pg_labels =
        &kind_named(&m, "StatefulSet", "postgres")["spec"]["template"]["metadata"]["labels"];
    let worker_labels = &apex
        .iter()
        .find(|a| a.3.sub() == "worker")
        .expect("worker")
        .1["spec"]["template"]["metadata"]["labels"];
    let policies: Vec<&Value> = of_kind(&m, "NetworkPolicy")
        .into_iter()
        .filter(|p| selects(&p["spec"]["podSelector"], pg_labels))
        .collect();
    assert_eq!(policies.len(), 1, "one NetworkPolicy on the database pods");
    let np = policies[0];
    assert!(
        strings(&np["spec"]["policyTypes"]).contains(&"Ingress".to_owned()),
        "the database's NetworkPolicy does not restrict ingress"
    );
    let Value::Sequence(rules) = &np["spec"]["ingress"] else {
        panic!("the database's NetworkPolicy has no ingress rules (it would deny all)")
    };
    let mut coordinators_allowed = false;
    for rule in rules {
        let Value::Sequence(from) = &rule["from"] else {
            panic!("an ingress rule without `from` admits everyone: {rule:?}")
        };
        for peer in from {
            if peer["namespaceSelector"].is_null() {
                // A peer in the namespace: only the coordinators.
                assert!(
                    !selects(&peer["podSelector"], worker_labels)
                        && !peer["podSelector"].is_null()
                        && selects(&peer["podSelector"], pod_labels),
                    "the database admits other pods than the coordinators: {peer:?}"
                );
                coordinators_allowed = true;
            } else {
                // Another namespace (KEDA): narrowed to named pods.
                assert!(
                    !peer["podSelector"].is_null(),
                    "the database admits a whole namespace: {peer:?}"
                );
            }
        }
        let Value::Sequence(ports) = &rule["ports"] else {
            panic!("an ingress rule without ports: {rule:?}")
        };
        assert!(ports.iter().all(|p| p["port"].as_u64() == Some(5432)));
    }
    assert!(
        coordinators_allowed,
        "the coordinators cannot reach the database"
    );
}

/// Replaces `from` by `to` in every string of a command.
fn with_path(cmd: &[String], from: &str, to: &str) -> Vec<String> {
    cmd.iter().map(|a| a.replace(from, to)).collect()
}

#[test]
fn worker_liveness_checks_pass_on_a_working_worker_and_fail_on_a_stale_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let m = manifests();
    let apex = k8s_apex_containers(&m);
    let (_, _, wc, winv) = apex
        .iter()
        .find(|a| a.3.sub() == "worker")
        .expect("a worker");
    let k8s_alive = winv.flag("--alive-file").expect("--alive-file");
    let k8s_probe = strings(&wc["livenessProbe"]["exec"]["command"]);
    let (_, wsvc, cinv) = compose_apex_services(&compose())
        .into_iter()
        .find(|a| a.2.sub() == "worker")
        .expect("a compose worker");
    let compose_alive = cinv.flag("--alive-file").expect("--alive-file");
    let compose_check: Vec<String> = strings(&wsvc["healthcheck"]["test"])
        .into_iter()
        .skip_while(|a| a == "CMD")
        .collect();
    // A coordinator on SQLite and a worker started with the manifest's
    // arguments (--alive-file moved to a temporary folder).
    let db = format!("sqlite://{}?mode=rwc", dir.path().join("apex.db").display());
    let worker_token = "deploy-files-worker-0123456789abcdef0123456789".to_owned();
    let (_serve, addr) = start_serve(
        "serve-alive",
        &["serve".to_owned()],
        &[
            ("APEX_DATABASE_URL", db),
            ("APEX_WORKER_TOKEN", worker_token.clone()),
        ],
        dir.path(),
    );
    let alive = dir.path().join("alive");
    let alive_s = alive.to_str().expect("path").to_owned();
    let mut args = with_path(&winv.args, &k8s_alive, &alive_s);
    args.extend(["--coordinator".to_owned(), format!("http://{addr}")]);
    args.extend(["--lease-wait-ms".to_owned(), "200".to_owned()]);
    let mut cmd = Command::new(APEX);
    cmd.args(&args)
        .env("APEX_TOKEN", &worker_token)
        .env_remove("APEX_URL");
    let mut worker = Proc::spawn("worker-alive", cmd, &dir.path().join("worker.stderr"));
    let run = |check: &[String]| -> bool {
        let (prog, rest) = check.split_first().expect("a command");
        Command::new(prog)
            .args(rest)
            .stderr(std::process::Stdio::null())
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    let checks = [
        (
            "deploy/worker.yaml livenessProbe",
            with_path(&k8s_probe, &k8s_alive, &alive_s),
        ),
        (
            "docker-compose.yml worker healthcheck",
            with_path(&compose_check, &compose_alive, &alive_s),
        ),
    ];
    let start = Instant::now();
    while !checks.iter().all(|(_, c)| run(c)) {
        assert!(
            worker.exited().is_none(),
            "the worker exited{}",
            worker.log_tail(20)
        );
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "the liveness checks do not pass on a working worker ({:?}){}",
            std::fs::read_to_string(&alive),
            worker.log_tail(20)
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    // The worker keeps the file fresh while it waits for work.
    let first = std::fs::read_to_string(&alive).expect("alive file");
    let t0 = Instant::now();
    while std::fs::read_to_string(&alive).expect("alive file") == first {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the worker does not rewrite its alive file"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(worker);
    // A worker whose loop stopped turning (here: gone) leaves a stale file.
    let stale = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .expect("clock")
        .as_secs()
        - 600;
    std::fs::write(&alive, format!("{stale}\n")).expect("write");
    for (origin, c) in &checks {
        assert!(!run(c), "{origin}: passes on a file 10 minutes old: {c:?}");
    }
    std::fs::remove_file(&alive).expect("remove");
    for (origin, c) in &checks {
        assert!(!run(c), "{origin}: passes without the file: {c:?}");
    }
}

// ---------------------------------------------------------------- real processes

/// Starts `apex` with `args`, but listening on a free local port (and `env`).
fn start_serve(
    name: &str,
    args: &[String],
    env: &[(&str, String)],
    dir: &Path,
) -> (Proc, SocketAddr) {
    let port = free_port();
    let addr: SocketAddr = ([127, 0, 0, 1], port).into();
    let mut args = args.to_vec();
    match args.iter().position(|a| a == "--bind") {
        Some(i) => args[i + 1] = addr.to_string(),
        None => args.extend(["--bind".to_owned(), addr.to_string()]),
    }
    let mut cmd = Command::new(APEX);
    cmd.args(&args).current_dir(dir);
    for var in [
        "APEX_URL",
        "APEX_TOKEN",
        "APEX_DATABASE_URL",
        "APEX_BIND",
        "APEX_ADMIN_TOKEN",
        "APEX_WORKER_TOKEN",
    ] {
        cmd.env_remove(var);
    }
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut proc = Proc::spawn(name, cmd, &dir.join(format!("{name}.stderr")));
    if let Err(e) = wait_listening(&mut proc, addr, Duration::from_secs(30)) {
        panic!("{e} (apex {}){}", args.join(" "), proc.log_tail(40));
    }
    (proc, addr)
}

#[test]
fn probe_paths_answer_200_from_apex_serve_started_as_the_files_start_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let m = manifests();
    let mut runs: Vec<(String, Vec<String>, Vec<String>)> = Vec::new();
    let mut health_checks: Vec<(String, String, u16)> = Vec::new();
    for (origin, _, c, inv) in k8s_apex_containers(&m) {
        if inv.sub() == "serve" {
            let paths = ["readinessProbe", "livenessProbe"]
                .iter()
                .filter_map(|p| c[*p]["httpGet"]["path"].as_str().map(str::to_owned))
                .collect();
            runs.push((origin, inv.args.clone(), paths));
        }
    }
    for (name, svc, inv) in compose_apex_services(&compose()) {
        if inv.sub() == "serve" {
            let test = strings(&svc["healthcheck"]["test"]);
            let hc = test.join(" ");
            if let [cmd, bash, dash_c, script] = test.as_slice() {
                assert_eq!(
                    (cmd.as_str(), bash.as_str(), dash_c.as_str()),
                    ("CMD", "bash", "-c"),
                    "compose {name}: health check form"
                );
                health_checks.push((format!("compose {name}"), script.clone(), inv.bind_port()));
            }
            let paths = ["/readyz", "/healthz"]
                .iter()
                .filter(|p| hc.contains(**p))
                .map(|p| (*p).to_owned())
                .collect();
            runs.push((format!("compose {name}"), inv.args.clone(), paths));
        }
    }
    runs.push(("Dockerfile CMD".into(), dockerfile().cmd, Vec::new()));
    assert!(runs.len() >= 3, "{runs:?}");
    let hpa_metrics: Vec<String> = of_kind(&m, "HorizontalPodAutoscaler")
        .iter()
        .map(|h| {
            h["spec"]["metrics"][0]["external"]["metric"]["name"]
                .as_str()
                .expect("HPA metric name")
                .to_owned()
        })
        .collect();
    for (i, (origin, args, paths)) in runs.iter().enumerate() {
        let db = format!(
            "sqlite://{}?mode=rwc",
            dir.path().join(format!("apex-{i}.db")).display()
        );
        let (mut proc, addr) = start_serve(
            &format!("serve-{i}"),
            args,
            &[("APEX_DATABASE_URL", db)],
            dir.path(),
        );
        for path in paths
            .iter()
            .map(String::as_str)
            .chain(["/healthz", "/readyz"])
        {
            let answer = http_get(addr, path, None);
            assert!(
                matches!(answer, Ok((200, _))),
                "{origin}: GET {path} answered {answer:?}{}",
                proc.log_tail(40)
            );
        }
        // A compose health check is a real command: it passes against the
        // running coordinator and fails against a closed port.
        if let Some((_, hc, in_files)) = health_checks.iter().find(|(o, _, _)| o == origin) {
            let script = |port: u16| {
                hc.replace(
                    &format!("/dev/tcp/127.0.0.1/{in_files}"),
                    &format!("/dev/tcp/127.0.0.1/{port}"),
                )
            };
            let run = |port: u16| {
                Command::new("bash")
                    .args(["-c", &script(port)])
                    .stderr(std::process::Stdio::null())
                    .status()
                    .map(|s| s.success())
                    .unwrap_or(false)
            };
            assert!(
                run(addr.port()),
                "{origin}: the health check fails against a ready coordinator: {hc}{}",
                proc.log_tail(20)
            );
            assert!(
                !run(free_port()),
                "{origin}: the health check passes against a closed port: {hc}"
            );
        }
        // The HPA alternative's metric is a real gauge of /metrics.
        let (_, page) = http_get(addr, "/metrics", None).expect("GET /metrics");
        for name in &hpa_metrics {
            assert!(
                metric(&page, name).is_some(),
                "{origin}: /metrics has no {name}:\n{page}"
            );
        }
        assert!(
            proc.exited().is_none(),
            "{origin}: apex serve exited{}",
            proc.log_tail(40)
        );
    }
}

/// Runs a client command against a coordinator; its stdout.
fn cli(addr: SocketAddr, token: &str, args: &[&str]) -> String {
    let out = Command::new(APEX)
        .args(args)
        .env("APEX_URL", format!("http://{addr}"))
        .env("APEX_TOKEN", token)
        .output()
        .expect("run apex");
    assert!(
        out.status.success(),
        "`apex {}` failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn keda_query_counts_the_queue_on_the_real_postgres_schema() {
    let m = manifests();
    let so = of_kind(&m, "ScaledObject");
    let query = so[0]["spec"]["triggers"][0]["metadata"]["query"]
        .as_str()
        .expect("the KEDA query")
        .to_owned();
    let Some(db) = PgDb::fresh("apex_deploy") else {
        return;
    };
    let dir = tempfile::tempdir().expect("temp dir");
    let (coord, _, _, inv) = k8s_apex_containers(&m)
        .into_iter()
        .find(|a| a.3.sub() == "serve")
        .expect("a coordinator");
    let admin = "deploy-files-admin-0123456789abcdef0123456789".to_owned();
    let (mut proc, addr) = start_serve(
        "serve-pg",
        &inv.args,
        &[
            ("APEX_DATABASE_URL", db.url.clone()),
            ("APEX_ADMIN_TOKEN", admin.clone()),
        ],
        dir.path(),
    );
    let fail = |msg: String, proc: &Proc| -> ! {
        panic!(
            "{msg}\n(database {}, coordinator as in {coord}){}",
            db.url,
            proc.log_tail(40)
        )
    };
    // The migrations are applied once the coordinator answers.
    match http_get(addr, "/readyz", None) {
        Ok((200, _)) => {}
        other => fail(format!("/readyz: {other:?}"), &proc),
    }
    let count = |proc: &Proc| -> i64 {
        match db.query(&query) {
            Ok(out) => {
                let lines: Vec<&str> = out.lines().filter(|l| !l.trim().is_empty()).collect();
                match lines.as_slice() {
                    [one] => one.trim().parse().unwrap_or_else(|e| {
                        fail(
                            format!("the KEDA query answered {one:?}, not an integer: {e}"),
                            proc,
                        )
                    }),
                    _ => fail(
                        format!(
                            "the KEDA query answered {} rows, not one: {out:?}",
                            lines.len()
                        ),
                        proc,
                    ),
                }
            }
            Err(e) => fail(
                format!("the KEDA query fails on the real schema: {e}\n{query}"),
                proc,
            ),
        }
    };
    assert_eq!(count(&proc), 0, "an empty database has no queue");
    // A job with no worker: its whole first generation is queued.
    let submitter = cli(
        addr,
        &admin,
        &["token", "create", "--team", "deploy", "--role", "submitter"],
    )
    .lines()
    .last()
    .unwrap_or_default()
    .trim()
    .to_owned();
    let job = dir.path().join("job.json");
    std::fs::write(&job, r#"{"name": "keda", "problem": {"name": "zdt1"}, "algorithm": {"population": 12, "generations": 3, "seed": 2}}"#).expect("write job");
    let id = cli(
        addr,
        &submitter,
        &["job", "submit", job.to_str().expect("path")],
    )
    .lines()
    .last()
    .unwrap_or_default()
    .trim()
    .to_owned();
    let start = Instant::now();
    loop {
        let n = count(&proc);
        let (_, page) = http_get(addr, "/metrics", None).unwrap_or_default();
        let gauge = metric(&page, "apex_queue_depth");
        if n == 12 && gauge == Some(12.0) {
            break;
        }
        if start.elapsed() > Duration::from_secs(20) {
            fail(format!("job {id}: the KEDA query counts {n}, apex_queue_depth is {gauge:?}; both should be the 12 queued candidates"), &proc);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        proc.exited().is_none(),
        "apex serve exited{}",
        proc.log_tail(40)
    );
}

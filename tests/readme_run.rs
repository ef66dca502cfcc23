//! The new user's first command: the one under "## Run" in README.md, run in
//! a fresh `git clone` of this repository, brings the dashboard up.
//!
//! The command is read out of the *clone's* README (the first ```sh block
//! after `## Run`), so the README cannot drift from what works, and the
//! clone holds only committed files: the test fails until the README and the
//! dashboard's assets are committed, and it checks that the page and assets
//! the binary serves are byte for byte the committed ones.
//!
//! The command must have the shape `cargo run [--release] -p apex -- <args>`.
//! Building the clone from scratch would cost minutes of CI time for no
//! extra assurance (the workspace build already compiled the same sources),
//! so `<args>` run with the binary Cargo built for this test
//! (`CARGO_BIN_EXE_apex`), in the clone's folder, with `APEX_BIND` on a free
//! port.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Kills the process when dropped, also when an assertion fails.
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The repository to clone: this workspace, or `APEX_README_RUN_REPO` (a
/// path or URL), e.g. to try a branch's commit without checking it out.
fn repository() -> PathBuf {
    std::env::var_os("APEX_README_RUN_REPO")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
}

/// The first line of the first ```sh block after the `## Run` heading.
fn run_command(readme: &str) -> Option<String> {
    let mut lines = readme
        .lines()
        .skip_while(|l| l.trim_end() != "## Run")
        .skip(1)
        .take_while(|l| !l.starts_with("## "));
    lines.find(|l| l.trim_start().starts_with("```sh"))?;
    lines
        .next()
        .map(|l| l.trim().to_owned())
        .filter(|l| !l.is_empty() && !l.starts_with("```"))
}

/// `<args>` of `cargo run [--release] -p apex -- <args>`.
fn apex_args(command: &str) -> Result<Vec<String>, String> {
    let words: Vec<&str> = command.split_whitespace().collect();
    let rest = match words.as_slice() {
        ["cargo", "run", "--release", "-p", "apex", "--", rest @ ..] => rest,
        ["cargo", "run", "-p", "apex", "--", rest @ ..] => rest,
        _ => {
            return Err(format!(
                "`{command}` is not `cargo run [--release] -p apex -- <args>`"
            ))
        }
    };
    if rest.is_empty() {
        return Err(format!("`{command}` gives apex no arguments"));
    }
    Ok(rest.iter().map(|s| s.to_string()).collect())
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

#[test]
fn the_command_is_found_and_checked() {
    let readme = "# X\n\n## Run\n\ntext\n\n```sh\ncargo run --release -p apex -- up --demo\n```\n\n## Next\n```sh\nno\n```\n";
    let c = run_command(readme).expect("command");
    assert_eq!(apex_args(&c).expect("args"), ["up", "--demo"]);
    assert!(run_command("## Other\n```sh\ncargo run -p apex -- up\n```\n").is_none());
    assert!(apex_args("cargo run -p other -- up").is_err());
    assert!(apex_args("cargo run -p apex --").is_err());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readme_run_command_brings_the_dashboard_up_from_a_clean_clone() {
    let root = repository();
    let in_git = Command::new("git")
        .arg("-C")
        .arg(&root)
        .args(["rev-parse", "--is-inside-work-tree"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !in_git {
        let msg = "git or the repository's .git is missing: cannot clone";
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{msg}");
        }
        eprintln!("skipping: {msg}");
        return;
    }
    let tmp = tempfile::tempdir().expect("tempdir");
    let clone = tmp.path().join("apex");
    let status = Command::new("git")
        .args(["clone", "--quiet", "--no-hardlinks"])
        .arg(&root)
        .arg(&clone)
        .status()
        .expect("git clone");
    assert!(status.success(), "git clone failed");

    let readme = std::fs::read_to_string(clone.join("README.md")).expect("README.md in the clone");
    let command =
        run_command(&readme).expect("the committed README.md has a ```sh block under `## Run`");
    let args = apex_args(&command).unwrap_or_else(|e| panic!("{e}"));

    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let child = Command::new(env!("CARGO_BIN_EXE_apex"))
        .args(&args)
        .current_dir(&clone)
        .env("APEX_BIND", format!("127.0.0.1:{port}"))
        .env_remove("APEX_ADMIN_TOKEN")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start apex");
    let mut running = Running(child);

    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(20))
        .build()
        .expect("client");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(r) = http.get(format!("{base}/healthz")).send().await {
            if r.status().is_success() {
                break;
            }
        }
        if let Ok(Some(status)) = running.0.try_wait() {
            panic!("`apex {}` exited with {status}", args.join(" "));
        }
        assert!(Instant::now() < deadline, "/healthz did not answer");
        tokio::time::sleep(Duration::from_millis(150)).await;
    }

    // The page and the assets are the committed ones.
    let page = http.get(format!("{base}/")).send().await.expect("GET /");
    assert_eq!(page.status(), reqwest::StatusCode::OK);
    assert!(page.headers()["content-type"]
        .to_str()
        .unwrap_or_default()
        .starts_with("text/html"));
    let html = page.text().await.expect("html");
    let assets = clone.join("crates/apex-dashboard/assets");
    let committed_html = std::fs::read_to_string(assets.join("index.html"))
        .expect("the dashboard's index.html is committed");
    let version = html
        .split("/assets/app.js?v=")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .expect("the page links its script");
    assert_eq!(html, committed_html.replace("{{version}}", version));
    for asset in ["app.js", "app.css", "favicon.svg"] {
        let served = http
            .get(format!("{base}/assets/{asset}"))
            .send()
            .await
            .expect("asset")
            .text()
            .await
            .expect("asset body");
        let committed = std::fs::read_to_string(assets.join(asset))
            .unwrap_or_else(|_| panic!("{asset} is committed"));
        assert!(
            served == committed,
            "{asset} differs from the committed file"
        );
    }

    // The demo jobs, through the API, with the token `apex up` kept.
    let token_file = clone.join("apex-data/admin-token");
    let token = std::fs::read_to_string(&token_file)
        .unwrap_or_else(|_| panic!("{} was written", token_file.display()))
        .trim()
        .to_owned();
    let jobs: Vec<apex_proto::JobView> = http
        .get(format!("{base}/api/v1/jobs"))
        .bearer_auth(&token)
        .send()
        .await
        .expect("jobs")
        .json()
        .await
        .expect("job list");
    let names: Vec<&str> = jobs.iter().map(|j| j.name.as_str()).collect();
    if args.iter().any(|a| a == "--demo") {
        assert!(
            names.contains(&"paper-corner") && names.contains(&"zdt1-demo"),
            "{names:?}"
        );
        let corner = jobs
            .iter()
            .find(|j| j.name == "paper-corner")
            .expect("corner");
        assert_eq!(corner.algorithm.population, 100);
        assert_eq!(corner.algorithm.generations, Some(100));
    }

    let _ = Command::new("kill")
        .args(["-TERM", &running.0.id().to_string()])
        .status();
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        if let Ok(Some(status)) = running.0.try_wait() {
            assert!(status.success(), "apex exited with {status} on SIGTERM");
            return;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    panic!("apex did not stop on SIGTERM");
}

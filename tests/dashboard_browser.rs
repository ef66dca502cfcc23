//! The dashboard in a real browser: `apex up --demo` on a free port, headless
//! Chromium driven over W3C WebDriver (Debian's `chromium` and
//! `chromium-driver`), from signing in to a solution's figures.
//!
//! The WebDriver client is a few HTTP calls over `reqwest` rather than a
//! WebDriver crate: it needs a dozen commands, and the HTTP stack is built
//! already. Screenshots of every page land in `target/dashboard-screenshots/`
//! for a person to look at. Without Chromium the test skips with a message,
//! except on CI (`CI=true`), where it fails.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine as _;
use serde_json::{json, Value};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// The W3C name of an element reference in WebDriver answers.
const ELEMENT_KEY: &str = "element-6066-11e4-a52e-4f735466cecf";

/// Kills every process it holds when dropped, also when an assertion fails,
/// and the browser chromedriver started (found by its private profile folder:
/// chromedriver puts Chromium in a process group of its own, so killing the
/// driver would leave the browser running).
struct Processes(Vec<(&'static str, Child)>, Option<PathBuf>);

impl Processes {
    fn stop_gracefully(&mut self, name: &str) -> Option<std::process::ExitStatus> {
        let (_, child) = self.0.iter_mut().find(|(n, _)| *n == name)?;
        let _ = Command::new("kill")
            .args(["-TERM", &child.id().to_string()])
            .status();
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Ok(Some(status)) = child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        None
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for (_, child) in &mut self.0 {
            let _ = child.kill();
            let _ = child.wait();
        }
        if let Some(profile) = &self.1 {
            kill_processes_using(profile);
        }
    }
}

/// Kills the processes whose command line names `profile` (this test's own
/// Chromium, and nothing else: the folder is a fresh temporary one).
fn kill_processes_using(profile: &Path) {
    let needle = format!("--user-data-dir={}", profile.display());
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return;
    };
    for entry in entries.filter_map(Result::ok) {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        let cmdline = std::fs::read(entry.path().join("cmdline")).unwrap_or_default();
        if String::from_utf8_lossy(&cmdline).contains(&needle) {
            let _ = Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status();
        }
    }
}

/// The lines a process prints, read on a thread so its pipe never fills.
fn read_lines(out: impl std::io::Read + Send + 'static) -> std::sync::mpsc::Receiver<String> {
    use std::io::BufRead;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

fn screenshot_dir() -> PathBuf {
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    let dir = target.join("dashboard-screenshots");
    std::fs::create_dir_all(&dir).expect("screenshot folder");
    dir
}

/// A W3C WebDriver session.
struct Browser {
    http: reqwest::Client,
    session: String,
    base: String,
}

impl Browser {
    async fn call(&self, method: reqwest::Method, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}/session/{}{}", self.base, self.session, path);
        let mut req = self.http.request(method, &url);
        if let Some(b) = body {
            req = req.json(&b);
        }
        let r = req.send().await.expect("webdriver request");
        let v: Value = r.json().await.expect("webdriver answer");
        let value = v.get("value").cloned().unwrap_or(Value::Null);
        if let Some(err) = value.get("error") {
            panic!("webdriver {path}: {err}: {}", value["message"]);
        }
        value
    }

    async fn goto(&self, url: &str) {
        self.call(reqwest::Method::POST, "/url", Some(json!({ "url": url })))
            .await;
    }

    async fn js(&self, script: &str) -> Value {
        self.call(
            reqwest::Method::POST,
            "/execute/sync",
            Some(json!({ "script": script, "args": [] })),
        )
        .await
    }

    /// Evaluates `script` (a function body returning a value) until it gives
    /// something other than null/false/0/"", or panics after `timeout`.
    async fn wait(&self, what: &str, script: &str, timeout: Duration) -> Value {
        let deadline = Instant::now() + timeout;
        loop {
            let v = self.js(script).await;
            let ok = match &v {
                Value::Null => false,
                Value::Bool(b) => *b,
                Value::Number(n) => n.as_f64().unwrap_or(0.0) != 0.0,
                Value::String(s) => !s.is_empty(),
                _ => true,
            };
            if ok {
                return v;
            }
            if Instant::now() > deadline {
                let page = self
                    .js("return document.getElementById('app').innerText.slice(0, 2000)")
                    .await;
                panic!("timed out waiting for {what}; the page shows:\n{page}");
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    async fn find(&self, css: &str) -> String {
        let v = self
            .call(
                reqwest::Method::POST,
                "/element",
                Some(json!({ "using": "css selector", "value": css })),
            )
            .await;
        v[ELEMENT_KEY]
            .as_str()
            .unwrap_or_else(|| panic!("no element {css}: {v}"))
            .to_owned()
    }

    async fn click(&self, css: &str) {
        let el = self.find(css).await;
        self.call(
            reqwest::Method::POST,
            &format!("/element/{el}/click"),
            Some(json!({})),
        )
        .await;
    }

    async fn type_into(&self, css: &str, text: &str) {
        let el = self.find(css).await;
        self.call(
            reqwest::Method::POST,
            &format!("/element/{el}/clear"),
            Some(json!({})),
        )
        .await;
        self.call(
            reqwest::Method::POST,
            &format!("/element/{el}/value"),
            Some(json!({ "text": text })),
        )
        .await;
    }

    /// A real mouse click (W3C actions) at viewport coordinates.
    /// A real mouse click on a front point found by [`HOTSPOTS`], at the
    /// pixel its centre rounds to.
    async fn click_spot(&self, spot: &Value) {
        self.click_at(
            spot["x"].as_f64().unwrap_or(0.0).round() as i64,
            spot["y"].as_f64().unwrap_or(0.0).round() as i64,
        )
        .await;
    }

    async fn click_at(&self, x: i64, y: i64) {
        self.call(
            reqwest::Method::POST,
            "/actions",
            Some(json!({ "actions": [{
                "type": "pointer", "id": "mouse", "parameters": { "pointerType": "mouse" },
                "actions": [
                    { "type": "pointerMove", "duration": 0, "origin": "viewport", "x": x, "y": y },
                    { "type": "pointerDown", "button": 0 },
                    { "type": "pointerUp", "button": 0 }
                ]
            }] })),
        )
        .await;
    }

    /// The text of the open `confirm()` dialog, then accepts or dismisses it.
    async fn answer_dialog(&self, accept: bool) -> String {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            let url = format!("{}/session/{}/alert/text", self.base, self.session);
            let v: Value = self
                .http
                .get(&url)
                .send()
                .await
                .expect("alert text")
                .json()
                .await
                .expect("alert answer");
            if let Some(text) = v["value"].as_str() {
                let verb = if accept { "accept" } else { "dismiss" };
                self.call(
                    reqwest::Method::POST,
                    &format!("/alert/{verb}"),
                    Some(json!({})),
                )
                .await;
                return text.to_owned();
            }
            assert!(Instant::now() < deadline, "no dialog opened: {v}");
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }

    async fn screenshot(&self, name: &str) {
        let v = self.call(reqwest::Method::GET, "/screenshot", None).await;
        let png = base64::engine::general_purpose::STANDARD
            .decode(v.as_str().expect("base64 screenshot"))
            .expect("png");
        let path = screenshot_dir().join(name);
        std::fs::write(&path, png).expect("write screenshot");
        eprintln!("screenshot: {}", path.display());
    }

    async fn close(&self) {
        let _ = self
            .http
            .delete(format!("{}/session/{}", self.base, self.session))
            .send()
            .await;
    }
}

async fn wait_http_ok(http: &reqwest::Client, url: &str, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(r) = http.get(url).send().await {
            if r.status().is_success() {
                return;
            }
        }
        assert!(Instant::now() < deadline, "{url} did not answer in time");
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
}

/// Counts the drawing elements and finds the axis texts of the SVG inside `box_id`.
fn svg_stats(box_id: &str) -> String {
    format!(
        "const s = document.querySelector('#{box_id} svg'); if (!s) return null; \
         return {{ lines: s.querySelectorAll('polyline, path, line').length, \
                   circles: s.querySelectorAll('circle').length, \
                   texts: Array.from(s.querySelectorAll('text')).map(t => t.textContent), \
                   width: s.getBoundingClientRect().width }};"
    )
}

/// The smallest rendered size [CSS px] of the texts of the SVG inside
/// `box_id`: the font size in the SVG's units times its scale on screen.
fn smallest_text_px(box_id: &str) -> String {
    format!(
        "const s = document.querySelector('#{box_id} svg'); if (!s) return null; \
         const k = s.getScreenCTM().a; \
         const sizes = Array.from(s.querySelectorAll('text')).filter(t => t.textContent.trim()) \
           .map(t => parseFloat(getComputedStyle(t).fontSize) * k); \
         return sizes.length ? Math.min(...sizes) : null;"
    )
}

/// Every hotspot of the front on the page: its candidate, the candidates it
/// stands for, its centre in viewport coordinates, and what
/// `elementFromPoint` finds there.
const HOTSPOTS: &str = "return Array.from(document.querySelectorAll('#front-plot svg circle.hotspot')).map(c => { \
      const r = c.getBoundingClientRect(); const x = r.left + r.width / 2, y = r.top + r.height / 2; \
      const hit = document.elementFromPoint(x, y); \
      const title = c.querySelector('title').textContent; \
      return { candidate: c.dataset.candidate, x, y, title, \
               hit: hit && hit.classList.contains('hotspot') ? hit.dataset.candidate : (hit ? hit.tagName : null), \
               hitRounded: (() => { const e = document.elementFromPoint(Math.round(x), Math.round(y)); \
                 return e && e.classList.contains('hotspot') ? e.dataset.candidate : null; })() }; })";

/// Clicks one point of the front on the page with a real mouse click. A
/// front's points may touch (hotspots of 2.5 px radius 5 px apart), and
/// a WebDriver element click lands on the first one's centre, where its
/// neighbour may be on top: the click goes to a point that is the topmost
/// element at the rounded pixel a mouse hits.
async fn click_a_front_point(b: &Browser) {
    b.js("document.querySelector('#front-plot').scrollIntoView()")
        .await;
    let spots = b.js(HOTSPOTS).await;
    let spot = spots
        .as_array()
        .and_then(|a| {
            a.iter()
                .find(|s| s["hitRounded"] == s["candidate"])
                .cloned()
        })
        .unwrap_or_else(|| panic!("no front point is topmost at its own centre: {spots}"));
    b.click_spot(&spot).await;
}

/// Opens the job page at `job_url`, checks that every point of its front is
/// the topmost element at its centre, clicks each one (a real mouse click;
/// a JS click at the exact centre where the point is under a pixel from
/// another) and checks that the page it opens is that solution's, with the
/// objectives the point shows. Returns the number of points.
async fn click_every_front_point(
    b: &Browser,
    job_url: &str,
    generation: u64,
    front: &apex_proto::FrontView,
) -> usize {
    b.goto(job_url).await;
    b.wait(
        "the finished front",
        &format!(
            "return document.querySelector('#front-plot').dataset.generation === '{}' \
               && document.querySelectorAll('#front-plot svg circle.hotspot').length > 0",
            generation
        ),
        Duration::from_secs(30),
    )
    .await;
    b.js("document.querySelector('#front-plot').scrollIntoView()")
        .await;
    let spots = b.js(HOTSPOTS).await;
    let spots = spots.as_array().expect("hotspots").clone();
    // Every point of the front has a spot (points drawn at one place share one).
    let titles: String = spots.iter().map(|s| s["title"].to_string()).collect();
    for p in &front.points {
        assert!(
            titles.contains(&format!("solution {}", p.candidate_id))
                || titles.contains(&format!(", {}", p.candidate_id)),
            "candidate {} has no hotspot",
            p.candidate_id
        );
    }
    for s in &spots {
        assert_eq!(
            s["hit"], s["candidate"],
            "the point at its centre is another: {s}"
        );
    }
    let mut scripted = 0;
    for s in &spots {
        let candidate = s["candidate"].as_str().expect("candidate").to_owned();
        b.js("document.querySelector('#front-plot').scrollIntoView()")
            .await;
        let here = b.js(HOTSPOTS).await;
        let spot = here
            .as_array()
            .and_then(|a| a.iter().find(|x| x["candidate"] == s["candidate"]).cloned())
            .expect("the spot again");
        if spot["hitRounded"] == spot["candidate"] {
            b.click_spot(&spot).await;
        } else {
            scripted += 1;
            b.js(&format!(
                "const x = {}, y = {}; document.elementFromPoint(x, y).dispatchEvent(new MouseEvent('click', {{ bubbles: true, clientX: x, clientY: y }}))",
                spot["x"], spot["y"]
            ))
            .await;
        }
        let opened = b
            .wait(
                "the clicked point's solution page",
                "const t = document.querySelector('#solution-title'); \
                 const w = document.querySelector('[data-testid=objective-1] .v'); \
                 return t && w && w.textContent !== '' ? { candidate: t.dataset.candidate, hash: location.hash, f1: w.textContent } : null;",
                Duration::from_secs(20),
            )
            .await;
        assert_eq!(
            opened["candidate"],
            json!(candidate),
            "clicked {s}, opened {opened}"
        );
        let p = front
            .points
            .iter()
            .find(|p| p.candidate_id.to_string() == candidate)
            .expect("a front point");
        assert_eq!(
            opened["f1"],
            json!(format!("{:.4}", p.objectives[0])),
            "the page shows the point's objectives"
        );
        b.goto(job_url).await;
        b.wait(
            "the front again",
            &format!(
                "return document.querySelector('#front-plot').dataset.generation === '{}'",
                generation
            ),
            Duration::from_secs(30),
        )
        .await;
    }
    eprintln!(
        "clicked all {} points of the front ({} of them closer than a pixel to another, clicked at their exact centre)",
        spots.len(),
        scripted
    );
    spots.len()
}

async fn api_get<T: serde::de::DeserializeOwned>(
    http: &reqwest::Client,
    base: &str,
    token: &str,
    path: &str,
) -> T {
    http.get(format!("{base}/api/v1{path}"))
        .bearer_auth(token)
        .send()
        .await
        .expect("GET")
        .json()
        .await
        .expect("JSON")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_in_headless_chromium() {
    if !Path::new(CHROMIUM).exists() || !Path::new(CHROMEDRIVER).exists() {
        let msg = format!(
            "{CHROMIUM} or {CHROMEDRIVER} is missing (apt-get install chromium chromium-driver)"
        );
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{msg}");
        }
        eprintln!("skipping the browser test: {msg}");
        return;
    }
    let started = Instant::now();
    let data = tempfile::tempdir().expect("data dir");
    let profile = tempfile::tempdir().expect("chromium profile");
    let downloads = tempfile::tempdir().expect("downloads");
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut procs = Processes(Vec::new(), Some(profile.path().to_path_buf()));
    let apex = Command::new(env!("CARGO_BIN_EXE_apex"))
        .args(["up", "--demo", "--threads", "2", "--bind"])
        .arg(format!("127.0.0.1:{port}"))
        .arg("--data")
        .arg(data.path())
        .env_remove("APEX_ADMIN_TOKEN")
        .env_remove("APEX_BIND")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start apex up");
    let mut apex = apex;
    let banner = read_lines(apex.stdout.take().expect("stdout"));
    procs.0.push(("apex", apex));
    let driver_port = free_port();
    let driver = Command::new(CHROMEDRIVER)
        .arg(format!("--port={driver_port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("start chromedriver");
    procs.0.push(("chromedriver", driver));

    let http = reqwest::Client::builder()
        .timeout(Duration::from_secs(30))
        .build()
        .expect("client");
    wait_http_ok(&http, &format!("{base}/healthz"), Duration::from_secs(60)).await;
    let token = std::fs::read_to_string(data.path().join("admin-token"))
        .expect("apex up keeps its token in DIR/admin-token")
        .trim()
        .to_owned();
    // The banner names the one-click URL with the same token.
    let deadline = Instant::now() + Duration::from_secs(30);
    let url_line = loop {
        let line = banner
            .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            .expect("apex up prints the dashboard URL");
        if line.trim_start().starts_with("Dashboard") {
            break line;
        }
    };
    assert!(
        url_line.contains(&format!("{base}/#token={token}")),
        "{url_line}"
    );
    let driver_base = format!("http://127.0.0.1:{driver_port}");
    wait_http_ok(
        &http,
        &format!("{driver_base}/status"),
        Duration::from_secs(30),
    )
    .await;

    let caps = json!({ "capabilities": { "alwaysMatch": {
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": CHROMIUM,
            "args": [
                "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-extensions", "--no-first-run",
                format!("--user-data-dir={}", profile.path().display()),
                "--window-size=1400,1000"
            ],
            "prefs": {
                "download.default_directory": downloads.path().display().to_string(),
                "download.prompt_for_download": false
            }
        }
    }}});
    let session: Value = http
        .post(format!("{driver_base}/session"))
        .json(&caps)
        .send()
        .await
        .expect("new session")
        .json()
        .await
        .expect("session answer");
    let session_id = session["value"]["sessionId"]
        .as_str()
        .unwrap_or_else(|| panic!("no session: {session}"))
        .to_owned();
    let b = Browser {
        http: http.clone(),
        session: session_id,
        base: driver_base.clone(),
    };
    // Headless Chromium saves downloads only when told where.
    b.call(
        reqwest::Method::POST,
        "/goog/cdp/execute",
        Some(json!({ "cmd": "Browser.setDownloadBehavior", "params": {
            "behavior": "allow", "downloadPath": downloads.path().display().to_string() } })),
    )
    .await;

    // Sign in with the token.
    b.goto(&format!("{base}/")).await;
    b.wait(
        "the sign-in form",
        "return document.querySelector('#sign-in-form') !== null",
        Duration::from_secs(10),
    )
    .await;
    b.screenshot("01-sign-in.png").await;
    b.type_into("#token-input", "not-a-token").await;
    b.click("#sign-in-button").await;
    b.wait(
        "a refused token",
        "return document.querySelector('#sign-in-error').textContent",
        Duration::from_secs(10),
    )
    .await;
    b.type_into("#token-input", &token).await;
    b.click("#sign-in-button").await;

    // The jobs list with both demo jobs.
    let names = b
        .wait(
            "both demo jobs in the list",
            "const r = Array.from(document.querySelectorAll('tr.job-row')).map(r => r.dataset.jobName); \
             return r.length >= 2 ? r : null;",
            Duration::from_secs(20),
        )
        .await;
    let names: Vec<&str> = names
        .as_array()
        .expect("names")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert!(
        names.contains(&"paper-corner") && names.contains(&"zdt1-demo"),
        "{names:?}"
    );
    b.wait(
        "a progress bar moving",
        "return Array.from(document.querySelectorAll('tr.job-row .progress .bar')).some(b => parseFloat(b.style.width) > 0)",
        Duration::from_secs(30),
    )
    .await;
    // The submit form checks before it sends and names the field: no
    // silent default for "abc", no parser's words for "-5".
    b.wait(
        "the problems from the API",
        "return document.querySelector('#submit-problem').dataset.ready === 'true' \
           && Array.from(document.querySelector('#submit-problem').options).map(o => o.value).includes('corner')",
        Duration::from_secs(20),
    )
    .await;
    let offered = b
        .js("return Array.from(document.querySelector('#submit-problem').options).map(o => o.value)")
        .await;
    let runnable: Vec<String> =
        api_get::<Vec<apex_proto::ProblemView>>(&http, &base, &token, "/problems")
            .await
            .into_iter()
            .filter(|p| !p.options_required)
            .map(|p| p.name)
            .collect();
    assert_eq!(
        offered,
        json!(runnable),
        "the form offers the API's problems"
    );
    let jobs_before = api_get::<Vec<apex_proto::JobView>>(&http, &base, &token, "/jobs")
        .await
        .len();
    for bad in ["abc", "-5", "4.5", "1"] {
        b.type_into("#submit-population", bad).await;
        b.click("#submit-button").await;
        let detail = b
            .wait(
                "the form's own message",
                "return document.querySelector('#submit-error').textContent",
                Duration::from_secs(10),
            )
            .await;
        assert_eq!(
            detail,
            json!("population must be a whole number ≥ 4"),
            "for {bad:?}"
        );
        assert_eq!(
            b.js(
                "return document.querySelector('#submit-population').getAttribute('aria-invalid')"
            )
            .await,
            json!("true")
        );
    }
    b.screenshot("02-jobs-form-invalid.png").await;
    b.type_into("#submit-population", "12").await;
    b.type_into("#submit-generations", "many").await;
    b.click("#submit-button").await;
    assert_eq!(
        b.js("return document.querySelector('#submit-error').textContent")
            .await,
        json!("generations must be a whole number ≥ 1")
    );
    assert_eq!(
        api_get::<Vec<apex_proto::JobView>>(&http, &base, &token, "/jobs")
            .await
            .len(),
        jobs_before,
        "nothing was sent"
    );
    // A small corner job from the form: its finished front is clicked point
    // by point below.
    b.js("document.querySelector('#submit-problem').value = 'corner'")
        .await;
    b.type_into("#submit-name", "test-corner").await;
    b.type_into("#submit-generations", "3").await;
    b.click("#submit-button").await;
    b.wait(
        "the job submitted",
        "return document.querySelector('#submit-ok').textContent.includes('test-corner')",
        Duration::from_secs(30),
    )
    .await;
    // Engineer units in the list: the corner's best section time [s] and
    // exit speed [km/h] against the baseline; a benchmark's objectives.
    let cells = b
        .wait(
            "the corner's best time and exit speed",
            "const r = document.querySelector(\"tr.job-row[data-job-name='paper-corner']\"); \
             const a = r && r.querySelector('[data-testid=best-1]').textContent, c = r && r.querySelector('[data-testid=best-2]').textContent; \
             return a && / s \\([+−]/.test(a) && / km\\/h \\([+−]/.test(c) ? [a, c] : null;",
            Duration::from_secs(60),
        )
        .await;
    eprintln!("paper-corner's best in the list: {cells}");
    let zdt_cell = b
        .js("return document.querySelector(\"tr.job-row[data-job-name='zdt1-demo'] [data-testid=best-1]\").textContent")
        .await;
    assert!(
        zdt_cell.as_str().unwrap_or_default().starts_with("f1 "),
        "{zdt_cell}"
    );
    b.screenshot("02-jobs.png").await;

    // The corner job: the front grows between two looks.
    b.click("tr.job-row[data-job-name='paper-corner'] a.job-link")
        .await;
    let first = b
        .wait(
            "the front with hotspots",
            "const s = document.querySelectorAll('#front-plot svg circle.hotspot'); \
             const g = document.querySelector('#front-plot').dataset.generation; \
             return s.length > 0 && g !== undefined ? { hotspots: s.length, generation: +g, \
               evaluations: document.querySelector('#job-evaluations').textContent } : null;",
            Duration::from_secs(30),
        )
        .await;
    let later = b
        .wait(
            "the front of a later generation",
            &format!(
                "const g = +document.querySelector('#front-plot').dataset.generation; \
                 const s = document.querySelectorAll('#front-plot svg circle.hotspot').length; \
                 return g > {} ? {{ hotspots: s, generation: g, \
                   evaluations: document.querySelector('#job-evaluations').textContent }} : null;",
                first["generation"]
            ),
            Duration::from_secs(30),
        )
        .await;
    let evals = |v: &Value| -> u64 {
        v["evaluations"]
            .as_str()
            .and_then(|t| t.split_whitespace().next())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0)
    };
    assert!(
        evals(&later) > evals(&first),
        "evaluations grow: {first} → {later}"
    );
    let front = b.js(&svg_stats("front-plot")).await;
    let texts = front["texts"].to_string();
    assert!(
        texts.contains("w1 = tAC") && texts.contains("w2 = vC"),
        "axis titles: {texts}"
    );
    let hv = b
        .wait(
            "the convergence chart",
            &svg_stats("hypervolume-plot"),
            Duration::from_secs(10),
        )
        .await;
    assert!(hv["lines"].as_u64().unwrap_or(0) > 4, "{hv}");
    assert!(hv["texts"].to_string().contains("generation"), "{hv}");
    b.wait(
        "the feasible share",
        "return document.querySelector('#job-feasible').textContent.includes('%')",
        Duration::from_secs(10),
    )
    .await;
    b.wait(
        "the workers on the job",
        "return document.querySelectorAll('#job-workers tr').length",
        Duration::from_secs(10),
    )
    .await;
    // Engineer units on the page: best time and exit speed against the
    // baseline, w1 and w2 beside them.
    let best = b
        .wait(
            "the best time and exit speed",
            "const a = document.querySelector('#job-best-1').textContent, c = document.querySelector('#job-best-2').textContent; \
             return / s \\(/.test(a) && / km\\/h \\(/.test(c) ? [a, c, document.querySelector('#job-best-w').textContent] : null;",
            Duration::from_secs(20),
        )
        .await;
    eprintln!("paper-corner's best on its page: {best}");
    // Tick labels readable at the default size (item 13).
    for plot in ["front-plot", "hypervolume-plot"] {
        let px = b.js(&smallest_text_px(plot)).await;
        assert!(
            px.as_f64().unwrap_or(0.0) >= 10.0,
            "{plot}: smallest text {px} px"
        );
    }
    b.screenshot("03-job.png").await;

    // Live on the event stream (item 15): no timer asks for the job every
    // 2 s; the charts follow the generations, each update small.
    b.js("performance.clearResourceTimings(); performance.setResourceTimingBufferSize(1000)")
        .await;
    tokio::time::sleep(Duration::from_secs(8)).await;
    let traffic = b
        .js("const e = performance.getEntriesByType('resource').filter(r => r.name.includes('/api/v1/')); \
             const fronts = e.filter(r => r.name.includes('/plots/front.svg')); \
             return { requests: e.map(r => r.name.replace(location.origin, '')), fronts: fronts.length, \
                      bytes: e.reduce((a, r) => a + r.transferSize, 0), \
                      generation: +document.querySelector('#front-plot').dataset.generation };")
        .await;
    eprintln!("8 s of a live job page: {traffic}");
    let fronts = traffic["fronts"].as_u64().unwrap_or(0);
    assert!(fronts <= 5, "charts at most every 2 s: {traffic}");
    let requests = traffic["requests"].to_string();
    assert!(
        !requests.contains("/history\""),
        "the whole history again: {requests}"
    );
    if let Some(per_update) = traffic["bytes"].as_u64().unwrap_or(0).checked_div(fronts) {
        eprintln!("the browser moved {per_update} B per chart update of the live corner job");
        assert!(per_update <= 20_000, "{traffic}");
    }

    // Cancel asks first; dismissed, the job runs on.
    b.click("#cancel-button").await;
    let question = b.answer_dialog(false).await;
    assert!(question.contains("Cancel job paper-corner"), "{question}");
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        b.js("return document.querySelector('#job-status').dataset.status")
            .await,
        json!("running")
    );

    // Pause and resume from the page (the admin token may submit); a paused
    // job has no ETA.
    b.click("#pause-button").await;
    b.wait(
        "the job paused",
        "return document.querySelector('#job-status').dataset.status === 'paused'",
        Duration::from_secs(10),
    )
    .await;
    assert_eq!(
        b.js("return document.querySelector('#job-eta').textContent")
            .await,
        json!("– (paused)")
    );
    b.click("#resume-button").await;
    b.wait(
        "the job running again",
        "return ['running', 'completed'].includes(document.querySelector('#job-status').dataset.status)",
        Duration::from_secs(10),
    )
    .await;

    // Download the front as CSV.
    b.click("#download-front-csv").await;
    let deadline = Instant::now() + Duration::from_secs(20);
    let csv = loop {
        let found = std::fs::read_dir(downloads.path())
            .expect("downloads")
            .filter_map(Result::ok)
            .map(|e| e.path())
            .find(|p| p.extension().is_some_and(|x| x == "csv"));
        if let Some(p) = found {
            let text = std::fs::read_to_string(&p).unwrap_or_default();
            if text.ends_with('\n') {
                break text;
            }
        }
        assert!(Instant::now() < deadline, "no CSV was downloaded");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    assert!(csv.starts_with("w1,w2"), "{}", &csv[..csv.len().min(200)]);
    assert!(csv.lines().count() >= 2, "a header and at least one point");

    // Click a front point: its solution page with the figures.
    click_a_front_point(&b).await;
    let hash = b
        .wait(
            "the solution page",
            "return location.hash.includes('/solutions/') ? location.hash : null",
            Duration::from_secs(10),
        )
        .await;
    eprintln!("solution page {hash}");
    let track = b
        .wait(
            "the track map",
            &svg_stats("track-map-plot"),
            Duration::from_secs(30),
        )
        .await;
    assert!(track["lines"].as_u64().unwrap_or(0) > 8, "{track}");
    assert!(track["texts"].to_string().contains("baseline"), "{track}");
    let times = b
        .wait(
            "the time histories",
            &svg_stats("time-histories-plot"),
            Duration::from_secs(30),
        )
        .await;
    assert!(times["lines"].as_u64().unwrap_or(0) > 16, "{times}");
    let t = times["texts"].to_string();
    for axis in ["t [s]", "vx [km/h]", "ay [m/s²]"] {
        assert!(t.contains(axis), "axis {axis} in {t}");
    }
    let gg = b
        .wait(
            "the gg-diagram",
            &svg_stats("gg-diagram-plot"),
            Duration::from_secs(30),
        )
        .await;
    assert!(gg["lines"].as_u64().unwrap_or(0) > 2, "{gg}");
    let variables = b
        .wait(
            "the decision variables",
            "return document.querySelectorAll('#variables-table tr.variable-row').length",
            Duration::from_secs(10),
        )
        .await;
    assert!(variables.as_u64().unwrap_or(0) >= 19, "{variables}");
    // The summary against the baseline; the gear a whole number; the bars'
    // legend; a value on a bound flagged.
    let summary = b
        .js("return ['solution-time', 'baseline-time', 'solution-speed', 'baseline-speed'].map(t => { \
               const e = document.querySelector('[data-testid=' + t + '] .v'); return e ? e.textContent : null; })")
        .await;
    eprintln!("solution summary: {summary}");
    assert!(
        summary[0].as_str().unwrap_or_default().contains(" s ("),
        "{summary}"
    );
    assert!(
        summary[1].as_str().unwrap_or_default().ends_with(" s"),
        "{summary}"
    );
    assert!(
        summary[2].as_str().unwrap_or_default().contains(" km/h ("),
        "{summary}"
    );
    let gear = b
        .js("return document.querySelector(\"tr.variable-row[data-variable='corner_gear'] [data-testid=variable-value]\").textContent")
        .await;
    assert!(
        gear.as_str().is_some_and(|g| g.parse::<u32>().is_ok()),
        "gear {gear}"
    );
    assert!(b
        .js("return document.querySelector('#variables-legend').textContent")
        .await
        .as_str()
        .unwrap_or_default()
        .contains("baseline"));
    let flagged = b
        .js(
            "return Array.from(document.querySelectorAll('tr.variable-row[data-bound]')).map(r => \
               [r.dataset.bound, r.querySelector('[data-testid=bound-flag]').textContent])",
        )
        .await;
    for f in flagged.as_array().expect("rows") {
        assert_eq!(f[0], f[1], "{flagged}");
    }
    for plot in ["track-map-plot", "gg-diagram-plot", "time-histories-plot"] {
        let px = b.js(&smallest_text_px(plot)).await;
        assert!(
            px.as_f64().unwrap_or(0.0) >= 10.0,
            "{plot}: smallest text {px} px"
        );
    }
    b.js("window.scrollTo(0, 0)").await;
    b.screenshot("04-solution.png").await;
    b.js("document.querySelector('#variables-table').scrollIntoView()")
        .await;
    b.screenshot("04b-solution-variables.png").await;

    // Every point of a finished front can be clicked and opens its own
    // solution (item 11): the small corner job, then the finished ZDT1 demo,
    // whose solutions show their objectives and no error (item 12).
    let jobs: Vec<apex_proto::JobView> = api_get(&http, &base, &token, "/jobs").await;
    let small = jobs
        .iter()
        .find(|j| j.name == "test-corner")
        .expect("test-corner")
        .id;
    let deadline = Instant::now() + Duration::from_secs(150);
    loop {
        let j: apex_proto::JobView = api_get(&http, &base, &token, &format!("/jobs/{small}")).await;
        if j.status == apex_proto::JobStatus::Completed {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "test-corner did not finish: {j:?}"
        );
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let front: apex_proto::FrontView =
        api_get(&http, &base, &token, &format!("/jobs/{small}/front")).await;
    let n = click_every_front_point(
        &b,
        &format!("{base}/#/jobs/{small}"),
        api_get::<apex_proto::JobView>(&http, &base, &token, &format!("/jobs/{small}"))
            .await
            .generation,
        &front,
    )
    .await;
    assert!(n >= 1, "{n} points");
    // The demo corner's front, paused so that it holds still: the case of
    // the issue (6 of 19 points reachable before).
    let corner = jobs
        .iter()
        .find(|j| j.name == "paper-corner")
        .expect("paper-corner")
        .id;
    let r = http
        .post(format!("{base}/api/v1/jobs/{corner}/pause"))
        .bearer_auth(&token)
        .send()
        .await
        .expect("pause");
    assert!(r.status().is_success());
    tokio::time::sleep(Duration::from_millis(500)).await;
    let front: apex_proto::FrontView =
        api_get(&http, &base, &token, &format!("/jobs/{corner}/front")).await;
    let n = click_every_front_point(
        &b,
        &format!("{base}/#/jobs/{corner}"),
        api_get::<apex_proto::JobView>(&http, &base, &token, &format!("/jobs/{corner}"))
            .await
            .generation,
        &front,
    )
    .await;
    assert!(n >= 2, "{n} points of the demo corner's front");
    let r = http
        .post(format!("{base}/api/v1/jobs/{corner}/resume"))
        .bearer_auth(&token)
        .send()
        .await
        .expect("resume");
    assert!(r.status().is_success());
    b.goto(&format!("{base}/#/jobs/{small}")).await;
    b.wait(
        "the front",
        "return document.querySelectorAll('#front-plot svg circle.hotspot').length",
        Duration::from_secs(30),
    )
    .await;
    let texts = b.js(&svg_stats("front-plot")).await["texts"].to_string();
    assert!(
        texts.contains("baseline (1, 1)"),
        "the baseline is shown: {texts}"
    );
    b.screenshot("09-corner-front-every-point.png").await;
    let zdt = jobs
        .iter()
        .find(|j| j.name == "zdt1-demo")
        .expect("zdt1-demo")
        .id;
    let deadline = Instant::now() + Duration::from_secs(60);
    while api_get::<apex_proto::JobView>(&http, &base, &token, &format!("/jobs/{zdt}"))
        .await
        .status
        != apex_proto::JobStatus::Completed
    {
        assert!(Instant::now() < deadline, "zdt1-demo did not finish");
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    let front: apex_proto::FrontView =
        api_get(&http, &base, &token, &format!("/jobs/{zdt}/front")).await;
    let n = click_every_front_point(
        &b,
        &format!("{base}/#/jobs/{zdt}"),
        api_get::<apex_proto::JobView>(&http, &base, &token, &format!("/jobs/{zdt}"))
            .await
            .generation,
        &front,
    )
    .await;
    assert!(n >= 10, "{n} points");
    click_a_front_point(&b).await;
    b.wait(
        "a benchmark solution's note",
        "return document.querySelector('#solution-note').textContent.includes('benchmark')",
        Duration::from_secs(10),
    )
    .await;
    assert_eq!(
        b.js("return document.querySelector('#solution-error').textContent")
            .await,
        json!("")
    );
    assert_eq!(
        b.js("return document.querySelector('#solution-figures').hidden")
            .await,
        json!(true)
    );
    assert_eq!(
        b.js("return document.querySelectorAll('#app .error:not(:empty)').length")
            .await,
        json!(0),
        "no error panels"
    );
    b.screenshot("10-benchmark-solution.png").await;

    // Cancel, confirmed: a job submitted from the form for it.
    b.goto(&format!("{base}/#/jobs")).await;
    b.wait(
        "the submit form",
        "return document.querySelector('#submit-problem').dataset.ready === 'true'",
        Duration::from_secs(10),
    )
    .await;
    b.type_into("#submit-name", "test-cancel").await;
    b.type_into("#submit-population", "8").await;
    b.type_into("#submit-generations", "100000").await;
    b.click("#submit-button").await;
    b.wait(
        "the job to cancel in the list",
        "return document.querySelector(\"tr.job-row[data-job-name='test-cancel'] a.job-link\")",
        Duration::from_secs(20),
    )
    .await;
    b.click("tr.job-row[data-job-name='test-cancel'] a.job-link")
        .await;
    b.wait(
        "its page",
        "return document.querySelector('#job-name').textContent === 'test-cancel' && !document.querySelector('#cancel-button').disabled",
        Duration::from_secs(20),
    )
    .await;
    b.click("#cancel-button").await;
    let question = b.answer_dialog(true).await;
    assert!(question.contains("test-cancel"), "{question}");
    b.wait(
        "the job cancelled",
        "return document.querySelector('#job-status').dataset.status === 'cancelled'",
        Duration::from_secs(10),
    )
    .await;

    // Workers: alive, threads, rate.
    b.click("a[data-testid='nav-workers']").await;
    let worker = b
        .wait(
            "the worker row",
            "const r = document.querySelector('tr.worker-row'); \
             return r ? Array.from(r.cells).map(c => c.textContent) : null;",
            Duration::from_secs(10),
        )
        .await;
    assert_eq!(worker[1], "alive", "{worker}");
    assert_eq!(worker[2], "2", "threads: {worker}");
    b.screenshot("05-workers.png").await;

    // A lap: the demo jobs paused so the lap has the workers, submitted from
    // the form (a bad population is named before anything is sent).
    for job in ["paper-corner", "zdt1-demo"] {
        let jobs: Vec<apex_proto::JobView> = http
            .get(format!("{base}/api/v1/jobs"))
            .bearer_auth(&token)
            .send()
            .await
            .expect("jobs")
            .json()
            .await
            .expect("job list");
        let j = jobs.iter().find(|j| j.name == job).expect("demo job");
        let _ = http
            .post(format!("{base}/api/v1/jobs/{}/pause", j.id))
            .bearer_auth(&token)
            .send()
            .await;
    }
    b.click("a[data-testid='nav-laps']").await;
    b.wait(
        "the laps page",
        "return document.querySelector('#lap-form') !== null",
        Duration::from_secs(10),
    )
    .await;
    b.type_into("#lap-population", "abc").await;
    b.click("#lap-submit-button").await;
    let detail = b
        .wait(
            "the form's own message",
            "return document.querySelector('#lap-submit-error').textContent",
            Duration::from_secs(10),
        )
        .await;
    assert_eq!(
        detail.as_str().unwrap_or_default(),
        "population must be a whole number ≥ 4"
    );
    let lap_count = |http: reqwest::Client, token: String, base: String| async move {
        let laps: Vec<apex_proto::LapView> = http
            .get(format!("{base}/api/v1/laps"))
            .bearer_auth(&token)
            .send()
            .await
            .expect("laps")
            .json()
            .await
            .expect("lap list");
        laps.len()
    };
    assert_eq!(
        lap_count(http.clone(), token.clone(), base.clone()).await,
        0,
        "nothing sent"
    );
    b.js("document.querySelector('#lap-track').value = 'Norisring'")
        .await;
    b.type_into("#lap-name", "nori").await;
    b.type_into("#lap-population", "8").await;
    b.type_into("#lap-evaluations", "16").await;
    b.click("#lap-submit-button").await;
    b.wait(
        "the lap in the list",
        "return document.querySelector('tr.lap-row a.lap-link') !== null",
        Duration::from_secs(30),
    )
    .await;
    b.screenshot("06-laps.png").await;
    b.click("tr.lap-row a.lap-link").await;
    let done = b
        .wait(
            "the lap completed with its speed trace",
            "return document.querySelector('#lap-status').dataset.status === 'completed' \
               && document.querySelector('#lap-speed').dataset.ready === 'true' \
               ? document.querySelectorAll('tr.lap-section-row').length : null",
            Duration::from_secs(120),
        )
        .await;
    assert!(done.as_u64().unwrap_or(0) >= 2, "sections: {done}");
    let cells = b
        .js("return Array.from(document.querySelectorAll('tr.lap-section-row')).map(r => Array.from(r.cells).map(c => c.textContent))")
        .await;
    for row in cells.as_array().expect("rows") {
        assert_eq!(row[3], "done", "{row}");
        assert!(row[4].as_str().unwrap_or_default().ends_with(" s"), "{row}");
    }
    let map = b.js(&svg_stats("lap-map")).await;
    assert!(map["texts"].to_string().contains("S1"), "{map}");
    let speed = b.js(&svg_stats("lap-speed")).await;
    assert!(speed["texts"].to_string().contains("QSS"), "{speed}");
    let fronts = b.js(&svg_stats("lap-fronts")).await;
    assert!(
        fronts["circles"].as_u64().unwrap_or(0) > 0 || fronts["lines"].as_u64().unwrap_or(0) > 0,
        "{fronts}"
    );
    assert!(b
        .js("return document.querySelector('#lap-resimulated').textContent")
        .await
        .as_str()
        .unwrap_or_default()
        .ends_with(" s"));
    for plot in ["lap-map", "lap-fronts", "lap-speed"] {
        let px = b.js(&smallest_text_px(plot)).await;
        assert!(
            px.as_f64().unwrap_or(0.0) >= 10.0,
            "{plot}: smallest text {px} px"
        );
    }
    b.screenshot("07-lap.png").await;
    // A section opens its job: its front, and a point of it on the track.
    b.click("tr.lap-section-row a.lap-section-link").await;
    b.wait(
        "the section's front",
        "return document.querySelectorAll('#front-plot svg circle.hotspot').length",
        Duration::from_secs(30),
    )
    .await;
    click_a_front_point(&b).await;
    let section_track = b
        .wait(
            "the section solution's track map",
            &svg_stats("track-map-plot"),
            Duration::from_secs(60),
        )
        .await;
    assert!(
        section_track["texts"].to_string().contains("baseline"),
        "{section_track}"
    );
    b.js("window.scrollTo(0, 0)").await;
    b.screenshot("08-section-solution.png").await;

    // Sign out: back to the form, and the token is gone from the tab.
    b.click("#sign-out").await;
    b.wait(
        "the sign-in form after signing out",
        "return document.querySelector('#sign-in-form') !== null && !sessionStorage.getItem('apex.token')",
        Duration::from_secs(10),
    )
    .await;
    b.close().await;

    // Ctrl-C/SIGTERM stops `apex up` cleanly.
    let status = procs
        .stop_gracefully("apex")
        .expect("apex up stops on SIGTERM");
    assert!(status.success(), "apex up exit status {status}");

    // Starting again on the same folder keeps the token, resumes the jobs
    // and does not submit the demo jobs twice.
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let again = Command::new(env!("CARGO_BIN_EXE_apex"))
        .args(["up", "--demo", "--threads", "1", "--bind"])
        .arg(format!("127.0.0.1:{port}"))
        .arg("--data")
        .arg(data.path())
        .env_remove("APEX_ADMIN_TOKEN")
        .env_remove("APEX_BIND")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("restart apex up");
    procs.0.push(("apex-again", again));
    wait_http_ok(&http, &format!("{base}/healthz"), Duration::from_secs(60)).await;
    let jobs: Vec<apex_proto::JobView> = http
        .get(format!("{base}/api/v1/jobs"))
        .bearer_auth(&token)
        .send()
        .await
        .expect("jobs after the restart")
        .json()
        .await
        .expect("job list");
    // (The lap's sections are jobs of their own.)
    let mut names: Vec<&str> = jobs
        .iter()
        .map(|j| j.name.as_str())
        .filter(|n| !n.starts_with("nori · section") && !n.starts_with("test-"))
        .collect();
    names.sort_unstable();
    assert_eq!(names, ["paper-corner", "zdt1-demo"], "no second demo");
    let corner = jobs
        .iter()
        .find(|j| j.name == "paper-corner")
        .expect("corner");
    assert!(corner.evaluations >= evals(&later), "{corner:?}");
    let status = procs
        .stop_gracefully("apex-again")
        .expect("apex up stops on SIGTERM");
    assert!(status.success(), "apex up exit status {status}");
    let elapsed = started.elapsed();
    eprintln!("browser test took {elapsed:?}");
    assert!(elapsed < Duration::from_secs(240), "took {elapsed:?}");
}

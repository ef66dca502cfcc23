//! Client commands of a running coordinator: `apex token create|list|revoke`,
//! `apex team list|set-limits`, `apex job submit|list|show|front|cancel|delete`
//! and `apex lap submit|list|show|result|pause|resume|cancel`.
//!
//! The coordinator's address and the bearer token come from `APEX_URL` and
//! `APEX_TOKEN` (or `--url`/`--token`). A 4xx problem+json answer is printed as
//! `error: <title>: <detail>` with exit code 2; an unreachable coordinator or
//! a 5xx answer exits with 1. Commands that create something print its token
//! or id alone on the last line, for scripts.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{anyhow, Context};
use apex_proto::{
    FrontView, JobStatus, JobSubmission, JobView, LapSubmission, LapView, ProblemDetails, Role,
    TeamLimitsUpdate, TeamView, TokenCreated, TokenRequest, TokenView,
};
use clap::{Args, Subcommand, ValueEnum};
use serde::de::DeserializeOwned;
use uuid::Uuid;

use crate::cli_error::{CliError, CliResult, InputContext, RuntimeContext};
use crate::output::FrontRow;

/// Where the coordinator is and who we are.
#[derive(Args, Clone)]
pub struct Connection {
    /// Coordinator URL, e.g. http://127.0.0.1:8080.
    #[arg(long, env = "APEX_URL", global = true)]
    pub url: Option<String>,
    /// Bearer token.
    #[arg(long, env = "APEX_TOKEN", global = true, hide_env_values = true)]
    pub token: Option<String>,
}

#[derive(Args)]
pub struct TokenArgs {
    #[command(flatten)]
    pub conn: Connection,
    #[command(subcommand)]
    pub action: TokenAction,
}

#[derive(Subcommand)]
pub enum TokenAction {
    /// Create a token for a team (admin); prints the token alone on the last line.
    Create {
        /// Team name (created if new).
        #[arg(long)]
        team: String,
        /// Role of the token.
        #[arg(long, value_enum)]
        role: RoleArg,
        /// A note for people, shown by `apex token list` (e.g. the machine it is for).
        #[arg(long)]
        label: Option<String>,
        /// Lifetime: a number with s, m, h or d (`30d`, `12h`); without: no expiry.
        #[arg(long, value_parser = parse_lifetime)]
        expires: Option<u64>,
    },
    /// List the team's tokens (every team's for APEX_ADMIN_TOKEN): id, role,
    /// label, expiry, last use; never the secrets.
    List {
        /// Print the JSON answer.
        #[arg(long)]
        json: bool,
    },
    /// Revoke a token by its id (from `apex token list`): refused from its next request.
    Revoke { id: String },
}

/// A lifetime such as `30d`, `12h`, `90m`, `3600s` or `3600` (seconds).
fn parse_lifetime(text: &str) -> Result<u64, String> {
    let t = text.trim();
    let (number, unit) = match t.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => (&t[..i], c.to_ascii_lowercase()),
        _ => (t, 's'),
    };
    let n: u64 = number
        .parse()
        .map_err(|_| format!("`{text}` is not a lifetime such as 30d, 12h, 90m or 3600s"))?;
    let scale = match unit {
        's' => 1,
        'm' => 60,
        'h' => 3600,
        'd' => 86_400,
        _ => return Err(format!("`{text}`: the unit must be s, m, h or d")),
    };
    n.checked_mul(scale)
        .ok_or_else(|| format!("`{text}` is too long a lifetime"))
}

#[derive(Args)]
pub struct TeamArgs {
    #[command(flatten)]
    pub conn: Connection,
    #[command(subcommand)]
    pub action: TeamAction,
}

#[derive(Subcommand)]
pub enum TeamAction {
    /// Every team's fair-share weight, limits and usage (a team admin: its own).
    List {
        /// Print the JSON answer.
        #[arg(long)]
        json: bool,
    },
    /// Set a team's weight and limits (APEX_ADMIN_TOKEN only); the limits not
    /// given keep their value. See docs/security.md for what each limits.
    SetLimits {
        /// Team name.
        #[arg(long)]
        team: String,
        /// Share of the fleet against the other teams with work, 1 to 1000.
        #[arg(long)]
        weight: Option<u32>,
        /// Unfinished (queued, running, paused) jobs at once.
        #[arg(long)]
        max_active_jobs: Option<u64>,
        /// Evaluations still to do over the team's unfinished jobs.
        #[arg(long)]
        max_queued_evaluations: Option<u64>,
        /// Evaluations the team's jobs store or will store.
        #[arg(long)]
        max_stored_evaluations: Option<u64>,
        /// Estimated cost of one job in integrator steps.
        #[arg(long)]
        max_job_cost: Option<u64>,
    },
}

#[derive(Clone, Copy, ValueEnum)]
pub enum RoleArg {
    Admin,
    Submitter,
    Viewer,
    Worker,
}

impl From<RoleArg> for Role {
    fn from(r: RoleArg) -> Role {
        match r {
            RoleArg::Admin => Role::Admin,
            RoleArg::Submitter => Role::Submitter,
            RoleArg::Viewer => Role::Viewer,
            RoleArg::Worker => Role::Worker,
        }
    }
}

#[derive(Args)]
pub struct JobArgs {
    #[command(flatten)]
    pub conn: Connection,
    #[command(subcommand)]
    pub action: JobAction,
}

#[derive(Subcommand)]
pub enum JobAction {
    /// Submit a job (a JSON job file); prints the new job id alone on the last line.
    Submit {
        /// Job file (`apex_proto::JobSubmission` as JSON), or `-` for standard input.
        file: PathBuf,
    },
    /// List the team's jobs.
    List {
        /// Only jobs with these statuses (comma-separated: queued, running,
        /// paused, completed, cancelled, failed).
        #[arg(long)]
        status: Option<String>,
        /// Print the JSON answer.
        #[arg(long)]
        json: bool,
    },
    /// Show one job.
    Show {
        id: String,
        /// Print the job as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print a job's current Pareto front.
    Front {
        id: String,
        /// CSV: objectives, metrics, violation, variables.
        #[arg(long, conflicts_with = "json")]
        csv: bool,
        /// Print the JSON answer.
        #[arg(long)]
        json: bool,
    },
    /// Cancel a job.
    Cancel { id: String },
    /// Delete a finished job with its candidates and history (frees the
    /// team's stored evaluations).
    Delete { id: String },
}

pub fn token(args: TokenArgs) -> CliResult {
    let api = Api::new(&args.conn)?;
    match args.action {
        TokenAction::Create {
            team,
            role,
            label,
            expires,
        } => {
            let body = TokenRequest {
                team,
                role: role.into(),
                label,
                expires_in_s: expires,
            };
            let created: TokenCreated = api.call(Method::Post, "/tokens", Some(&body))?;
            let until = created
                .expires_at_ms
                .map(|at| format!(", expires {}", time_text(at)))
                .unwrap_or_default();
            println!(
                "created a {} token for team {} ({}), id {}{until}",
                role_name(created.role),
                created.team,
                created.team_id,
                created.id
            );
            println!("{}", created.token);
            Ok(())
        }
        TokenAction::List { json } => {
            let tokens: Vec<TokenView> = api.call(Method::Get, "/tokens", None::<&()>)?;
            if json {
                print_json(&tokens)?;
            } else {
                print!("{}", token_table(&tokens));
            }
            Ok(())
        }
        TokenAction::Revoke { id } => {
            let id = parse_uuid("token", &id)?;
            let token: TokenView =
                api.call(Method::Delete, &format!("/tokens/{id}"), None::<&()>)?;
            println!(
                "revoked the {} token {} of team {}",
                role_name(token.role),
                token.id,
                token.team
            );
            Ok(())
        }
    }
}

pub fn team(args: TeamArgs) -> CliResult {
    let api = Api::new(&args.conn)?;
    match args.action {
        TeamAction::List { json } => {
            let teams: Vec<TeamView> = api.call(Method::Get, "/teams", None::<&()>)?;
            if json {
                print_json(&teams)?;
            } else {
                print!("{}", team_table(&teams));
            }
            Ok(())
        }
        TeamAction::SetLimits {
            team,
            weight,
            max_active_jobs,
            max_queued_evaluations,
            max_stored_evaluations,
            max_job_cost,
        } => {
            let update = TeamLimitsUpdate {
                weight,
                max_active_jobs,
                max_queued_evaluations,
                max_stored_evaluations,
                max_job_cost,
            };
            if update == TeamLimitsUpdate::default() {
                return Err(CliError::Input(anyhow!(
                    "give at least one of --weight, --max-active-jobs, --max-queued-evaluations, \
                     --max-stored-evaluations, --max-job-cost"
                )));
            }
            let teams: Vec<TeamView> = api.call(Method::Get, "/teams", None::<&()>)?;
            let found = teams.iter().find(|t| t.name == team).ok_or_else(|| {
                CliError::Input(anyhow!(
                    "no team named `{team}` (a team exists once a token was created for it)"
                ))
            })?;
            let after: TeamView = api.call(
                Method::Patch,
                &format!("/teams/{}", found.id),
                Some(&update),
            )?;
            print!("{}", team_table(std::slice::from_ref(&after)));
            Ok(())
        }
    }
}

/// Milliseconds since the epoch as UTC `YYYY-MM-DD HH:MM`.
fn time_text(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60
    )
}

fn token_table(tokens: &[TokenView]) -> String {
    let mut out = format!(
        "{:<36}  {:<16}  {:<9}  {:<20}  {:<20}  {:<8}  LABEL\n",
        "ID", "TEAM", "ROLE", "EXPIRES", "LAST USED", "STATE"
    );
    let when = |t: Option<i64>, none: &str| t.map_or_else(|| none.to_owned(), time_text);
    for t in tokens {
        let _ = writeln!(
            out,
            "{:<36}  {:<16}  {:<9}  {:<20}  {:<20}  {:<8}  {}",
            t.id,
            t.team,
            role_name(t.role),
            when(t.expires_at_ms, "never"),
            when(t.last_used_at_ms, "never"),
            if t.revoked { "revoked" } else { "active" },
            t.label
        );
    }
    out
}

fn team_table(teams: &[TeamView]) -> String {
    let mut out = format!(
        "{:<20}  {:>6}  {:>11}  {:>21}  {:>21}  {:>13}\n",
        "TEAM", "WEIGHT", "ACTIVE JOBS", "QUEUED EVALUATIONS", "STORED EVALUATIONS", "MAX JOB COST"
    );
    for t in teams {
        let (l, u) = (&t.limits, &t.usage);
        let _ = writeln!(
            out,
            "{:<20}  {:>6}  {:>11}  {:>21}  {:>21}  {:>13}",
            t.name,
            l.weight,
            format!("{}/{}", u.active_jobs, l.max_active_jobs),
            format!("{}/{}", u.queued_evaluations, l.max_queued_evaluations),
            format!("{}/{}", u.stored_evaluations, l.max_stored_evaluations),
            l.max_job_cost
        );
    }
    out
}

pub fn job(args: JobArgs) -> CliResult {
    match args.action {
        JobAction::Submit { file } => {
            let submission: JobSubmission = read_json_file(&file, "job")?;
            let api = Api::new(&args.conn)?;
            let job: JobView = api.call(Method::Post, "/jobs", Some(&submission))?;
            println!(
                "submitted job `{}` ({}): {}",
                job.name,
                job.problem.name,
                status_name(job.status)
            );
            println!("{}", job.id);
            Ok(())
        }
        JobAction::List { status, json } => {
            let mut path = "/jobs".to_string();
            if let Some(s) = status {
                let wanted: Vec<&str> = s
                    .split(',')
                    .map(str::trim)
                    .filter(|p| !p.is_empty())
                    .collect();
                for w in &wanted {
                    parse_status(w)?;
                }
                path = format!("/jobs?status={}", wanted.join(","));
            }
            let api = Api::new(&args.conn)?;
            let jobs: Vec<JobView> = api.call(Method::Get, &path, None::<&()>)?;
            if json {
                print_json(&jobs)?;
            } else {
                print!("{}", job_table(&jobs));
            }
            Ok(())
        }
        JobAction::Show { id, json } => {
            let id = parse_id(&id)?;
            let api = Api::new(&args.conn)?;
            let job: JobView = api.call(Method::Get, &format!("/jobs/{id}"), None::<&()>)?;
            if json {
                print_json(&job)?;
            } else {
                print!("{}", job_details(&job));
            }
            Ok(())
        }
        JobAction::Front { id, csv, json } => {
            let id = parse_id(&id)?;
            let api = Api::new(&args.conn)?;
            let front: FrontView =
                api.call(Method::Get, &format!("/jobs/{id}/front"), None::<&()>)?;
            if json {
                print_json(&front)?;
            } else if csv {
                print!("{}", front_csv(&front));
            } else {
                print!("{}", front_table(&front));
            }
            Ok(())
        }
        JobAction::Cancel { id } => {
            let id = parse_id(&id)?;
            let api = Api::new(&args.conn)?;
            let job: JobView =
                api.call(Method::Post, &format!("/jobs/{id}/cancel"), None::<&()>)?;
            println!("job {}: {}", job.id, status_name(job.status));
            Ok(())
        }
        JobAction::Delete { id } => {
            let id = parse_id(&id)?;
            let api = Api::new(&args.conn)?;
            api.call::<(), ()>(Method::Delete, &format!("/jobs/{id}"), None)?;
            println!("job {id}: deleted");
            Ok(())
        }
    }
}

/// A JSON file (or `-`: standard input) read as `T`; a bad one is an input
/// error naming where it came from.
fn read_json_file<T: DeserializeOwned>(file: &std::path::Path, what: &str) -> CliResult<T> {
    let (origin, text) = if file.as_os_str() == "-" {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut std::io::stdin(), &mut s)
            .with_context(|| format!("reading the {what} from standard input"))
            .input_err()?;
        ("standard input".to_string(), s)
    } else {
        let s = std::fs::read_to_string(file)
            .with_context(|| format!("reading {}", file.display()))
            .input_err()?;
        (file.display().to_string(), s)
    };
    serde_json::from_str(&text)
        .with_context(|| format!("{origin}: not a valid {what} file"))
        .input_err()
}

/// `apex lap submit|list|show|result|pause|resume|cancel`: laps on a coordinator.
#[derive(Subcommand)]
pub enum LapServiceAction {
    /// Submit a lap to a coordinator (a JSON lap file, `apex_proto::LapSubmission`;
    /// see docs/lap.md); prints the new lap id alone on the last line.
    Submit {
        #[command(flatten)]
        conn: Connection,
        /// Lap file, or `-` for standard input.
        file: PathBuf,
    },
    /// List the team's laps on a coordinator.
    List {
        #[command(flatten)]
        conn: Connection,
        /// Print the JSON answer.
        #[arg(long)]
        json: bool,
    },
    /// Show a lap on a coordinator: its sections, times and progress.
    Show {
        #[command(flatten)]
        conn: Connection,
        id: String,
        /// Print the lap as JSON.
        #[arg(long)]
        json: bool,
    },
    /// A completed lap's report (`lap.json`, as `apex lap optimize` writes it).
    Result {
        #[command(flatten)]
        conn: Connection,
        id: String,
        /// Write `lap.json` into this folder instead of printing it.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Pause a lap (and its current section's job).
    Pause {
        #[command(flatten)]
        conn: Connection,
        id: String,
    },
    /// Resume a paused lap.
    Resume {
        #[command(flatten)]
        conn: Connection,
        id: String,
    },
    /// Cancel a lap (and its current section's job).
    Cancel {
        #[command(flatten)]
        conn: Connection,
        id: String,
    },
}

pub fn lap(action: LapServiceAction) -> CliResult {
    let act = |conn: &Connection, id: &str, verb: &str| -> CliResult {
        let id = parse_uuid("lap", id)?;
        let api = Api::new(conn)?;
        let lap: LapView = api.call(Method::Post, &format!("/laps/{id}/{verb}"), None::<&()>)?;
        println!("lap {}: {}", lap.id, status_name(lap.status));
        Ok(())
    };
    match action {
        LapServiceAction::Submit { conn, file } => {
            let submission: LapSubmission = read_json_file(&file, "lap")?;
            let api = Api::new(&conn)?;
            let lap: LapView = api.call(Method::Post, "/laps", Some(&submission))?;
            println!(
                "submitted lap `{}` of {} ({} sections): {}",
                lap.name,
                lap.track,
                lap.sections.len(),
                status_name(lap.status)
            );
            println!("{}", lap.id);
            Ok(())
        }
        LapServiceAction::List { conn, json } => {
            let api = Api::new(&conn)?;
            let laps: Vec<LapView> = api.call(Method::Get, "/laps", None::<&()>)?;
            if json {
                print_json(&laps)
            } else {
                print!("{}", lap_table(&laps));
                Ok(())
            }
        }
        LapServiceAction::Show { conn, id, json } => {
            let id = parse_uuid("lap", &id)?;
            let api = Api::new(&conn)?;
            let lap: LapView = api.call(Method::Get, &format!("/laps/{id}"), None::<&()>)?;
            if json {
                print_json(&lap)
            } else {
                print!("{}", lap_details(&lap));
                Ok(())
            }
        }
        LapServiceAction::Result { conn, id, out } => {
            let id = parse_uuid("lap", &id)?;
            let api = Api::new(&conn)?;
            let report: serde_json::Value =
                api.call(Method::Get, &format!("/laps/{id}/result"), None::<&()>)?;
            let text = serde_json::to_string_pretty(&report).runtime_err()?;
            match out {
                Some(dir) => {
                    crate::output::create_dir(&dir)?;
                    crate::output::write(&dir, "lap.json", &text)?;
                    println!("wrote {}", dir.join("lap.json").display());
                }
                None => println!("{text}"),
            }
            Ok(())
        }
        LapServiceAction::Pause { conn, id } => act(&conn, &id, "pause"),
        LapServiceAction::Resume { conn, id } => act(&conn, &id, "resume"),
        LapServiceAction::Cancel { conn, id } => act(&conn, &id, "cancel"),
    }
}

fn fmt_time(v: Option<f64>) -> String {
    v.map(|t| format!("{t:.3}")).unwrap_or_else(|| "-".into())
}

fn lap_table(laps: &[LapView]) -> String {
    let mut out = format!(
        "{:<36}  {:<9}  {:>8}  {:>8}  {:>10}  {:>10}  {:>10}  NAME\n",
        "ID", "STATUS", "PROGRESS", "SECTIONS", "LAP [s]", "BASE [s]", "QSS [s]"
    );
    for l in laps {
        let done = l.sections.iter().filter(|s| s.state == "done").count();
        let _ = writeln!(
            out,
            "{:<36}  {:<9}  {:>7.1}%  {:>8}  {:>10}  {:>10}  {:>10.3}  {} ({})",
            l.id,
            status_name(l.status),
            100.0 * l.progress,
            format!("{done}/{}", l.sections.len()),
            fmt_time(l.lap_time_s),
            fmt_time(l.baseline_lap_time_s),
            l.qss_lap_time_s,
            l.name,
            l.track
        );
    }
    out
}

fn lap_details(l: &LapView) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "id:          {}", l.id);
    let _ = writeln!(out, "name:        {}", l.name);
    let _ = writeln!(out, "status:      {}", status_name(l.status));
    let _ = writeln!(out, "track:       {} ({:.1} m)", l.track, l.lap_length_m);
    let _ = writeln!(out, "progress:    {:.1}%", 100.0 * l.progress);
    let _ = writeln!(out, "chained:     {:.3} s", l.chained_time_s);
    let _ = writeln!(out, "lap:         {} s", fmt_time(l.lap_time_s));
    let _ = writeln!(out, "resimulated: {} s", fmt_time(l.resimulated_lap_time_s));
    let _ = writeln!(out, "baseline:    {} s", fmt_time(l.baseline_lap_time_s));
    let _ = writeln!(out, "QSS bound:   {:.3} s", l.qss_lap_time_s);
    if let Some(f) = &l.failure {
        let _ = writeln!(out, "failure:     {f}");
    }
    let _ = writeln!(
        out,
        "\n{:>3}  {:>8}  {:>8}  {:<7}  {:>8}  {:>8}  {:>8}  {:>7}  {:>9}",
        "#",
        "FROM [m]",
        "TO [m]",
        "STATE",
        "TIME [s]",
        "BASE [s]",
        "QSS [s]",
        "GAIN [s]",
        "EXIT km/h"
    );
    for s in &l.sections {
        let _ = writeln!(
            out,
            "{:>3}  {:>8.1}  {:>8.1}  {:<7}  {:>8}  {:>8}  {:>8}  {:>8}  {:>9}",
            s.number,
            s.from_m,
            s.to_m,
            s.state,
            fmt_time(s.time_s),
            fmt_time(s.baseline_time_s),
            fmt_time(s.qss_time_s),
            fmt_time(s.gain_s),
            s.exit_speed_kmh
                .map(|v| format!("{v:.1}"))
                .unwrap_or_else(|| "-".into())
        );
    }
    out
}

fn print_json<T: serde::Serialize>(v: &T) -> CliResult {
    let text = serde_json::to_string_pretty(v).runtime_err()?;
    println!("{text}");
    Ok(())
}

fn parse_id(id: &str) -> CliResult<Uuid> {
    parse_uuid("job", id)
}

fn parse_uuid(what: &str, id: &str) -> CliResult<Uuid> {
    Uuid::parse_str(id.trim())
        .map_err(|_| CliError::Input(anyhow!("`{id}` is not a {what} id (a UUID)")))
}

fn parse_status(s: &str) -> CliResult<JobStatus> {
    serde_json::from_value(serde_json::Value::String(s.to_lowercase())).map_err(|_| {
        CliError::Input(anyhow!(
            "unknown job status `{s}`; known: queued, running, paused, completed, cancelled, failed"
        ))
    })
}

fn status_name(s: JobStatus) -> String {
    serde_json::to_value(s)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_else(|| format!("{s:?}").to_lowercase())
}

fn role_name(r: Role) -> String {
    serde_json::to_value(r)
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_else(|| format!("{r:?}").to_lowercase())
}

fn fmt_opt(v: Option<f64>) -> String {
    v.map(|h| format!("{h:.6}")).unwrap_or_else(|| "-".into())
}

fn job_table(jobs: &[JobView]) -> String {
    let mut out = format!(
        "{:<36}  {:<9}  {:>8}  {:>10}  {:>11}  {:>12}  NAME\n",
        "ID", "STATUS", "PROGRESS", "GENERATION", "EVALUATIONS", "HYPERVOLUME"
    );
    for j in jobs {
        let _ = writeln!(
            out,
            "{:<36}  {:<9}  {:>7.1}%  {:>10}  {:>11}  {:>12}  {}",
            j.id,
            status_name(j.status),
            100.0 * j.progress,
            j.generation,
            j.evaluations,
            fmt_opt(j.hypervolume),
            j.name
        );
    }
    out
}

fn job_details(j: &JobView) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "id:          {}", j.id);
    let _ = writeln!(out, "name:        {}", j.name);
    let _ = writeln!(out, "status:      {}", status_name(j.status));
    let _ = writeln!(out, "problem:     {}", j.problem.name);
    if !j.problem.options.is_null() {
        let _ = writeln!(out, "options:     {}", j.problem.options);
    }
    let _ = writeln!(
        out,
        "algorithm:   population {}, seed {}, preset {:?}",
        j.algorithm.population, j.algorithm.seed, j.algorithm.preset
    );
    let _ = writeln!(
        out,
        "progress:    {:.1}% ({} of {} evaluations, generation {})",
        100.0 * j.progress,
        j.evaluations,
        j.budget_evaluations,
        j.generation
    );
    let _ = writeln!(out, "hypervolume: {}", fmt_opt(j.hypervolume));
    let _ = writeln!(out, "objectives:  {}", j.objective_names.join(", "));
    if let Some(f) = &j.failure {
        let _ = writeln!(out, "failure:     {f}");
    }
    out
}

/// CSV of a front ([`crate::output::front_csv`]).
pub fn front_csv(front: &FrontView) -> String {
    let rows: Vec<FrontRow<'_>> = front
        .points
        .iter()
        .map(|p| FrontRow {
            objectives: &p.objectives,
            metrics: &p.metrics,
            violation: p.violation,
            x: &p.x,
        })
        .collect();
    crate::output::front_csv(
        &front.objective_names,
        &front.metric_names,
        &front.variable_names,
        &rows,
    )
}

fn front_table(front: &FrontView) -> String {
    let mut out = format!(
        "job {}: {} points at generation {}\n",
        front.job_id,
        front.points.len(),
        front.generation
    );
    let mut header = vec!["candidate".to_string()];
    header.extend(front.objective_names.iter().cloned());
    header.extend(front.metric_names.iter().cloned());
    header.push("violation".into());
    let _ = writeln!(
        out,
        "{}",
        header
            .iter()
            .map(|h| format!("{h:>14}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    for p in &front.points {
        let mut cells = vec![format!("{:>14}", p.candidate_id)];
        for v in p.objectives.iter().chain(p.metrics.iter()) {
            cells.push(format!("{v:>14.6}"));
        }
        cells.push(format!("{:>14.6}", p.violation));
        let _ = writeln!(out, "{}", cells.join(" "));
    }
    out
}

#[derive(Clone, Copy)]
enum Method {
    Get,
    Post,
    Patch,
    Delete,
}

/// A blocking JSON client of API v1.
struct Api {
    base: String,
    token: String,
    http: reqwest::Client,
    runtime: tokio::runtime::Runtime,
}

impl Api {
    fn new(conn: &Connection) -> CliResult<Self> {
        let url = conn
            .url
            .as_deref()
            .filter(|u| !u.trim().is_empty())
            .ok_or_else(|| {
                CliError::Input(anyhow!(
                    "no coordinator given: set APEX_URL or pass --url (e.g. http://127.0.0.1:8080)"
                ))
            })?;
        let token = conn
            .token
            .clone()
            .filter(|t| !t.trim().is_empty())
            .ok_or_else(|| {
                CliError::Input(anyhow!("no token given: set APEX_TOKEN or pass --token"))
            })?;
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(10))
            .timeout(Duration::from_secs(60))
            .build()
            .runtime_err()?;
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .runtime_err()?;
        Ok(Api {
            base: apex_worker::api_base(url),
            token,
            http,
            runtime,
        })
    }

    fn call<B: serde::Serialize, T: DeserializeOwned>(
        &self,
        method: Method,
        path: &str,
        body: Option<&B>,
    ) -> CliResult<T> {
        let url = format!("{}{}", self.base, path);
        let mut req = match method {
            Method::Get => self.http.get(&url),
            Method::Post => self.http.post(&url),
            Method::Patch => self.http.patch(&url),
            Method::Delete => self.http.delete(&url),
        }
        .bearer_auth(&self.token);
        if let Some(b) = body {
            req = req.json(b);
        }
        let (status, bytes) = self
            .runtime
            .block_on(async {
                let resp = req.send().await?;
                let status = resp.status();
                let bytes = resp.bytes().await?;
                Ok::<_, reqwest::Error>((status, bytes))
            })
            .map_err(|e| {
                let what = if e.is_connect() {
                    "cannot connect".to_string()
                } else if e.is_timeout() {
                    "timed out".to_string()
                } else {
                    e.to_string()
                };
                CliError::Runtime(anyhow!(
                    "cannot reach the coordinator at {}: {what}",
                    self.base.trim_end_matches("/api/v1")
                ))
            })?;
        if status.is_success() {
            // 204: no body, read as JSON `null` (the unit type).
            let bytes: &[u8] = if bytes.is_empty() { b"null" } else { &bytes };
            return serde_json::from_slice(bytes).map_err(|e| {
                CliError::Runtime(anyhow!(
                    "the coordinator sent an unexpected answer to {url}: {e}"
                ))
            });
        }
        let message = match serde_json::from_slice::<ProblemDetails>(&bytes) {
            Ok(p) if p.detail.is_empty() => p.title,
            Ok(p) => format!("{}: {}", p.title, p.detail),
            Err(_) => {
                let text = String::from_utf8_lossy(&bytes);
                let text = text.trim();
                let reason = status.canonical_reason().unwrap_or("error");
                if text.is_empty() {
                    format!("HTTP {}: {reason}", status.as_u16())
                } else {
                    format!(
                        "HTTP {} {reason}: {}",
                        status.as_u16(),
                        text.chars().take(300).collect::<String>()
                    )
                }
            }
        };
        if status.is_client_error() {
            Err(CliError::Input(anyhow!(message)))
        } else {
            Err(CliError::Runtime(anyhow!(message)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apex_proto::FrontPoint;

    #[test]
    fn front_csv_has_objectives_metrics_violation_and_variables() {
        let front = FrontView {
            job_id: Uuid::nil(),
            generation: 3,
            objective_names: vec!["w1".into(), "w2".into()],
            metric_names: vec!["section_time_s".into()],
            variable_names: vec!["a".into(), "b".into()],
            points: vec![FrontPoint {
                candidate_id: 7,
                objectives: vec![0.5, 1.25],
                normalised: vec![0.0, 1.0],
                metrics: vec![8.0],
                violation: 0.0,
                x: vec![1.0, -2.0],
            }],
        };
        assert_eq!(
            front_csv(&front),
            "w1,w2,section_time_s,violation,a,b\n0.5,1.25,8,0,1,-2\n"
        );
    }

    #[test]
    fn lifetimes_and_times_read_and_print() {
        assert_eq!(parse_lifetime("30d"), Ok(30 * 86_400));
        assert_eq!(parse_lifetime("12h"), Ok(12 * 3600));
        assert_eq!(parse_lifetime("90m"), Ok(5400));
        assert_eq!(parse_lifetime("3600"), Ok(3600));
        assert_eq!(parse_lifetime("3600s"), Ok(3600));
        assert!(parse_lifetime("soon").is_err());
        assert!(parse_lifetime("3w").is_err());
        assert_eq!(time_text(0), "1970-01-01 00:00 UTC");
        assert_eq!(time_text(1_700_000_000_000), "2023-11-14 22:13 UTC");
    }

    #[test]
    fn statuses_parse_and_print_lowercase() {
        assert_eq!(parse_status("Running").unwrap(), JobStatus::Running);
        assert!(parse_status("sleeping").is_err());
        assert_eq!(status_name(JobStatus::Cancelled), "cancelled");
    }
}

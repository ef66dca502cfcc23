//! # apex-proto — the wire types of the coordinator's REST API v1
//!
//! Plain serde types shared by the coordinator (server), the workers and the
//! command-line clients, so the three cannot disagree about a field. No HTTP,
//! no SQL here: only the JSON shapes, their defaults and their documentation.
//! Request bodies refuse unknown fields (`deny_unknown_fields`), so a typo is a
//! 4xx answer naming the field rather than a silently ignored setting.
//!
//! Paths (all under `/api/v1`, bearer token in `Authorization`):
//!
//! | method | path | body → answer | role |
//! |---|---|---|---|
//! | POST | `/jobs` | [`JobSubmission`] → [`JobView`] (201) | submitter, admin |
//! | GET | `/jobs?status=running,paused` | → `Vec<`[`JobView`]`>` | viewer+ |
//! | GET | `/jobs/{id}` | → [`JobView`] | viewer+ |
//! | POST | `/jobs/{id}/cancel`, `/pause`, `/resume` | → [`JobView`] | submitter, admin |
//! | GET | `/jobs/{id}/front` | → [`FrontView`] | viewer+ |
//! | GET | `/jobs/{id}/history?since=G` | → `Vec<`[`GenerationView`]`>` (from generation G on; all without `since`) | viewer+ |
//! | GET | `/jobs/{id}/evaluations/{candidate}` | → [`EvaluationView`] | viewer+ |
//! | GET | `/jobs/{id}/solutions/{candidate}/timeseries` | → CSV (re-simulated) | viewer+ |
//! | GET | `/jobs/{id}/events` | → SSE stream of [`ProgressEvent`] | viewer+ |
//! | GET | `/jobs/{id}/plots/front.svg` | → SVG: the front, axes fitted to it (corner: w1–w2, the baseline at (1, 1) on the frame's edge, marked off scale, when outside), one `circle.hotspot[data-candidate]` per place a point is drawn, none covering another's centre | viewer+ |
//! | GET | `/jobs/{id}/plots/hypervolume.svg` | → SVG: hypervolume and feasible share against generation | viewer+ |
//! | GET | `/jobs/{id}/solutions/{candidate}/plots/track_map.svg`, `time_histories.svg`, `gg_diagram.svg` | → SVG: the solution re-simulated against the baseline (corner only) | viewer+ |
//! | GET | `/jobs/{id}/solutions/{candidate}/variables` | → `Vec<`[`VariableRow`]`>` | viewer+ |
//! | GET | `/problems` | → `Vec<`[`ProblemView`]`>`: every problem a job may name, its objectives, metrics and variables with units | viewer+ |
//! | POST | `/laps` | [`LapSubmission`] → [`LapView`] (201) | submitter, admin |
//! | GET | `/laps`, `/laps/{id}` | → `Vec<`[`LapView`]`>`, [`LapView`] | viewer+ |
//! | GET | `/laps/{id}/result` | → the lap report (`apex_problems::lap::LapReport`, as `lap.json`); 409 until completed | viewer+ |
//! | POST | `/laps/{id}/cancel`, `/pause`, `/resume` | → [`LapView`] (the current section's job follows) | submitter, admin |
//! | GET | `/laps/{id}/plots/map.svg`, `fronts.svg`, `speed.svg` | → SVG: gain per section on the circuit, the sections' fronts, the finished lap's speed trace | viewer+ |
//! | POST | `/workers` | [`WorkerRegistration`] → [`WorkerRegistered`] | worker |
//! | POST | `/workers/{id}/lease` | [`LeaseRequest`] → [`LeaseGrant`] (200) or 204 after the wait | worker |
//! | POST | `/workers/{id}/heartbeat` | [`Heartbeat`] → [`HeartbeatAck`] | worker |
//! | DELETE | `/workers/{id}` | → 204: a cleanly stopped worker deregisters (holding a lease: 409) | worker (the registering credential) |
//! | POST | `/leases/{id}/report` | [`ReportRequest`] → [`ReportAck`] | worker (holder) |
//! | POST | `/leases/{id}/release` | [`ReleaseRequest`] → [`ReleaseAck`] | worker (holder) |
//! | GET | `/workers` | → `Vec<`[`WorkerView`]`>`: the team's own workers, and the fleet's as anonymous capacity | viewer+ |
//! | DELETE | `/jobs/{id}` | → 204: a finished job, its candidates and history deleted | submitter, admin |
//! | POST | `/tokens` | [`TokenRequest`] → [`TokenCreated`] (201) | admin |
//! | GET | `/tokens` | → `Vec<`[`TokenView`]`>` (the team's; every team's for the operator) | admin |
//! | DELETE | `/tokens/{id}` | → [`TokenView`]: revoked | admin |
//! | GET | `/teams` | → `Vec<`[`TeamView`]`>`: weight, limits and usage | admin |
//! | PATCH | `/teams/{id}` | [`TeamLimitsUpdate`] → [`TeamView`] | operator (`APEX_ADMIN_TOKEN`) |
//!
//! Plus `/healthz`, `/readyz` and `/metrics` (Prometheus text) at the root.
//! Errors are `application/problem+json` bodies ([`ProblemDetails`], RFC 9457).

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use uuid::Uuid;

pub use apex_opt::Evaluation;

/// Smallest population a job may ask for.
pub const MIN_POPULATION: usize = 4;
/// Largest population a job may ask for.
pub const MAX_POPULATION: usize = 10_000;
/// Largest evaluation budget of one job.
pub const MAX_EVALUATIONS: u64 = 10_000_000;
/// Most threads a worker may declare.
pub const MAX_WORKER_THREADS: u32 = 4096;
/// Largest batch one lease may carry.
pub const MAX_LEASE_BATCH: u32 = 1_000;
/// Longest long-poll wait of a lease request [ms].
pub const MAX_LEASE_WAIT_MS: u64 = 60_000;
/// Largest request body the coordinator accepts [bytes].
pub const MAX_BODY_BYTES: usize = 1 << 20;
/// Shortest lifetime a token may be given [s].
pub const MIN_TOKEN_LIFETIME_S: u64 = 60;
/// Longest lifetime a token may be given [s]: ten years (none: no expiry).
pub const MAX_TOKEN_LIFETIME_S: u64 = 10 * 366 * 24 * 3600;

/// Longest name of a job or lap [characters].
pub const MAX_NAME_CHARS: usize = 200;

/// The rule for the name of a job or a lap: 1 to [`MAX_NAME_CHARS`]
/// characters, none of them a control character, not all white space (the
/// schema's `pattern` says the same). `Err` holds the reason, naming `field`.
pub fn check_name(field: &str, name: &str) -> Result<(), String> {
    if name.trim().is_empty()
        || name.chars().count() > MAX_NAME_CHARS
        || name.chars().any(char::is_control)
    {
        return Err(format!(
            "{field} must be 1 to {MAX_NAME_CHARS} characters, not all white space, without control characters"
        ));
    }
    Ok(())
}

/// The schema's `pattern` of a name (jobs, laps, teams, workers, problem
/// names a worker declares): not all white space, no control character.
/// The `#[schema(pattern = …)]` attributes below repeat it literally (a
/// test holds them to this constant).
pub const NAME_PATTERN: &str = r"^[^\u0000-\u001f\u007f-\u009f]*[^\s\u0000-\u001f\u007f-\u009f][^\u0000-\u001f\u007f-\u009f]*$";

/// The schema of a list of 1 to 100 names ([`WorkerRegistration::problems`]).
fn names_schema() -> utoipa::openapi::schema::ArrayBuilder {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, Type};
    ArrayBuilder::new()
        .items(
            ObjectBuilder::new()
                .schema_type(Type::String)
                .min_length(Some(1))
                .max_length(Some(MAX_NAME_CHARS))
                .pattern(Some(NAME_PATTERN)),
        )
        .min_items(Some(1))
        .max_items(Some(100))
}

/// The schema of [`LapSplit::sections`]: at most 200 `[from_m, to_m]` pairs, or `null`.
fn sections_schema() -> utoipa::openapi::schema::ArrayBuilder {
    use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, SchemaType, Type};
    ArrayBuilder::new()
        .schema_type(SchemaType::from_iter([Type::Array, Type::Null]))
        .items(
            ArrayBuilder::new()
                .items(ObjectBuilder::new().schema_type(Type::Number))
                .min_items(Some(2))
                .max_items(Some(2)),
        )
        .max_items(Some(200))
        .description(Some(
            "`[from_m, to_m]` windows covering the lap from the start line in order; absent: one section per corner",
        ))
}

/// Status of a job (lower case on the wire).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Paused,
    Completed,
    Cancelled,
    Failed,
}

/// A problem and its options, as the problem registry takes them:
/// `{"name": "corner", "options": {...}}`; `options` may be left out.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ProblemRef {
    /// A problem of the registry (`apex problem list`).
    pub name: String,
    /// The problem's options (`apex problem show NAME`); absent or `null`:
    /// its defaults. Benchmarks take none.
    #[serde(default, skip_serializing_if = "serde_json::Value::is_null")]
    #[schema(value_type = Option<Object>)]
    pub options: serde_json::Value,
}

/// Algorithm presets (see `apex_opt::Settings`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The paper's MATLAB gamultiobj options.
    #[default]
    Gamultiobj,
    /// Plain Deb NSGA-II.
    Deb,
}

fn default_population() -> usize {
    100
}
fn default_seed() -> u64 {
    1
}

/// Algorithm settings and budget of a job. Give `generations` or
/// `evaluations` (neither: 50 generations). `settings` overrides single
/// fields of the preset's `apex_opt::Settings` (e.g. `{"islands": 4}`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AlgorithmSpec {
    /// [`MIN_POPULATION`] to [`MAX_POPULATION`] (default 100).
    #[serde(default = "default_population")]
    #[schema(minimum = 4, maximum = 10000, default = 100)]
    pub population: usize,
    /// Generations after the initial one; `(generations + 1) × population`
    /// at most [`MAX_EVALUATIONS`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
    pub generations: Option<u32>,
    /// The budget in evaluations, at most [`MAX_EVALUATIONS`] (rounded up
    /// to whole generations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 10000000)]
    pub evaluations: Option<u64>,
    /// At most 2^63 − 1 (default 1).
    #[serde(default = "default_seed")]
    #[schema(maximum = 9223372036854775807_u64, default = 1)]
    pub seed: u64,
    #[serde(default)]
    pub preset: Preset,
    /// Fields of the preset's `apex_opt::Settings` to override.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub settings: Option<serde_json::Value>,
}

impl Default for AlgorithmSpec {
    fn default() -> Self {
        AlgorithmSpec {
            population: 100,
            generations: None,
            evaluations: None,
            seed: 1,
            preset: Preset::Gamultiobj,
            settings: None,
        }
    }
}

/// `POST /jobs`. The minimal body is accepted as it stands:
/// `{"name": "zdt1-demo", "problem": {"name": "zdt1"}, "algorithm": {"population": 100, "generations": 50, "seed": 1}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSubmission {
    /// 1 to 200 characters, none of them a control character, not all
    /// white space.
    #[schema(
        min_length = 1,
        max_length = 200,
        pattern = r"^[^\u0000-\u001f\u007f-\u009f]*[^\s\u0000-\u001f\u007f-\u009f][^\u0000-\u001f\u007f-\u009f]*$"
    )]
    pub name: String,
    pub problem: ProblemRef,
    #[serde(default)]
    pub algorithm: AlgorithmSpec,
}

/// How a lap is split (see `apex_problems::lap::LapSettings`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LapSplit {
    /// `[from_m, to_m]` windows covering the lap from the start line in
    /// order; absent: one section per corner.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(schema_with = sections_schema)]
    pub sections: Option<Vec<[f64; 2]>>,
    /// A detected piece shorter than this is merged into its neighbour [m]
    /// (default 100).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 10, maximum = 5000)]
    pub min_section_m: Option<f64>,
}

/// `POST /laps`: a whole lap optimised section by section, each section a
/// job of the `section` problem whose options are `problem.options` with the
/// section's window and start filled in. `algorithm` is each section's
/// (its `evaluations`, or `generations`, per section; section k is seeded
/// with `seed + k`).
/// `{"name": "bh", "problem": {"name": "section", "options": {"track": "BrandsHatch"}},
///   "algorithm": {"population": 30, "evaluations": 930, "seed": 1}}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LapSubmission {
    /// As a job's name.
    #[schema(
        min_length = 1,
        max_length = 200,
        pattern = r"^[^\u0000-\u001f\u007f-\u009f]*[^\s\u0000-\u001f\u007f-\u009f][^\u0000-\u001f\u007f-\u009f]*$"
    )]
    pub name: String,
    pub problem: ProblemRef,
    #[serde(default)]
    pub lap: LapSplit,
    #[serde(default)]
    pub algorithm: AlgorithmSpec,
}

/// One section of a lap as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LapSectionView {
    /// 1, 2, … in driving order.
    pub number: usize,
    pub from_m: f64,
    pub to_m: f64,
    /// `pending`, `running` (its job is the lap's current one) or `done`.
    pub state: String,
    /// The section's job, once it has one.
    #[schema(required)]
    pub job_id: Option<Uuid>,
    /// Done sections: the chosen solution against the lap driver's own run
    /// from the same start and the QSS bound.
    #[schema(required)]
    pub time_s: Option<f64>,
    #[schema(required)]
    pub exit_speed_kmh: Option<f64>,
    #[schema(required)]
    pub baseline_time_s: Option<f64>,
    #[schema(required)]
    pub baseline_exit_speed_kmh: Option<f64>,
    #[schema(required)]
    pub qss_time_s: Option<f64>,
    #[schema(required)]
    pub gain_s: Option<f64>,
}

/// A lap as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LapView {
    pub id: Uuid,
    pub team_id: Uuid,
    pub name: String,
    pub status: JobStatus,
    pub track: String,
    pub lap_length_m: f64,
    pub sections: Vec<LapSectionView>,
    /// The chained lap time of the sections done so far, and when all are
    /// done the lap time [s].
    pub chained_time_s: f64,
    #[schema(required)]
    pub lap_time_s: Option<f64>,
    /// The closed-loop driver's lap and the QSS bound [s].
    #[schema(required)]
    pub baseline_lap_time_s: Option<f64>,
    pub qss_lap_time_s: f64,
    /// One run of the whole lap with the chosen solutions [s].
    #[schema(required)]
    pub resimulated_lap_time_s: Option<f64>,
    /// Share of the sections done, [0, 1].
    pub progress: f64,
    #[schema(required)]
    pub failure: Option<String>,
    pub created_at_ms: i64,
    pub updated_at_ms: i64,
}

/// A job as the API shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct JobView {
    pub id: Uuid,
    pub team_id: Uuid,
    pub name: String,
    pub problem: ProblemRef,
    pub algorithm: AlgorithmSpec,
    pub status: JobStatus,
    /// Generations completed (0 while the initial sample is evaluated).
    pub generation: u64,
    /// Evaluations told to the optimiser so far.
    pub evaluations: u64,
    /// The budget in evaluations (generations × population where given so).
    pub budget_evaluations: u64,
    /// Share of the budget done, [0, 1].
    pub progress: f64,
    /// Hypervolume of the current front against the problem's reference point.
    #[schema(required)]
    pub hypervolume: Option<f64>,
    pub objective_names: Vec<String>,
    /// The best value of each objective over the feasible solutions of the
    /// current population (for the corner: the lowest w1 and the lowest w2,
    /// possibly of two different solutions); empty until one is known.
    #[serde(default)]
    #[schema(required)]
    pub best_objectives: Vec<f64>,
    /// A simulated problem's best section time and exit speed against the
    /// baseline's; null for a benchmark, and in a list for a job whose
    /// baseline this coordinator has not simulated yet (it does so in the
    /// background: a later list has it).
    #[serde(default)]
    #[schema(required)]
    pub drive: Option<DriveView>,
    #[schema(required)]
    pub failure: Option<String>,
    /// Milliseconds since the Unix epoch.
    pub created_at_ms: i64,
    pub updated_at_ms: i64,
}

/// One point of a front.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FrontPoint {
    pub candidate_id: u64,
    /// Raw objectives (for the corner: w1, w2, already normalised to the baseline).
    pub objectives: Vec<f64>,
    /// Objectives scaled to [0, 1] over the front (ideal → 0, nadir → 1).
    pub normalised: Vec<f64>,
    /// Extra numbers (corner: section_time_s, exit_speed_kmh).
    pub metrics: Vec<f64>,
    pub violation: f64,
    pub x: Vec<f64>,
}

/// `GET /jobs/{id}/front`: the current non-dominated set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FrontView {
    pub job_id: Uuid,
    pub generation: u64,
    pub objective_names: Vec<String>,
    pub metric_names: Vec<String>,
    pub variable_names: Vec<String>,
    pub points: Vec<FrontPoint>,
}

/// One row of `GET /jobs/{id}/history`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GenerationView {
    pub generation: u64,
    pub evaluations: u64,
    #[schema(required)]
    pub hypervolume: Option<f64>,
    pub feasible_share: f64,
    pub front_size: usize,
}

/// `GET /jobs/{id}/evaluations/{candidate}`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct EvaluationView {
    pub job_id: Uuid,
    pub candidate_id: u64,
    pub generation: u64,
    pub x: Vec<f64>,
    /// `pending`, `leased` or `done`.
    pub status: String,
    #[schema(required)]
    pub evaluation: Option<Evaluation>,
}

/// An SSE `progress` event of `GET /jobs/{id}/events`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProgressEvent {
    pub job_id: Uuid,
    pub status: JobStatus,
    pub generation: u64,
    pub evaluations: u64,
    pub budget_evaluations: u64,
    #[schema(required)]
    pub hypervolume: Option<f64>,
}

/// `POST /workers`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct WorkerRegistration {
    #[schema(
        min_length = 1,
        max_length = 200,
        pattern = r"^[^\u0000-\u001f\u007f-\u009f]*[^\s\u0000-\u001f\u007f-\u009f][^\u0000-\u001f\u007f-\u009f]*$"
    )]
    pub name: String,
    /// Problem names this worker can evaluate (1 to 100).
    #[schema(schema_with = names_schema)]
    pub problems: Vec<String>,
    /// 1 to [`MAX_WORKER_THREADS`].
    #[schema(minimum = 1, maximum = 4096)]
    pub threads: u32,
    /// The id to register under, chosen by the worker and kept across its
    /// restarts (`apex up` keeps one in its data folder): a known id of the
    /// same credential starts a new session of that worker instead of a new
    /// row; one registered by another credential is refused (409). Absent:
    /// the coordinator picks a new id.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worker_id: Option<Uuid>,
    /// The version of what the worker's evaluations return
    /// (`apex_problems::EVALUATION_VERSION` of its release): a coordinator
    /// registers only workers of its own version (409 otherwise), so a job
    /// never mixes results of two versions of the physics. Absent: 1 (the
    /// workers released before the field, whose results are version 1's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1)]
    pub evaluation_version: Option<u32>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WorkerRegistered {
    pub worker_id: Uuid,
    /// How long a lease lasts unless extended by a heartbeat [ms].
    pub lease_ms: u64,
    /// How often the worker should heartbeat [ms].
    pub heartbeat_ms: u64,
}

/// `POST /workers/{id}/lease`: long-polls up to `wait_ms` for work.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LeaseRequest {
    /// 1 to [`MAX_LEASE_BATCH`].
    #[schema(minimum = 1, maximum = 1000)]
    pub max_candidates: u32,
    /// At most [`MAX_LEASE_WAIT_MS`] (default 0: answer at once).
    #[serde(default)]
    #[schema(maximum = 60000)]
    pub wait_ms: u64,
}

/// One candidate to evaluate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LeaseItem {
    pub job_id: Uuid,
    pub candidate_id: u64,
    pub generation: u64,
    pub problem: ProblemRef,
    pub x: Vec<f64>,
}

/// A batch of work under one lease.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LeaseGrant {
    pub lease_id: Uuid,
    pub expires_at_ms: i64,
    pub items: Vec<LeaseItem>,
}

/// `POST /workers/{id}/heartbeat`: the worker is alive; extend these leases.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Heartbeat {
    /// At most [`MAX_LEASE_BATCH`].
    #[serde(default)]
    #[schema(max_items = 1000)]
    pub lease_ids: Vec<Uuid>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HeartbeatAck {
    /// Leases extended; a lease not listed has expired or is not this worker's.
    pub extended: Vec<Uuid>,
}

/// One result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportItem {
    pub job_id: Uuid,
    pub candidate_id: u64,
    pub evaluation: Evaluation,
}

/// `POST /leases/{id}/report`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReportRequest {
    pub worker_id: Uuid,
    /// 1 to [`MAX_LEASE_BATCH`].
    #[schema(min_items = 1, max_items = 1000)]
    pub results: Vec<ReportItem>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ReportAck {
    pub accepted: usize,
    /// Candidates of the lease still waiting for a result.
    pub remaining: usize,
}

/// `POST /leases/{id}/release`: hand the lease's unreported candidates back.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReleaseRequest {
    pub worker_id: Uuid,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ReleaseAck {
    pub released: u64,
}

/// `GET /workers`. A fleet-wide worker (of the admin team) shown to
/// another team is anonymous capacity: named `fleet`, no counts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct WorkerView {
    pub id: Uuid,
    pub name: String,
    /// A fleet-wide worker (the admin team's): it serves every team.
    #[serde(default)]
    #[schema(required)]
    pub fleet: bool,
    pub problems: Vec<String>,
    pub threads: u32,
    pub alive: bool,
    pub evaluations: u64,
    /// Average accepted results per second between registering and last
    /// seen; 0 for a worker that is not alive.
    #[serde(default)]
    #[schema(required)]
    pub evaluations_per_s: f64,
    pub last_seen_ms: i64,
    /// The version of what its evaluations return (see
    /// `WorkerRegistration::evaluation_version`): one of another version
    /// than the coordinator's gets no new work. Absent (an older
    /// coordinator): 1.
    #[serde(default = "first_evaluation_version")]
    #[schema(required, minimum = 1)]
    pub evaluation_version: u32,
}

fn first_evaluation_version() -> u32 {
    1
}

/// One row of `GET /jobs/{id}/solutions/{candidate}/variables`: a decision
/// variable of the solution beside the baseline's value and the bounds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VariableRow {
    pub name: String,
    /// Unit of the value (`""` when dimensionless or unknown).
    pub unit: String,
    pub value: f64,
    /// The baseline driver's value (corner only).
    #[schema(required)]
    pub baseline: Option<f64>,
    pub lower: f64,
    pub upper: f64,
    /// `continuous`, or `discrete` for a whole number (the corner gear).
    #[serde(default = "continuous")]
    pub kind: String,
}

fn continuous() -> String {
    "continuous".into()
}

/// A number a problem reports about a solution (an objective or a metric).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct QuantityView {
    pub name: String,
    /// `-` for a ratio or a dimensionless value.
    pub unit: String,
    pub description: String,
    /// The baseline's value with the default options (the corner: w1 = w2 =
    /// 1 and its section time and exit speed); null for a benchmark and when
    /// it depends on the options (a section).
    #[schema(required)]
    pub baseline: Option<f64>,
}

/// A decision variable of a problem with the default options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProblemVariableView {
    pub name: String,
    pub unit: String,
    /// `continuous`, or `discrete` for a whole number.
    pub kind: String,
    pub lower: f64,
    pub upper: f64,
    /// The baseline's value; null for a benchmark.
    #[schema(required)]
    pub baseline: Option<f64>,
}

/// One problem of `GET /problems`: what a job of it optimises.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProblemView {
    pub name: String,
    pub summary: String,
    /// A job must give options (`problem.options`); otherwise the defaults run.
    pub options_required: bool,
    /// Solutions are simulated drives (track map, time histories, gg-diagram, time series).
    pub simulated: bool,
    /// Minimised, in this order.
    pub objectives: Vec<QuantityView>,
    /// Reported beside the objectives, never optimised.
    pub metrics: Vec<QuantityView>,
    /// With the default options; empty when they depend on the options.
    pub variables: Vec<ProblemVariableView>,
}

/// A simulated job's best section time and exit speed against its baseline's
/// (the corner's and a section's w1 = t / t_base and w2 = v_base / v turned
/// back into seconds and km/h).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DriveView {
    /// The baseline's section time tAC [s].
    pub baseline_section_time_s: f64,
    /// The baseline's exit speed vC [km/h].
    pub baseline_exit_speed_kmh: f64,
    /// The lowest section time of the feasible population [s] (best w1 × the
    /// baseline's); null until one is known.
    #[schema(required)]
    pub best_section_time_s: Option<f64>,
    /// The highest exit speed of the feasible population [km/h] (the
    /// baseline's / best w2); null until one is known. Possibly of another
    /// solution than the best time.
    #[schema(required)]
    pub best_exit_speed_kmh: Option<f64>,
}

/// Token roles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Admin,
    Submitter,
    Viewer,
    Worker,
}

/// `POST /tokens` (admin).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TokenRequest {
    /// Team name; created if new.
    #[schema(
        min_length = 1,
        max_length = 200,
        pattern = r"^[^\u0000-\u001f\u007f-\u009f]*[^\s\u0000-\u001f\u007f-\u009f][^\u0000-\u001f\u007f-\u009f]*$"
    )]
    pub team: String,
    pub role: Role,
    /// Free text for people (at most 200 characters, no control
    /// characters), shown by `GET /tokens`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(max_length = 200, pattern = r"^[^\u0000-\u001f\u007f-\u009f]*$")]
    pub label: Option<String>,
    /// Lifetime in seconds, [`MIN_TOKEN_LIFETIME_S`] to
    /// [`MAX_TOKEN_LIFETIME_S`]; none: the token does not expire.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 60, maximum = 316224000)]
    pub expires_in_s: Option<u64>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenCreated {
    /// The token's id (for `DELETE /tokens/{id}`); not the secret.
    pub id: Uuid,
    /// The secret, shown this once.
    pub token: String,
    pub team: String,
    pub team_id: Uuid,
    pub role: Role,
    /// When it stops working (ms since the epoch); none: never.
    #[schema(required)]
    pub expires_at_ms: Option<i64>,
}

/// A token as `GET /tokens` shows it (never its secret).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TokenView {
    pub id: Uuid,
    pub team: String,
    pub team_id: Uuid,
    pub role: Role,
    pub label: String,
    pub created_at_ms: i64,
    #[schema(required)]
    pub expires_at_ms: Option<i64>,
    /// Its last use, to the minute; none: never used.
    #[schema(required)]
    pub last_used_at_ms: Option<i64>,
    pub revoked: bool,
    #[schema(required)]
    pub revoked_at_ms: Option<i64>,
}

/// A team's limits (see `docs/security.md`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct TeamLimits {
    /// Share of the fleet against the other teams with work.
    pub weight: u32,
    /// Jobs not finished (queued, running, paused) at once.
    pub max_active_jobs: u64,
    /// Evaluations still to do over the team's unfinished jobs.
    pub max_queued_evaluations: u64,
    /// Evaluations the team's jobs store or will store.
    pub max_stored_evaluations: u64,
    /// Estimated cost of one job, in integrator steps.
    pub max_job_cost: u64,
}

/// What a team uses of its limits now.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct TeamUsage {
    pub active_jobs: u64,
    pub queued_evaluations: u64,
    pub stored_evaluations: u64,
}

/// `GET /teams`: a team with its weight, limits and usage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TeamView {
    pub id: Uuid,
    pub name: String,
    /// The admin team: its workers serve (and its results may be cached
    /// for) every team.
    pub fleet: bool,
    pub limits: TeamLimits,
    pub usage: TeamUsage,
}

/// `PATCH /teams/{id}`: the fields given are set, the others kept.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TeamLimitsUpdate {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 1000)]
    pub weight: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 100000)]
    pub max_active_jobs: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 1000000000000_u64)]
    pub max_queued_evaluations: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 1000000000000_u64)]
    pub max_stored_evaluations: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schema(minimum = 1, maximum = 1000000000000000_u64)]
    pub max_job_cost: Option<u64>,
}

/// An error answer, `application/problem+json` (RFC 9457).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ProblemDetails {
    /// A URI reference naming the kind of problem, e.g. `/problems/invalid-body`.
    #[serde(rename = "type")]
    pub kind: String,
    pub title: String,
    pub status: u16,
    pub detail: String,
    /// A refused limit (429, 403 `/problems/limit-exceeded`): which one,
    /// e.g. `max_active_jobs`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit: Option<String>,
    /// The team's use of that limit now.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub current: Option<u64>,
    /// What the refused request would have added.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub requested: Option<u64>,
    /// The limit's value.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maximum: Option<u64>,
}

impl ProblemDetails {
    /// A problem without the limit members.
    pub fn new(
        kind: impl Into<String>,
        title: impl Into<String>,
        status: u16,
        detail: impl Into<String>,
    ) -> Self {
        ProblemDetails {
            kind: kind.into(),
            title: title.into(),
            status,
            detail: detail.into(),
            limit: None,
            current: None,
            requested: None,
            maximum: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimal_job_file_is_accepted() {
        let j: JobSubmission = serde_json::from_str(
            r#"{"name": "zdt1-demo", "problem": {"name": "zdt1"}, "algorithm": {"population": 100, "generations": 50, "seed": 1}}"#,
        )
        .unwrap();
        assert_eq!(j.algorithm.population, 100);
        assert_eq!(j.algorithm.preset, Preset::Gamultiobj);
        assert!(j.problem.options.is_null());
    }

    #[test]
    fn unknown_fields_are_refused() {
        let e = serde_json::from_str::<JobSubmission>(
            r#"{"name": "x", "problem": {"name": "zdt1"}, "colour": 1}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("colour"), "{e}");
    }
}

//! The values that go in and out of the store.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use uuid::Uuid;

use crate::StoreError;

macro_rules! id_type {
    ($(#[$doc:meta])* $name:ident) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        #[serde(transparent)]
        pub struct $name(pub Uuid);

        impl $name {
            /// A fresh random (version 4) id.
            pub fn new_random() -> Self {
                Self(Uuid::new_v4())
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                self.0.hyphenated().fmt(f)
            }
        }

        impl FromStr for $name {
            type Err = uuid::Error;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                Uuid::parse_str(s).map(Self)
            }
        }

        impl From<Uuid> for $name {
            fn from(u: Uuid) -> Self {
                Self(u)
            }
        }
    };
}

id_type!(
    /// A team: the unit of isolation. A team sees only its own jobs.
    TeamId
);
id_type!(
    /// A bearer token (its id, not its secret).
    TokenId
);
id_type!(
    /// An optimisation job.
    JobId
);
id_type!(
    /// One lease: a batch of candidates handed to one worker until a deadline.
    LeaseId
);
id_type!(
    /// A registered worker process.
    WorkerId
);
id_type!(
    /// A lap optimised section by section (each section a job).
    LapId
);

macro_rules! text_enum {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $text:literal),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
        #[serde(rename_all = "lowercase")]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The text stored in the database and used on the wire.
            pub fn as_str(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl FromStr for $name {
            type Err = StoreError;
            fn from_str(s: &str) -> Result<Self, StoreError> {
                match s {
                    $($text => Ok($name::$variant),)+
                    other => Err(StoreError::InvalidInput(format!(
                        concat!("unknown ", stringify!($name), " {:?}"),
                        other
                    ))),
                }
            }
        }
    };
}

text_enum!(
    /// What a token may do. The coordinator decides what each role allows.
    Role {
        /// Manages the team's tokens and everything a submitter may do.
        Admin = "admin",
        /// Submits, pauses, resumes and cancels jobs.
        Submitter = "submitter",
        /// Reads jobs and fronts.
        Viewer = "viewer",
        /// Leases candidates and reports results.
        Worker = "worker",
    }
);

text_enum!(
    /// The life cycle of a job. See [`JobStatus::can_become`].
    JobStatus {
        /// Created, not started.
        Queued = "queued",
        /// Its pending candidates are handed to workers.
        Running = "running",
        /// Kept, but nothing new is leased.
        Paused = "paused",
        /// The optimiser finished (terminal).
        Completed = "completed",
        /// Stopped by a user (terminal).
        Cancelled = "cancelled",
        /// Stopped by an error (terminal), see `failure_reason`.
        Failed = "failed",
    }
);

impl JobStatus {
    /// `true` for completed, cancelled and failed: nothing leaves these.
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobStatus::Completed | JobStatus::Cancelled | JobStatus::Failed
        )
    }

    /// The legal transitions:
    ///
    /// | from \ to | running | paused | completed | cancelled | failed |
    /// |-----------|---------|--------|-----------|-----------|--------|
    /// | queued    | start   | pause  |           | cancel    | fail   |
    /// | running   |         | pause  | finish    | cancel    | fail   |
    /// | paused    | resume  |        | finish    | cancel    | fail   |
    ///
    /// Terminal states go nowhere; nothing goes back to queued.
    pub fn can_become(self, to: JobStatus) -> bool {
        use JobStatus::*;
        matches!(
            (self, to),
            (Queued, Running | Paused | Cancelled | Failed)
                | (Running, Paused | Completed | Cancelled | Failed)
                | (Paused, Running | Completed | Cancelled | Failed)
        )
    }
}

/// The status changes a user asks for, with the states each is allowed from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JobAction {
    /// queued → running.
    Start,
    /// queued | running → paused.
    Pause,
    /// paused → running.
    Resume,
    /// queued | running | paused → cancelled.
    Cancel,
}

impl JobAction {
    /// The states this action may start from.
    pub fn from_states(self) -> &'static [JobStatus] {
        use JobStatus::*;
        match self {
            JobAction::Start => &[Queued],
            JobAction::Pause => &[Queued, Running],
            JobAction::Resume => &[Paused],
            JobAction::Cancel => &[Queued, Running, Paused],
        }
    }

    /// The state this action leads to.
    pub fn target(self) -> JobStatus {
        match self {
            JobAction::Start | JobAction::Resume => JobStatus::Running,
            JobAction::Pause => JobStatus::Paused,
            JobAction::Cancel => JobStatus::Cancelled,
        }
    }
}

/// A team.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Team {
    pub id: TeamId,
    pub name: String,
    pub created_at: i64,
}

/// What an authenticated bearer token stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TokenInfo {
    pub token_id: TokenId,
    pub team_id: TeamId,
    pub role: Role,
    /// When it stops authenticating (ms since the epoch); `None`: never.
    pub expires_at: Option<i64>,
}

/// A stored token, without its secret (which the store does not have).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TokenRecord {
    pub id: TokenId,
    pub team_id: TeamId,
    pub role: Role,
    pub label: String,
    pub created_at: i64,
    pub revoked: bool,
    pub revoked_at: Option<i64>,
    /// When it stops authenticating; `None`: never.
    pub expires_at: Option<i64>,
    /// Its last use, to the minute ([`crate::Store::touch_token`]); `None`: never used.
    pub last_used_at: Option<i64>,
}

/// What a new token is: role, label for people, optional expiry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TokenSpec {
    pub role: Role,
    pub label: String,
    /// ms since the epoch; must lie after the creation time.
    pub expires_at: Option<i64>,
}

/// The fair-share weight and the limits of one team, as they apply (a
/// limit the admin never set is [`TeamLimits::DEFAULT`]'s).
///
/// Why each exists (docs/security.md has the table): without them one team
/// could fill the database and the fleet (20 jobs of population 10 000 × 999
/// generations were once accepted in 8 s).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeamLimits {
    /// Share of the fleet against other teams with work (1..=1000).
    pub weight: u32,
    /// Jobs not finished (queued, running or paused) at once.
    pub max_active_jobs: u64,
    /// Evaluations still to do, summed over the team's unfinished jobs.
    pub max_queued_evaluations: u64,
    /// Evaluations the team's jobs store or will store (every job's budget,
    /// finished ones included, until the job is deleted).
    pub max_stored_evaluations: u64,
    /// Estimated cost of one job: evaluations × cost of one evaluation, in
    /// integrator steps (`apex_problems::evaluation_cost`).
    pub max_job_cost: u64,
}

impl TeamLimits {
    /// The defaults: room for several paper-sized jobs (10 100 evaluations of
    /// at most 1 500 steps each) at once, not for a fleet-filling flood.
    pub const DEFAULT: TeamLimits = TeamLimits {
        weight: 1,
        max_active_jobs: 8,
        max_queued_evaluations: 1_000_000,
        max_stored_evaluations: 5_000_000,
        max_job_cost: 200_000_000,
    };

    /// Whether a new job of `budget_evaluations` and `estimated_cost` fits
    /// these limits at `usage`; the first limit it breaks otherwise. The
    /// store checks it in the transaction that writes the job; a coordinator
    /// may check it first, before it spends anything on the job.
    pub fn admit(
        &self,
        usage: &TeamUsage,
        budget_evaluations: u64,
        estimated_cost: u64,
    ) -> Result<(), StoreError> {
        self.admit_sections(usage, budget_evaluations, 1, estimated_cost)
    }

    /// Whether a lap of `sections` jobs run one after another, each of at
    /// most `budget_evaluations` and `max_section_cost`, fits these limits
    /// at `usage`: one job active and queued at a time, all of them stored.
    /// Each section's job is admitted again when it is made.
    pub fn admit_sections(
        &self,
        usage: &TeamUsage,
        budget_evaluations: u64,
        sections: u64,
        max_section_cost: u64,
    ) -> Result<(), StoreError> {
        let estimated_cost = max_section_cost;
        let over = |limit: Limit, current: u64, requested: u64| {
            let maximum = self.of(limit);
            if current.saturating_add(requested) > maximum {
                Err(StoreError::LimitExceeded {
                    limit,
                    current,
                    requested,
                    maximum,
                })
            } else {
                Ok(())
            }
        };
        over(Limit::JobCost, 0, estimated_cost)?;
        over(Limit::ActiveJobs, usage.active_jobs, 1)?;
        over(
            Limit::QueuedEvaluations,
            usage.queued_evaluations,
            budget_evaluations,
        )?;
        over(
            Limit::StoredEvaluations,
            usage.stored_evaluations,
            budget_evaluations.saturating_mul(sections),
        )
    }

    /// The value of one limit.
    pub fn of(&self, limit: Limit) -> u64 {
        match limit {
            Limit::ActiveJobs => self.max_active_jobs,
            Limit::QueuedEvaluations => self.max_queued_evaluations,
            Limit::StoredEvaluations => self.max_stored_evaluations,
            Limit::JobCost => self.max_job_cost,
        }
    }
}

/// A change of a team's weight and limits: `None` keeps a value as it is.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LimitsUpdate {
    pub weight: Option<u32>,
    pub max_active_jobs: Option<u64>,
    pub max_queued_evaluations: Option<u64>,
    pub max_stored_evaluations: Option<u64>,
    pub max_job_cost: Option<u64>,
}

/// What a team uses now, against its [`TeamLimits`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeamUsage {
    pub active_jobs: u64,
    pub queued_evaluations: u64,
    pub stored_evaluations: u64,
}

/// One of a team's limits, by the name the API and `apex team set-limits` use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Limit {
    ActiveJobs,
    QueuedEvaluations,
    StoredEvaluations,
    JobCost,
}

impl Limit {
    pub const ALL: &'static [Limit] = &[
        Limit::ActiveJobs,
        Limit::QueuedEvaluations,
        Limit::StoredEvaluations,
        Limit::JobCost,
    ];

    /// The field name (`max_active_jobs`, …).
    pub fn as_str(self) -> &'static str {
        match self {
            Limit::ActiveJobs => "max_active_jobs",
            Limit::QueuedEvaluations => "max_queued_evaluations",
            Limit::StoredEvaluations => "max_stored_evaluations",
            Limit::JobCost => "max_job_cost",
        }
    }

    /// Whether waiting helps: running jobs finish and drain the queue, but
    /// stored evaluations stay until a job is deleted and a job's cost is
    /// its own. The API answers 429 for the first kind, 403 for the second.
    pub fn passes_with_time(self) -> bool {
        matches!(self, Limit::ActiveJobs | Limit::QueuedEvaluations)
    }
}

impl fmt::Display for Limit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A team with its weight, limits and usage.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TeamRecord {
    pub id: TeamId,
    pub name: String,
    pub created_at: i64,
    /// Its workers' results serve every team from the cache (the admin team).
    pub fleet: bool,
    pub limits: TeamLimits,
    pub usage: TeamUsage,
}

/// Who registered a worker: only the same credential may act as it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WorkerOwner {
    /// The team of the registering token; the cache files the worker's
    /// results under it.
    pub team: TeamId,
    /// `token:<id>` for a stored token, or a name for a credential of the
    /// coordinator's environment (`env:admin`, `env:worker`).
    pub credential: String,
}

/// A freshly created token. `secret` exists only here: show it once.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NewToken {
    pub id: TokenId,
    pub secret: String,
}

/// What a user submits (after the coordinator validated it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NewJob {
    /// Free text for people.
    pub name: String,
    /// The problem's name, matched against the problems a worker can simulate.
    pub problem: String,
    /// Everything a worker needs to simulate a candidate (opaque to the store).
    pub problem_spec: Value,
    /// Optimiser settings (opaque to the store).
    pub algorithm: Value,
    pub seed: i64,
    /// Evaluation / generation / time budget (opaque to the store).
    pub budget: Value,
    /// The optimiser's serialised state after the first `ask` (opaque).
    pub state: String,
    /// Evaluations the job will have done when it finishes (its budget),
    /// counted against the team's queued and stored evaluations.
    pub budget_evaluations: u64,
    /// Its estimated cost (budget × cost of one evaluation), against the
    /// team's `max_job_cost`.
    pub estimated_cost: u64,
    /// The version of what evaluating a candidate returns (the
    /// coordinator's `apex_problems::EVALUATION_VERSION`): part of the
    /// problem's hash, so the evaluation cache never answers a job with a
    /// result another version computed ([`crate::problem_hash`]).
    pub evaluation_version: u32,
}

/// One candidate to evaluate: the optimiser's id and its decision vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NewCandidate {
    /// Unique within the job over the whole run; at most `i64::MAX`.
    pub id: u64,
    pub x: Value,
}

/// A job with everything stored about it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Job {
    pub id: JobId,
    pub team_id: TeamId,
    pub name: String,
    pub problem: String,
    pub problem_spec: Value,
    /// sha256 hex of the canonical JSON of `problem_spec`.
    pub problem_hash: String,
    pub algorithm: Value,
    pub seed: i64,
    pub budget: Value,
    pub status: JobStatus,
    /// The optimiser's state as last written by `create_job` /
    /// `advance_generation`; read only by [`crate::Store::load_job_with_state`] (it is
    /// megabytes for a large population, and a job view polled by a
    /// dashboard must not read it each time), `None` otherwise.
    pub state: Option<String>,
    /// The generation being evaluated (or, once completed, the last one evaluated).
    pub generation: i64,
    /// Candidates done, by a worker's report, the cache, or `mark_done`.
    pub evaluations: i64,
    /// Of `evaluations`, how many came from the evaluation cache.
    pub cache_hits: i64,
    pub hypervolume: Option<f64>,
    /// The lowest value of each objective over the feasible population, as
    /// the last advance stored it ([`GenerationStats::best_objectives`]);
    /// `None` before the first advance, and for jobs last advanced by a
    /// store older than migration 0005 (sqlite 0004).
    pub best_objectives: Option<Vec<f64>>,
    /// Bumped by every `advance_generation`: the compare-and-swap token.
    pub version: i64,
    pub failure_reason: Option<String>,
    pub created_at: i64,
    pub updated_at: i64,
}

/// A job without its (possibly large) specs and state, for listings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JobSummary {
    pub id: JobId,
    pub team_id: TeamId,
    pub name: String,
    pub problem: String,
    pub status: JobStatus,
    pub generation: i64,
    pub evaluations: i64,
    pub cache_hits: i64,
    pub hypervolume: Option<f64>,
    pub version: i64,
    pub failure_reason: Option<String>,
    pub created_at: i64,
    pub updated_at: i64,
}

/// Where a candidate is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CandidateStatus {
    Pending,
    Leased,
    Done,
}

impl CandidateStatus {
    pub(crate) fn parse(s: &str) -> Result<Self, StoreError> {
        match s {
            "pending" => Ok(CandidateStatus::Pending),
            "leased" => Ok(CandidateStatus::Leased),
            "done" => Ok(CandidateStatus::Done),
            other => Err(StoreError::Corrupt(format!(
                "unknown candidate status {other:?}"
            ))),
        }
    }
}

/// One candidate of a job as stored: its decision vector and, once
/// evaluated (or found in the cache), its result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CandidateRecord {
    pub job_id: JobId,
    pub candidate_id: u64,
    pub generation: i64,
    pub x: Value,
    pub status: CandidateStatus,
    /// The evaluation as reported; `None` until `status` is `Done`.
    pub result: Option<Value>,
}

/// One candidate handed to a worker.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeasedCandidate {
    pub job_id: JobId,
    pub candidate_id: u64,
    pub generation: i64,
    pub problem: String,
    pub problem_spec: Value,
    /// The decision vector as stored: the JSON text of an array of numbers,
    /// handed on unparsed (a herd's leases carry tens of thousands of them).
    pub x_json: String,
}

/// One worker's request for work in [`crate::Store::lease_many`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LeaseAsk {
    pub worker: WorkerId,
    /// Only this team's jobs (`None`: every team's).
    pub team: Option<TeamId>,
    /// At most this many candidates.
    pub max_n: usize,
    /// Problem names the worker can evaluate.
    pub problems: Vec<String>,
}

/// Workers waiting for work at the moment a generation is written: its
/// candidates are leased to them in the same transaction that inserts them
/// ([`crate::Store::advance_generation_with`],
/// [`crate::Store::create_started_job`]).
///
/// Why: when a generation appears, every long-polling worker wakes at once.
/// Leasing afterwards writes every candidate row a second time (status and
/// lease) and reads it back, which for a 10 000-candidate generation was
/// most of the time the herd waited. Written leased from the start, the
/// candidates cost the herd nothing more than the lease rows.
#[derive(Clone, Copy, Debug)]
pub struct Handout<'a> {
    /// In the order they are served; an ask whose team scope or problems do
    /// not fit the job, or whose worker is unknown, gets nothing.
    pub asks: &'a [LeaseAsk],
    /// Length of the leases handed out.
    pub lease_ms: i64,
}

impl Handout<'_> {
    /// Nobody waiting.
    pub const NONE: Handout<'static> = Handout {
        asks: &[],
        lease_ms: 0,
    };
}

/// A batch of candidates held by one worker until `expires_at`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Lease {
    pub id: LeaseId,
    pub worker_id: WorkerId,
    pub expires_at: i64,
    /// Oldest job first, then by candidate id.
    pub items: Vec<LeasedCandidate>,
}

/// One result in a report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReportItem {
    pub job_id: JobId,
    pub candidate_id: u64,
    /// Objectives, constraint violations, failure reason… (opaque to the store).
    pub result: Value,
}

/// One worker's report in [`crate::Store::report_many`].
#[derive(Clone, Debug, PartialEq)]
pub struct ReportAsk {
    pub lease: LeaseId,
    pub worker: WorkerId,
    pub results: Vec<ReportItem>,
}

/// What an accepted report did.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ReportOutcome {
    /// Results stored (all of the report).
    pub accepted: usize,
    /// Candidates of the lease still leased (a partial report leaves some).
    pub remaining: usize,
    /// Generations that this report finished: every candidate is now done,
    /// so the coordinator can `advance_generation`.
    pub completed_generations: Vec<(JobId, i64)>,
}

/// What `mark_done` did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct MarkDoneOutcome {
    /// Every candidate of that generation is now done.
    pub generation_complete: bool,
}

/// The figures of one evaluated generation, as given to `advance_generation`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationStats {
    /// Evaluations done so far by the optimiser's count.
    pub evaluations: i64,
    pub hypervolume: Option<f64>,
    /// Share of feasible individuals in the population, in [0, 1].
    pub feasible_share: f64,
    /// The lowest value of each objective over the feasible members of the
    /// population (empty when none is feasible). Kept on the job row, so
    /// that a job view never has to read the optimiser state for it.
    pub best_objectives: Vec<f64>,
    /// The Pareto front after this generation (opaque to the store).
    pub front: Value,
}

/// One row of a job's history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    pub generation: i64,
    pub evaluations: i64,
    pub hypervolume: Option<f64>,
    pub feasible_share: f64,
    pub front: Value,
    pub created_at: i64,
}

/// One row of a job's history without its front (see [`crate::Store::history_summary`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationSummary {
    pub generation: i64,
    pub evaluations: i64,
    pub hypervolume: Option<f64>,
    pub feasible_share: f64,
    /// Points of the front stored for this generation.
    pub front_size: i64,
    pub created_at: i64,
}

/// Whether the job goes on after this advance.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum AdvanceTo {
    /// Store these candidates as generation `expected_generation + 1`; the job
    /// keeps its status (running stays running, paused stays paused).
    Next(Vec<NewCandidate>),
    /// The optimiser is finished: the job becomes completed, the generation
    /// number stays.
    Complete,
}

/// A compare-and-swap request to move a job past a fully evaluated generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Advance {
    /// The `version` read with the job.
    pub expected_version: i64,
    /// The generation whose results the optimiser consumed.
    pub expected_generation: i64,
    /// The optimiser's state after `tell` + `ask` (opaque).
    pub state: String,
    /// Stored as the history row of `expected_generation`.
    pub stats: GenerationStats,
    pub to: AdvanceTo,
}

/// What a successful advance did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AdvanceOutcome {
    /// The job's version now.
    pub version: i64,
    /// The job's generation now.
    pub generation: i64,
    /// New candidates answered at once from the evaluation cache.
    pub cached: u64,
    /// Every candidate of the new generation is already done (all cached):
    /// advance again without waiting for workers.
    pub generation_complete: bool,
}

/// A worker as the dashboard shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorkerInfo {
    pub id: WorkerId,
    /// Who registered it (`None`: registered before workers had owners).
    pub owner: Option<WorkerOwner>,
    pub name: String,
    pub problems: Vec<String>,
    pub threads: i64,
    pub registered_at: i64,
    pub last_seen_at: i64,
    /// Seen within the window given to `list_workers`.
    pub alive: bool,
    /// Results this worker reported and the store accepted.
    pub evaluations: i64,
    /// The version of what its evaluations return (1 for a worker
    /// registered before versions were recorded).
    pub evaluation_version: u32,
}

/// The figures for `/metrics`, read in one go.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Metrics {
    /// Pending candidates of running jobs.
    pub queue_depth: u64,
    /// Candidates currently leased.
    pub leased: u64,
    /// Leases that ran out before being reported or released, ever.
    pub leases_expired_total: u64,
    pub workers_alive: u64,
    /// Results accepted from workers, ever.
    pub evaluations_total: u64,
}

/// A lap to store: what was submitted and checked, and its first state.
#[derive(Clone, Debug, PartialEq)]
pub struct NewLap {
    pub name: String,
    pub spec: Value,
    pub state: Value,
}

/// A lap as stored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LapRecord {
    pub id: LapId,
    pub team_id: TeamId,
    pub name: String,
    pub status: JobStatus,
    pub spec: Value,
    pub state: Value,
    pub result: Option<Value>,
    /// Bumped by every [`crate::Store::update_lap`]: the compare-and-swap token.
    pub version: i64,
    pub failure_reason: Option<String>,
    pub created_at: i64,
    pub updated_at: i64,
}

/// A change of a lap, applied only if it is still at the version read.
#[derive(Clone, Debug, PartialEq)]
pub struct LapUpdate {
    pub status: JobStatus,
    pub state: Value,
    pub result: Option<Value>,
    pub failure_reason: Option<String>,
}

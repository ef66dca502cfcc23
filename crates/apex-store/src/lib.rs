//! Persistence for the Apex coordinator, on SQLite (one file, the default) or
//! PostgreSQL (shared by several coordinators).
//!
//! [`Store`] is one type with async methods; [`Store::connect`] picks the engine
//! from the URL (`sqlite://path`, `sqlite::memory:`, `postgres://…`) and applies
//! the migrations under `migrations/sqlite` or `migrations/postgres` (embedded in
//! the binary, tracked by sqlx in `_sqlx_migrations`). Nothing outside this crate
//! needs to know sqlx, SQL or which engine is behind the store.
//!
//! Time is always passed in (`now`, milliseconds since the Unix epoch) so that
//! tests control it and several coordinators agree on one clock: the caller's.
//! All JSON is stored as text and never looked into by SQL; the optimiser's state
//! is an opaque string.
//!
//! ```no_run
//! # async fn demo() -> apex_store::Result<()> {
//! use apex_store::*;
//! use serde_json::json;
//!
//! let store = Store::connect("sqlite://apex.db").await?;
//! let now = 1_700_000_000_000;
//! let team = store.create_team("vehicle-dynamics", now).await?.id;
//! let spec = TokenSpec { role: Role::Submitter, label: "ci".into(), expires_at: None };
//! let token = store.create_token(team, &spec, now).await?;
//! assert!(store.authenticate(&token.secret, now).await?.is_some());
//!
//! let job = NewJob {
//!     name: "dlc sweep".into(),
//!     problem: "dlc".into(),
//!     problem_spec: json!({"track": "iso-3888"}),
//!     algorithm: json!({"population": 100}),
//!     seed: 7,
//!     budget: json!({"evaluations": 10_000}),
//!     state: "…optimiser state after the first ask…".into(),
//!     budget_evaluations: 10_000,
//!     estimated_cost: 10_000,
//!     evaluation_version: 1,
//! };
//! let first = vec![NewCandidate { id: 0, x: json!([0.1, 0.2]) }];
//! let job = store.create_job(team, &job, &first, now).await?;
//! store.apply_action(team, job.id, JobAction::Start, now).await?;
//!
//! // A worker:
//! let owner = WorkerOwner { team, credential: format!("token:{}", token.id) };
//! let worker = store.register_worker("rack-1", &["dlc".into()], 16, 1, &owner, now).await?;
//! if let Some(lease) = store.lease_batch(worker, 100, 30_000, &["dlc".into()], now).await? {
//!     let results: Vec<ReportItem> = lease.items.iter().map(|c| ReportItem {
//!         job_id: c.job_id,
//!         candidate_id: c.candidate_id,
//!         result: json!({"f": [1.0, 2.0]}),
//!     }).collect();
//!     let outcome = store.report(lease.id, worker, &results, now + 1).await?;
//!     for (job_id, generation) in outcome.completed_generations {
//!         // generation_results → optimiser tell/ask → advance_generation
//! #       let _ = (job_id, generation);
//!     }
//! }
//! # Ok(()) }
//! ```
//!
//! # Schema
//!
//! | table | key | what |
//! |-------|-----|------|
//! | `teams` | id | name (unique), fair-share weight, limits (NULL: default), fleet mark |
//! | `tokens` | id | team, role, **SHA-256 of the secret** (unique), label, revoked, expiry, last use |
//! | `jobs` | id | team, name, problem name, problem spec + its hash, algorithm, seed, budget, status, optimiser state, generation, evaluations, cache hits, hypervolume, **version**, failure reason, timestamps |
//! | `candidates` | (job, candidate id) | generation, decision vector `x`, its cache key, status `pending`/`leased`/`done`, lease id, result |
//! | `leases` | id | worker, state `active`/`completed`/`released`/`expired`, item count, expiry |
//! | `workers` | id | name, problems, threads, last seen, evaluations reported, owning team and credential |
//! | `eval_cache` | (cache key (16 bytes), producing team) | result |
//! | `generations` | (job, generation) | evaluations, hypervolume, feasible share, front: the history |
//! | `counters` | name | `leases_expired` |
//!
//! Ids are UUIDs (hyphenated text on SQLite, `uuid` on PostgreSQL). Partial
//! indexes keep the hot paths small: `candidates_open` holds only candidates not
//! yet done, by (job, generation, status, candidate id): the lease pick walks it
//! in order and the "is the generation complete" test is one probe;
//! `candidates_done` serves a finished generation's results in order,
//! `candidates_leased` finds a lease's candidates (expiry, release), and
//! `leases_active_expiry` holds only active leases by deadline. All candidates
//! not done belong to their job's current generation (an advance needs the
//! generation complete), which the lease pick relies on.
//!
//! # The lease protocol
//!
//! 1. [`Store::lease_batch`] takes up to `n` pending candidates of running jobs
//!    whose problem the worker can simulate (shared fairly between teams by
//!    weight and between a team's jobs, see `fair.rs`; by candidate id within
//!    a job), marks them `leased` under one new lease and returns them with
//!    the lease deadline. A leased candidate is invisible to every other lease.
//! 2. The worker heartbeats with [`Store::extend_lease`], hands back unfinished
//!    work with [`Store::release_lease`], and sends results with [`Store::report`].
//! 3. [`Store::expire_leases`] (called periodically by any coordinator) puts the
//!    candidates of leases past their deadline back to `pending`.
//!
//! **Fencing.** A result is written only by
//! `UPDATE candidates … WHERE job_id = ? AND candidate_id = ? AND lease_id = ? AND status = 'leased'`,
//! after checking, in the same transaction, that the lease belongs to the
//! reporting worker and is still before its deadline. A zombie worker whose
//! lease expired and whose candidates went to someone else matches no row: its
//! report is refused ([`StoreError::LeaseExpired`]) and changes nothing. A done
//! candidate keeps its lease id, so a repeated report is told apart
//! ([`StoreError::AlreadyReported`]) from a report for candidates never leased
//! to the worker ([`StoreError::LeaseNotHeld`]). A report is all or nothing: if
//! one of its results is refused, none is stored. A report may cover a subset of
//! the lease; the rest stays leased until reported, released or expired.
//!
//! Accepted results also fill the evaluation cache, keyed by [`cache_key`]
//! of (hash of the canonical JSON of the problem spec, hash of the canonical
//! JSON of `x`, see [`json_hash`]) and by the team of the reporting worker;
//! the key is computed once, when the candidate is stored. Candidates stored
//! by [`Store::create_job`] and [`Store::advance_generation`] whose key is in
//! the cache *from a worker of the job's own team or of the fleet team* are
//! marked done at once, in the same transaction, so identical decision
//! vectors are not simulated twice — and one team's workers can never answer
//! another team's candidates (`docs/security.md`).
//!
//! # Why advancing a generation is a compare-and-swap
//!
//! With several coordinators on one PostgreSQL, each may see that a
//! generation is complete and run the optimiser's `tell`/`ask`. Only one of them
//! may write the next generation, or a job would get two. So
//! [`Store::advance_generation`] carries the `version` and `generation` the
//! caller read, and in one transaction locks the job row, checks both are
//! unchanged, writes the new state with `version + 1`, the history row and the
//! next generation's candidates. The loser gets [`StoreError::Conflict`] and
//! nothing of its work is written; it reloads the job and finds it already
//! advanced. `version` changes only on advance: pausing or cancelling does not
//! invalidate an optimiser step in flight (an advance keeps a paused job paused
//! and refuses a cancelled one).
//!
//! # The two backends
//!
//! Every operation is written once, in `engine/` (by subject: `teams`,
//! `jobs`, `leases`, `reports`, `workers`, `laps`), generic over a
//! `Dialect`: `sqlite.rs` and `postgres.rs` supply only what the engines do
//! differently (id and batch encoding, how a write transaction begins, and
//! the statements they word their own way), `dialect.rs` says what that
//! is. The pure parts beside them: `checks.rs` (input checked and encoded
//! before any SQL), `stored.rs` (values read back), `handout.rs` (who gets
//! which candidates), `fair.rs` (the fair share between teams).
//!
//! | | SQLite | PostgreSQL |
//! |-|--------|------------|
//! | write transactions | `BEGIN IMMEDIATE` (sqlx `begin_with`) on a pool of **one** writer connection: the write lock is taken first, so a read-then-write transaction never fails to upgrade; `busy_timeout` covers other processes on the same file | `READ COMMITTED`; row locks (`FOR UPDATE`) serialise writers of one row |
//! | reads | a separate read-only pool (WAL lets readers run beside the writer) | the same pool |
//! | lease pick | `UPDATE … WHERE rowid IN (SELECT … LIMIT n) RETURNING …` inside the immediate transaction | `WITH picked AS (SELECT … FOR UPDATE OF c SKIP LOCKED LIMIT n) UPDATE … FROM picked RETURNING …`: concurrent leases skip each other's rows instead of waiting |
//! | a lease's writes | the candidates marked, then the lease rows | both in one statement (a data-modifying CTE), after `BEGIN; SET LOCAL synchronous_commit = off` sent as one query; the worker's row is read unlocked and written only when its sighting is over `LEASE_SIGHTING_MS` old (both engines), so a lease never waits for its worker's report to commit |
//! | lease expiry | one pass in the immediate transaction | `SELECT … FOR UPDATE SKIP LOCKED` on expired leases, so coordinators expiring at once split the work and never count a lease twice |
//! | batches | JSON arrays bound as one parameter and read with `json_each`, in one transaction | arrays bound as one parameter and `UNNEST`ed: one round trip per batch; a batch of reports locks its leases in id order |
//! | durability | WAL, `synchronous = NORMAL`: a killed process loses nothing; a power cut may lose the last transactions | the server's |
//!
//! `sqlite::memory:` gets a single connection shared by reads and writes (an
//! in-memory database lives only as long as its connection).
//!
//! On PostgreSQL the statements whose best plan depends on their parameters
//! (the lease pick, the fenced report update, cache resolution, expiry) are
//! sent unprepared: after a few executions PostgreSQL would otherwise switch
//! them to a generic plan that, not knowing the `LIMIT` or the arrays,
//! hash-joins the whole candidates table (100 ms instead of 2 ms at 10⁵ rows).
//!
//! # Throughput
//!
//! `cargo bench -p apex-store --bench lease_report` leases and reports batches
//! of 100 zero-cost candidates. What a batch costs, beyond round trips: the
//! lease pick walks `candidates_open` in order (no sort), a report is one
//! fenced `UPDATE` over all its results (a JSON array on SQLite, `UNNEST`ed
//! arrays on PostgreSQL), one insert into the cache, and a handful of one-row
//! updates. The cache insert is the one write that lands on random pages
//! (its key is a hash), which is why its key is 16 bytes and its rows hold only
//! the result; on SQLite it is about half of the write cost of a report. The
//! SQLite writer keeps a 32 MiB page cache and checkpoints every 16 MiB of WAL.

mod checks;
mod dialect;
mod engine;
mod error;
mod fair;
mod handout;
mod hash;
mod migrate;
mod postgres;
mod sqlite;
mod stored;
mod types;

#[cfg(test)]
mod tests;

use std::time::Duration;

use serde_json::Value;

pub use error::StoreError;
pub use hash::{cache_key, canonical_json, json_hash, problem_hash, sha256_hex, SECRET_PREFIX};
pub use types::*;

/// Short for `Result<T, StoreError>`.
pub type Result<T, E = StoreError> = std::result::Result<T, E>;

/// Most candidates one lease or one report may carry.
pub const MAX_BATCH: usize = 10_000;

/// Longest lease, and longest extension: one day.
pub const MAX_LEASE_MS: i64 = 24 * 60 * 60 * 1000;

/// A token's last use is kept to this resolution (one minute), so that
/// using a token costs a write at most once a minute.
pub const TOKEN_USE_RESOLUTION_MS: i64 = 60_000;

/// Which engine a [`Store`] runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Engine {
    Sqlite,
    Postgres,
}

/// Connection settings beyond the URL.
#[derive(Clone, Debug)]
pub struct StoreOptions {
    /// PostgreSQL: connections in the pool. SQLite: read connections (there is
    /// always exactly one writer).
    pub max_connections: u32,
    /// How long to wait for a pooled connection.
    pub acquire_timeout: Duration,
    /// SQLite: how long a statement waits for another process's lock.
    pub busy_timeout: Duration,
}

impl Default for StoreOptions {
    fn default() -> Self {
        StoreOptions {
            max_connections: 8,
            acquire_timeout: Duration::from_secs(30),
            busy_timeout: Duration::from_secs(5),
        }
    }
}

/// The store. Cheap to clone (the clones share the connection pools).
#[derive(Clone, Debug)]
pub struct Store {
    backend: Backend,
}

#[derive(Clone, Debug)]
enum Backend {
    Sqlite(engine::Engine<sqlite::SqliteDialect>),
    Postgres(engine::Engine<postgres::PgDialect>),
}

macro_rules! dispatch {
    ($self:ident . $method:ident ( $($arg:expr),* $(,)? )) => {{
        // Every store call is a `store` span (at debug level), inside the
        // span of the request or task that made it, so its log lines carry
        // that request's id.
        use tracing::Instrument as _;
        match &$self.backend {
            Backend::Sqlite(s) => {
                let span = tracing::debug_span!("store", op = %stringify!($method), engine = %"sqlite");
                s.$method($($arg),*).instrument(span).await
            }
            Backend::Postgres(p) => {
                let span = tracing::debug_span!("store", op = %stringify!($method), engine = %"postgres");
                p.$method($($arg),*).instrument(span).await
            }
        }
    }};
}

/// The [`Store`] methods that are one engine call: each is its signature
/// (`-> T` standing for `-> Result<T>`), with `=> method(args)` when the
/// engine method has another name or takes other arguments (else it is the
/// method of the same name, given the arguments as they came).
macro_rules! forward {
    (@call $self:ident, $name:ident($($arg:ident),*)) => {
        dispatch!($self.$name($($arg),*))
    };
    (@call $self:ident, $name:ident($($arg:ident),*) => $method:ident($($call:expr),*)) => {
        dispatch!($self.$method($($call),*))
    };
    ($(
        $(#[$attr:meta])*
        fn $name:ident(&self $(, $arg:ident: $ty:ty)* $(,)?) -> $out:ty
            $(=> $method:ident($($call:expr),* $(,)?))?;
    )*) => {$(
        $(#[$attr])*
        pub async fn $name(&self $(, $arg: $ty)*) -> Result<$out> {
            forward!(@call self, $name($($arg),*) $(=> $method($($call),*))?)
        }
    )*};
}

impl Store {
    /// Opens the database named by `url` and brings its schema up to date.
    ///
    /// `sqlite://path/to/apex.db` (created if missing unless the URL has a
    /// `mode=`), `sqlite::memory:`, `postgres://user@host/db` (also
    /// `postgresql://`; `?options[search_path]=schema` selects a schema).
    pub async fn connect(url: &str) -> Result<Store> {
        Store::connect_with(url, &StoreOptions::default()).await
    }

    /// [`Store::connect`] with explicit pool settings.
    pub async fn connect_with(url: &str, options: &StoreOptions) -> Result<Store> {
        let backend = if url.starts_with("sqlite:") {
            Backend::Sqlite(engine::Engine::<sqlite::SqliteDialect>::connect(url, options).await?)
        } else if url.starts_with("postgres:") || url.starts_with("postgresql:") {
            Backend::Postgres(engine::Engine::<postgres::PgDialect>::connect(url, options).await?)
        } else {
            // Only the scheme: the rest of a URL may hold a password.
            let scheme = url.split(':').next().unwrap_or_default();
            return Err(StoreError::UnsupportedUrl {
                scheme: scheme.chars().take(32).collect(),
            });
        };
        Ok(Store { backend })
    }

    /// The engine behind this store.
    pub fn engine(&self) -> Engine {
        match self.backend {
            Backend::Sqlite(_) => Engine::Sqlite,
            Backend::Postgres(_) => Engine::Postgres,
        }
    }

    /// How many [`Store::lease_many`] calls are worth running at once: one
    /// on SQLite, whose single writer would take them one after another;
    /// more on PostgreSQL, where concurrent lease transactions skip each
    /// other's rows and their round trips to the server overlap.
    pub fn lease_calls_at_once(&self) -> usize {
        match self.backend {
            Backend::Sqlite(_) => <sqlite::SqliteDialect as dialect::Dialect>::LEASE_CALLS_AT_ONCE,
            Backend::Postgres(_) => <postgres::PgDialect as dialect::Dialect>::LEASE_CALLS_AT_ONCE,
        }
    }

    /// Closes the pools, waiting for connections in use to be returned.
    pub async fn close(&self) {
        dispatch!(self.close())
    }

    // ---- laps ------------------------------------------------------------------

    forward! {
        /// A new lap of `team`, queued at version 0.
        fn create_lap(&self, team: TeamId, lap: &NewLap, now: i64) -> LapRecord;

        /// A lap of `team` ([`StoreError::NotFound`] for another team's).
        fn get_lap(&self, team: TeamId, id: LapId) -> LapRecord => load_lap(Some(team), id);

        /// A lap of any team (the coordinator's driver).
        fn load_lap(&self, id: LapId) -> LapRecord => load_lap(None, id);

        /// A team's laps (every team's with `None`), oldest first.
        fn list_laps(&self, team: Option<TeamId>) -> Vec<LapRecord>;

        /// The laps queued or running, oldest first.
        fn laps_to_drive(&self) -> Vec<LapId>;

        /// Writes a lap's status, state, result and failure if it is still at
        /// `expected_version` (then bumps it); `false` if another writer came first.
        fn update_lap(
            &self,
            id: LapId,
            expected_version: i64,
            update: &LapUpdate,
            now: i64,
        ) -> bool;

        /// Moves a lap of `team` to `to` if [`JobStatus::can_become`] allows it
        /// (bumping its version); the same status is no change.
        fn set_lap_status(&self, team: TeamId, id: LapId, to: JobStatus, now: i64) -> LapRecord;
    }

    // ---- teams and tokens -------------------------------------------------

    forward! {
        /// A new team. [`StoreError::Conflict`] if the name is taken.
        fn create_team(&self, name: &str, now: i64) -> Team;

        fn get_team(&self, id: TeamId) -> Team;

        /// Every team, by name.
        fn list_teams(&self) -> Vec<Team>;

        /// A new bearer token. The returned secret is not stored (only its
        /// SHA-256 is) and cannot be recovered: show it once.
        fn create_token(&self, team: TeamId, spec: &TokenSpec, now: i64) -> NewToken;

        /// The team and role of a presented secret; `None` for unknown, revoked
        /// or expired (at `now`) secrets.
        fn authenticate(&self, secret: &str, now: i64) -> Option<TokenInfo>;

        /// Records that the token was used at `now`, to the minute: a token
        /// last marked less than [`TOKEN_USE_RESOLUTION_MS`] ago is left as it
        /// is (one write per token and minute at most).
        fn touch_token(&self, token: TokenId, now: i64) -> ();

        /// Revokes a token of `team` (`None`: of any team); again: no error.
        fn revoke_token(&self, team: Option<TeamId>, token: TokenId, now: i64) -> TokenRecord;

        /// The tokens of `team` (`None`: of every team), oldest first.
        fn list_tokens(&self, team: Option<TeamId>) -> Vec<TokenRecord>;
    }

    // ---- team limits ----------------------------------------------------------

    forward! {
        /// A team with its weight, limits (defaults where none is set) and usage.
        fn team_record(&self, team: TeamId) -> TeamRecord;
    }

    /// Changes a team's weight and limits (`None` fields stay); answers the
    /// team as it is now.
    pub async fn set_team_limits(&self, team: TeamId, update: &LimitsUpdate) -> Result<TeamRecord> {
        checks::limits_update(update)?;
        dispatch!(self.set_team_limits(team, update))
    }

    forward! {
        /// Marks `team` as the fleet's (the admin team): results its workers
        /// report serve every team's jobs from the evaluation cache. One team
        /// holds the mark at a time.
        fn set_fleet_team(&self, team: TeamId) -> ();
    }

    // ---- jobs ---------------------------------------------------------------

    /// Stores a job (status queued, generation 0) together with its first
    /// generation's candidates, in one transaction: either all of it is written
    /// or nothing. Candidates found in the evaluation cache (from a result of
    /// the team's own workers or the fleet's) are done at once. The team's
    /// limits are checked in the same transaction: over one,
    /// [`StoreError::LimitExceeded`] and nothing is written.
    pub async fn create_job(
        &self,
        team: TeamId,
        job: &NewJob,
        candidates: &[NewCandidate],
        now: i64,
    ) -> Result<Job> {
        Ok(dispatch!(self.create_job(team, job, candidates, None, now))?.0)
    }

    forward! {
        /// [`Store::create_job`] for a job that starts at once (status running):
        /// its first generation is leased to the `handout`'s waiting workers as
        /// it is written. Answers the job and one lease (or `None`) per ask.
        fn create_started_job(
            &self,
            team: TeamId,
            job: &NewJob,
            candidates: &[NewCandidate],
            handout: Handout<'_>,
            now: i64,
        ) -> (Job, Vec<Option<Lease>>) => create_job(team, job, candidates, Some(handout), now);

        /// One of the team's jobs; another team's job is [`StoreError::NotFound`].
        /// (Without its optimiser state: `state` is `None`.)
        fn get_job(&self, team: TeamId, id: JobId) -> Job => get_job(Some(team), id, false);

        /// Any team's job (without its optimiser state): for the coordinator's
        /// own use, not for user requests.
        fn load_job(&self, id: JobId) -> Job => get_job(None, id, false);

        /// [`Store::load_job`] with the optimiser state (megabytes for a large
        /// population): for the driver's advance.
        fn load_job_with_state(&self, id: JobId) -> Job => get_job(None, id, true);

        /// The team's jobs with one of `statuses` (all if empty), newest first.
        fn list_jobs(&self, team: TeamId, statuses: &[JobStatus]) -> Vec<JobSummary>
            => list_jobs(Some(team), statuses);

        /// Every team's jobs with one of `statuses` (all if empty), newest first.
        fn list_all_jobs(&self, statuses: &[JobStatus]) -> Vec<JobSummary>
            => list_jobs(None, statuses);

        /// Moves one of the team's jobs to `to` if its status is one of `from`;
        /// returns the status it had. Every pair in `from × {to}` must be legal
        /// ([`JobStatus::can_become`]); otherwise, or when the job is in none of
        /// `from`, [`StoreError::InvalidTransition`].
        fn set_status(
            &self,
            team: TeamId,
            id: JobId,
            from: &[JobStatus],
            to: JobStatus,
            now: i64,
        ) -> JobStatus => change_status(Some(team), id, from, to, None, now);
    }

    /// [`Store::set_status`] for a user action (start, pause, resume, cancel).
    pub async fn apply_action(
        &self,
        team: TeamId,
        id: JobId,
        action: JobAction,
        now: i64,
    ) -> Result<JobStatus> {
        self.set_status(team, id, action.from_states(), action.target(), now)
            .await
    }

    forward! {
        /// Deletes one of the team's finished (completed, cancelled or failed)
        /// jobs with its candidates and history: what frees its share of the
        /// team's stored evaluations. A job not finished is
        /// [`StoreError::InvalidTransition`]-like [`StoreError::Conflict`].
        fn delete_job(&self, team: TeamId, id: JobId) -> ();
    }

    /// Marks a non-terminal job failed with a reason (the coordinator's call,
    /// e.g. when the optimiser refuses its state).
    pub async fn fail_job(&self, id: JobId, reason: &str, now: i64) -> Result<JobStatus> {
        use JobStatus::*;
        dispatch!(self.change_status(
            None,
            id,
            &[Queued, Running, Paused],
            Failed,
            Some(reason),
            now
        ))
    }

    // ---- candidates and generations ----------------------------------------

    forward! {
        /// The results of a generation, by candidate id, once every candidate of it
        /// is done; `None` while some are not (or the generation has none).
        fn generation_results(&self, job: JobId, generation: i64) -> Option<Vec<(u64, Value)>>;

        /// Running jobs whose current generation is fully evaluated, oldest first:
        /// what the coordinator should advance (also after a restart).
        fn jobs_ready_to_advance(&self) -> Vec<JobId>;

        /// Stores a result the coordinator found itself for a pending candidate.
        /// [`StoreError::Conflict`] if the candidate is leased or done.
        fn mark_done(
            &self,
            job: JobId,
            candidate: u64,
            result: &Value,
            now: i64,
        ) -> MarkDoneOutcome;
    }

    /// Moves a job past a fully evaluated generation, exactly once: a
    /// compare-and-swap on (`version`, `generation`) that writes the new state,
    /// the history row of `expected_generation` and, for [`AdvanceTo::Next`],
    /// the next generation's candidates (cached ones done at once), all in one
    /// transaction. A stale version or generation is [`StoreError::Conflict`];
    /// unfinished candidates are [`StoreError::GenerationIncomplete`]; a job not
    /// running or paused is [`StoreError::InvalidTransition`].
    pub async fn advance_generation(
        &self,
        job: JobId,
        advance: &Advance,
        now: i64,
    ) -> Result<AdvanceOutcome> {
        Ok(self
            .advance_generation_with(job, advance, Handout::NONE, now)
            .await?
            .0)
    }

    /// [`Store::advance_generation`] that leases the new generation's
    /// candidates to the `handout`'s waiting workers as it writes them (see
    /// [`Handout`]): in candidate order, each ask up to its `max_n`, cached
    /// candidates excepted. Answers one lease (or `None`) per ask; nothing is
    /// handed out when the job completes.
    pub async fn advance_generation_with(
        &self,
        job: JobId,
        advance: &Advance,
        handout: Handout<'_>,
        now: i64,
    ) -> Result<(AdvanceOutcome, Vec<Option<Lease>>)> {
        let encoded = checks::advance(advance)?;
        dispatch!(self.advance_generation(job, &encoded, handout, now))
    }

    forward! {
        /// One candidate of a job (any generation: candidates are kept for the
        /// job's life); `None` when the job has no such candidate. Not team
        /// scoped: the caller has already found the job in its team.
        fn candidate(&self, job: JobId, candidate_id: u64) -> Option<CandidateRecord>;

        /// The job's history, oldest generation first.
        fn history(&self, team: TeamId, job: JobId) -> Vec<GenerationRecord>;

        /// The job's history without the fronts, oldest generation first: what
        /// a convergence chart needs, at a small fraction of the reading.
        fn history_summary(&self, team: TeamId, job: JobId) -> Vec<GenerationSummary>;

        /// The latest history row, front included; `None` before the first advance.
        fn latest_generation(&self, team: TeamId, job: JobId) -> Option<GenerationRecord>;

        /// The front of the latest history row; `None` before the first advance.
        fn front(&self, team: TeamId, job: JobId) -> Option<Value>;
    }

    // ---- leases and reports -------------------------------------------------

    /// Leases up to `max_n` pending candidates of running jobs whose problem is
    /// in `problems` to the worker, until `now + lease_ms`. `None` when there is
    /// nothing to do. Also counts as a heartbeat of the worker.
    pub async fn lease_batch(
        &self,
        worker: WorkerId,
        max_n: usize,
        lease_ms: i64,
        problems: &[String],
        now: i64,
    ) -> Result<Option<Lease>> {
        self.lease_batch_for(worker, None, max_n, lease_ms, problems, now)
            .await
    }

    /// [`Store::lease_batch`] limited to the jobs of one team (`Some`), or
    /// of every team (`None`): a team's own workers serve only its jobs.
    pub async fn lease_batch_for(
        &self,
        worker: WorkerId,
        team: Option<TeamId>,
        max_n: usize,
        lease_ms: i64,
        problems: &[String],
        now: i64,
    ) -> Result<Option<Lease>> {
        let ask = LeaseAsk {
            worker,
            team,
            max_n,
            problems: problems.to_vec(),
        };
        dispatch!(self.lease_batch(ask, lease_ms, now))
    }

    forward! {
        /// Serves many workers' asks at once: one transaction, a few statements,
        /// one commit — a herd of long-polling workers woken by a new generation
        /// costs about what one lease does. Asks are served in order; each answer
        /// is what [`Store::lease_batch_for`] would have given it at that point
        /// (`Err(NotFound)` for an unknown worker). An invalid ask fails the call.
        fn lease_many(
            &self,
            asks: &[LeaseAsk],
            lease_ms: i64,
            now: i64,
        ) -> Vec<Result<Option<Lease>>>;
    }

    /// Moves the lease's deadline to `now + lease_ms` (never earlier than it
    /// was); returns the deadline.
    pub async fn extend_lease(
        &self,
        lease: LeaseId,
        worker: WorkerId,
        lease_ms: i64,
        now: i64,
    ) -> Result<i64> {
        checks::lease_ms_in_range(lease_ms)?;
        let until = now.saturating_add(lease_ms);
        dispatch!(self.extend_lease((lease, worker), until, now))
    }

    forward! {
        /// Hands the lease's unreported candidates back (pending); returns how
        /// many. Releasing a lease that is no longer active returns 0.
        fn release_lease(&self, lease: LeaseId, worker: WorkerId, now: i64) -> u64;

        /// Puts the candidates of every active lease whose deadline is `<= now`
        /// back to pending; returns how many leases expired.
        fn expire_leases(&self, now: i64) -> u64;
    }

    /// Stores a worker's results under its lease, exactly once (see the crate
    /// docs on fencing). Refusals change nothing: [`StoreError::LeaseNotHeld`],
    /// [`StoreError::LeaseExpired`], [`StoreError::AlreadyReported`].
    pub async fn report(
        &self,
        lease: LeaseId,
        worker: WorkerId,
        results: &[ReportItem],
        now: i64,
    ) -> Result<ReportOutcome> {
        let encoded = checks::report(results)?;
        dispatch!(self.report((lease, worker, &encoded), now))
    }

    forward! {
        /// Many reports at once, each answered as [`Store::report`] would have
        /// answered it at that point, in order. They share one transaction on
        /// both engines: decided one by one against one read of their leases and
        /// candidates (a refused report writes nothing), the accepted ones
        /// written with one statement per table. On PostgreSQL the leases are
        /// locked first, in id order, and the job rows last.
        fn report_many(&self, reports: &[ReportAsk], now: i64) -> Vec<Result<ReportOutcome>>;

        /// Deletes finished (not active) leases created before `before`; returns
        /// how many. A report under a purged lease is then `LeaseNotHeld`.
        fn purge_leases(&self, before: i64) -> u64;
    }

    // ---- evaluation cache ---------------------------------------------------

    forward! {
        /// A cached result for (problem hash, x hash) (see [`json_hash`]) that
        /// may serve a job of `team`: produced by a worker of that team or of
        /// the fleet team ([`Store::set_fleet_team`]).
        fn cached_result(&self, team: TeamId, problem_hash: &str, x_hash: &str) -> Option<Value>;
    }

    // ---- workers ------------------------------------------------------------

    /// A new worker, bound to the credential that registers it: one under
    /// a fresh random id.
    pub async fn register_worker(
        &self,
        name: &str,
        problems: &[String],
        threads: u32,
        evaluation_version: u32,
        owner: &WorkerOwner,
        now: i64,
    ) -> Result<WorkerId> {
        self.register_worker_as(
            WorkerId::new_random(),
            name,
            problems,
            threads,
            evaluation_version,
            owner,
            now,
        )
        .await
    }

    /// Registers a worker under an id it chose (kept across its restarts):
    /// a new row, or a new session of the caller's own worker of that id
    /// (name, problems, threads, registration time; its counts start
    /// again). [`StoreError::Conflict`] if another credential registered it.
    #[allow(clippy::too_many_arguments)]
    pub async fn register_worker_as(
        &self,
        worker: WorkerId,
        name: &str,
        problems: &[String],
        threads: u32,
        evaluation_version: u32,
        owner: &WorkerOwner,
        now: i64,
    ) -> Result<WorkerId> {
        let registration = checks::Registration {
            worker,
            name,
            problems,
            threads,
            evaluation_version,
            owner,
        };
        dispatch!(self.register_worker(&registration, now))
    }

    forward! {
        /// Removes a cleanly stopped worker of `owner` (and its finished
        /// leases). [`StoreError::NotFound`] for an unknown or another
        /// credential's worker, [`StoreError::Conflict`] while it holds a lease.
        fn deregister_worker(&self, worker: WorkerId, owner: &WorkerOwner, now: i64) -> ();

        /// One worker (alive when seen within `alive_window_ms` before `now`).
        fn worker(&self, worker: WorkerId, now: i64, alive_window_ms: i64) -> Option<WorkerInfo>;

        /// Records that the worker is alive.
        fn heartbeat(&self, worker: WorkerId, now: i64) -> ();

        /// Every worker, most recently seen first; alive when seen within
        /// `alive_window_ms` before `now`.
        fn list_workers(&self, now: i64, alive_window_ms: i64) -> Vec<WorkerInfo>;
    }

    // ---- metrics ------------------------------------------------------------

    /// Pending candidates of running jobs.
    pub async fn queue_depth(&self) -> Result<u64> {
        Ok(self.metrics(0, 0).await?.queue_depth)
    }

    /// Leases that expired, ever.
    pub async fn leases_expired_total(&self) -> Result<u64> {
        Ok(self.metrics(0, 0).await?.leases_expired_total)
    }

    /// Workers seen within `alive_window_ms` before `now`.
    pub async fn workers_alive(&self, now: i64, alive_window_ms: i64) -> Result<u64> {
        Ok(self.metrics(now, alive_window_ms).await?.workers_alive)
    }

    /// Results accepted from workers, ever.
    pub async fn evaluations_total(&self) -> Result<u64> {
        Ok(self.metrics(0, 0).await?.evaluations_total)
    }

    forward! {
        /// All the figures in one read.
        fn metrics(&self, now: i64, alive_window_ms: i64) -> Metrics;
    }

    /// How many jobs of every team are in each status (every status listed,
    /// in [`JobStatus::ALL`] order, 0 included).
    pub async fn jobs_by_status(&self) -> Result<Vec<(JobStatus, u64)>> {
        let counts: Vec<(String, i64)> = dispatch!(self.jobs_by_status())?;
        let mut out: Vec<(JobStatus, u64)> = JobStatus::ALL.iter().map(|s| (*s, 0)).collect();
        for (status, n) in counts {
            let status: JobStatus = status.parse()?;
            if let Some(slot) = out.iter_mut().find(|(s, _)| *s == status) {
                slot.1 = stored::stored_u64(n)?;
            }
        }
        Ok(out)
    }

    // ---- coordinator roles ----------------------------------------------------

    forward! {
        /// Claims or renews `role` for `holder` until `now + ttl_ms`: `true`
        /// when `holder` has it now (it held it already, or the previous
        /// holder's claim ran out), `false` while another holder's claim runs.
        /// One coordinator of a fleet holds a role at a time; see
        /// `migrations/*/00*_coordinator_roles.sql`.
        fn claim_role(&self, role: &str, holder: &str, ttl_ms: i64, now: i64) -> bool;
    }
}

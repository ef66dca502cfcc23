//! SQLite: one writer connection taking `BEGIN IMMEDIATE` transactions, a
//! read-only pool beside it (WAL), batches as one JSON array read with
//! `json_each`, ids as hyphenated text, index hints where SQLite's planner
//! would pick the wrong index.

use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteArguments, SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions,
    SqliteQueryResult, SqliteSynchronous,
};
use sqlx::{Arguments as _, Pool, Sqlite, Transaction};
use uuid::Uuid;

use crate::dialect::{batch_json, encode_error, Column, Dialect, TxKind};
use crate::engine::Engine;
use crate::{migrate, Result, StoreError, StoreOptions};

/// How many result rows the connection's thread may queue before it waits
/// for the reader. sqlx's default is 50, so past the 50th row a query of a
/// row per candidate (a report's check of its candidates, an advance's read
/// of the generation's results) handed its rows over one at a time, each a
/// wake-up of both threads. With room for a whole generation the thread
/// runs the query to its end and the reader takes the rows as they come
/// (`docs/service-performance.md`, "Rows handed over one at a time").
const ROW_CHANNEL_ROWS: usize = 4096;

/// The SQLite dialect.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SqliteDialect;

impl Dialect for SqliteDialect {
    type DB = Sqlite;
    /// Ids are hyphenated text (the schema's `TEXT` keys).
    type Id = String;

    fn id(id: Uuid) -> String {
        id.to_string()
    }

    fn uuid(column: &str, stored: String) -> Result<Uuid> {
        Uuid::parse_str(&stored)
            .map_err(|_| StoreError::Corrupt(format!("column {column} holds no UUID: {stored:?}")))
    }

    const NAME: &'static str = "sqlite";
    // Every write, one statement too, goes through `begin`: it queues for
    // the write lock instead of failing to upgrade a read.
    const AUTOCOMMIT_ONE_STATEMENT: bool = false;
    const PREPARE_PARAMETER_SENSITIVE: bool = true;
    // One writer: a second lease transaction would only queue for it.
    const LEASE_CALLS_AT_ONCE: usize = 1;
    // The write transaction holds the database's one write lock already.
    const FOR_UPDATE: &'static str = "";

    fn batch<'q>(args: &mut SqliteArguments<'q>, columns: Vec<Column<'q>>) -> Result<()> {
        args.add(batch_json(&columns)).map_err(encode_error)
    }

    fn rows_affected(done: &SqliteQueryResult) -> u64 {
        done.rows_affected()
    }

    /// Every write takes the write lock first, so a read-then-write
    /// transaction never fails to upgrade; `busy_timeout` covers other
    /// processes on the same file.
    async fn begin(pool: &Pool<Sqlite>, _kind: TxKind) -> Result<Transaction<'static, Sqlite>> {
        Ok(pool.begin_with("BEGIN IMMEDIATE").await?)
    }

    const STATUS_FILTER: &'static str =
        "($2 = '[]' OR status IN (SELECT value FROM json_each($2)))";
    const DELETE_CANDIDATE_SLICE: &'static str = "DELETE FROM candidates WHERE rowid IN \
         (SELECT rowid FROM candidates WHERE job_id = $1 LIMIT $2)";

    const GENERATION_OPEN: &'static str =
        "SELECT EXISTS (SELECT 1 FROM candidates INDEXED BY candidates_open \
         WHERE job_id = $1 AND generation = $2 AND status <> 'done')";
    const GENERATION_RESULTS: &'static str =
        "SELECT candidate_id, result FROM candidates INDEXED BY candidates_done \
         WHERE job_id = $1 AND generation = $2 AND status = 'done' ORDER BY candidate_id";
    const CACHE_HITS: &'static str = "SELECT cache_key, result FROM eval_cache \
         WHERE cache_key IN (SELECT unhex(value) FROM json_each($1)) \
           AND (team_id = $2 OR team_id IN (SELECT id FROM teams WHERE fleet = 1)) \
         ORDER BY team_id = $2";
    const INSERT_CANDIDATES: &'static str =
        "INSERT INTO candidates (job_id, candidate_id, generation, x, cache_key, status, \
                                 lease_id, result, done_at) \
         SELECT $1, value ->> 0, $2, value ->> 1, unhex(value ->> 2), value ->> 3, \
                value ->> 4, value ->> 5, CASE WHEN value ->> 3 = 'done' THEN $3 END \
         FROM json_each($4)";

    const SEE_WORKERS: &'static str = "UPDATE workers SET last_seen_at = \
         CASE WHEN last_seen_at < $1 - $3 THEN $1 ELSE last_seen_at END \
         WHERE id IN (SELECT value FROM json_each($2)) RETURNING id";
    const SEE_WORKER: &'static str =
        "UPDATE workers SET last_seen_at = max(last_seen_at, $1) WHERE id = $2";
    const ELIGIBLE_JOBS: &'static str = "SELECT j.id, j.generation, j.team_id, t.weight, \
         j.problem, j.problem_spec \
         FROM jobs j JOIN teams t ON t.id = j.team_id \
         WHERE j.status = 'running' AND j.problem IN (SELECT value FROM json_each($1)) \
           AND ($2 IS NULL OR j.team_id = $2) \
         ORDER BY j.updated_at, j.created_at, j.id";
    const IN_FLIGHT: &'static str = "SELECT v.value ->> 0, \
         (SELECT count(*) FROM candidates INDEXED BY candidates_open \
          WHERE job_id = v.value ->> 0 AND generation = v.value ->> 1 \
            AND status = 'leased' AND status <> 'done') \
         FROM json_each($1) AS v";
    const PICK: &'static str = "SELECT candidate_id, x FROM candidates INDEXED BY candidates_open \
         WHERE job_id = $1 AND generation = $2 AND status = 'pending' AND status <> 'done' \
         ORDER BY candidate_id LIMIT $3";
    const MARK_LEASED: &'static str =
        "UPDATE candidates SET status = 'leased', lease_id = v.lease_id \
         FROM (SELECT value ->> 0 AS job_id, value ->> 1 AS candidate_id, \
                      value ->> 2 AS lease_id FROM json_each($1)) AS v \
         WHERE candidates.job_id = v.job_id AND candidates.candidate_id = v.candidate_id \
           AND +candidates.status = 'pending'";
    const INSERT_LEASES: &'static str =
        "INSERT INTO leases (id, worker_id, state, items, created_at, expires_at) \
         SELECT value ->> 0, value ->> 1, 'active', value ->> 2, $2, $3 FROM json_each($1)";
    const MARK_LEASED_WRITING_LEASES: Option<&'static str> = None;
    const PICK_LEASING: Option<&'static str> = None;
    const LEASE_ROW: &'static str = "SELECT worker_id, state, expires_at FROM leases WHERE id = $1";
    const EXTEND_LEASE: &'static str =
        "UPDATE leases SET expires_at = max(expires_at, $1) WHERE id = $2 RETURNING expires_at";
    const EXPIRE_LEASES: &'static str = "UPDATE leases SET state = 'expired' \
         WHERE state = 'active' AND expires_at <= $1 RETURNING id";
    const RETURN_CANDIDATES: &'static str =
        "UPDATE candidates SET status = 'pending', lease_id = NULL \
         WHERE status = 'leased' AND lease_id IN (SELECT value FROM json_each($1))";

    const REPORT_LEASES: &'static str =
        "SELECT l.id, l.worker_id, w.team_id, l.state, l.expires_at \
         FROM leases l JOIN workers w ON w.id = l.worker_id \
         WHERE l.id IN (SELECT value FROM json_each($1))";
    const REPORTED_CANDIDATES: &'static str =
        "SELECT c.job_id, c.candidate_id, c.status, c.lease_id, c.generation, c.cache_key \
         FROM (SELECT value ->> 0 AS job_id, value ->> 1 AS candidate_id \
               FROM json_each($1)) AS v \
         JOIN candidates c ON c.job_id = v.job_id AND c.candidate_id = v.candidate_id";
    // (The `+` keeps SQLite from driving the update from the lease index: it
    // looks each item up by key.)
    const MARK_REPORTED: &'static str =
        "UPDATE candidates SET status = 'done', result = v.result, done_at = $1 \
         FROM (SELECT value ->> 0 AS job_id, value ->> 1 AS candidate_id, \
                      value ->> 2 AS result, value ->> 3 AS lease_id FROM json_each($2)) AS v \
         WHERE candidates.job_id = v.job_id AND candidates.candidate_id = v.candidate_id \
           AND +candidates.lease_id = v.lease_id AND +candidates.status = 'leased'";
    const INSERT_CACHE: &'static str =
        "INSERT INTO eval_cache (cache_key, team_id, result, created_at) \
         SELECT unhex(value ->> 0), value ->> 1, value ->> 2, $2 FROM json_each($1) \
         WHERE true ON CONFLICT DO NOTHING";
    const COUNT_WORKERS: &'static str = "UPDATE workers SET evaluations = evaluations + v.n, \
         last_seen_at = max(last_seen_at, $1) \
         FROM (SELECT value ->> 0 AS id, value ->> 1 AS n FROM json_each($2)) AS v \
         WHERE workers.id = v.id";
    const LEASES_LEFT: &'static str = "SELECT lease_id, count(*) FROM candidates \
         WHERE lease_id IN (SELECT value FROM json_each($1)) AND status = 'leased' \
         GROUP BY lease_id";
    const COMPLETE_LEASES: &'static str =
        "UPDATE leases SET state = 'completed' WHERE id IN (SELECT value FROM json_each($1))";
    const MARK_REPORTED_CACHING_COUNTING: Option<&'static str> = None;
    const LEASES_LEFT_COMPLETING: Option<&'static str> = None;
}

/// A schema up to a release newer is fine (expand/contract, see migrate.rs).
async fn check_migrations(pool: &SqlitePool) -> Result<()> {
    let exists: i64 = sqlx::query_scalar(
        "SELECT count(*) FROM sqlite_master WHERE type = 'table' AND name = '_sqlx_migrations'",
    )
    .fetch_one(pool)
    .await?;
    if exists > 0 {
        let applied: Vec<i64> =
            sqlx::query_scalar("SELECT version FROM _sqlx_migrations ORDER BY version")
                .fetch_all(pool)
                .await?;
        migrate::check_applied(migrate::SQLITE, &applied)?;
    }
    Ok(())
}

/// A pool of at most `connections` connections to one SQLite file. A pooled
/// connection is not pinged before it is handed out (sqlx's default): it is
/// a file handle served by a thread of this process, not a socket that a
/// server or a network can close, and the ping cost a round trip to that
/// thread before every read and every transaction.
fn pool_options(connections: u32, options: &StoreOptions) -> SqlitePoolOptions {
    SqlitePoolOptions::new()
        .max_connections(connections)
        .acquire_timeout(options.acquire_timeout)
        .test_before_acquire(false)
}

/// WAL pages (4 KiB each) after which the writer checkpoints on its own:
/// a backstop, 64 MiB, for when the background checkpoints fall behind.
const WRITER_BACKSTOP_PAGES: &str = "16000";

/// How often the background checkpoint runs.
const CHECKPOINT_EVERY: Duration = Duration::from_secs(1);

/// Copies the WAL back into the database file every [`CHECKPOINT_EVERY`]
/// on a connection of its own (`PRAGMA wal_checkpoint(PASSIVE)`: it waits
/// for no reader and no writer), until the writer's pool is closed or
/// dropped. The task holds only the pool's close event, so it keeps no
/// writer alive.
///
/// Left to the writer (`wal_autocheckpoint`), the checkpoint ran inside
/// the commit that crossed the threshold: about every 17 generations of the
/// paper's corner a report or an advance took 20–25 ms instead of 1–2 ms,
/// in the barrier between two generations. Here it runs beside the writer,
/// which keeps appending; once a checkpoint has copied everything and no
/// reader still uses the old frames, the writer's next transaction starts
/// the WAL over, so it stays about a second of writes long.
fn checkpoint_in_background(writer: &SqlitePool, checkpointer: SqlitePool) {
    let mut writer_closed = writer.close_event();
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(CHECKPOINT_EVERY);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        tick.tick().await;
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = &mut writer_closed => break,
            }
            if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(PASSIVE)")
                .execute(&checkpointer)
                .await
            {
                tracing::warn!(error = %e, "checkpointing the SQLite WAL in the background");
            }
        }
        checkpointer.close().await;
    });
}

impl Engine<SqliteDialect> {
    pub(crate) async fn connect(
        url: &str,
        options: &StoreOptions,
    ) -> Result<Engine<SqliteDialect>> {
        let mut base = SqliteConnectOptions::from_str(url)?
            .foreign_keys(true)
            .busy_timeout(options.busy_timeout)
            .synchronous(SqliteSynchronous::Normal)
            .row_buffer_size(ROW_CHANNEL_ROWS);
        if !url.contains("mode=") {
            base = base.create_if_missing(true);
        }
        let in_memory = url.contains(":memory:") || url.contains("mode=memory");
        let migrator = migrate::migrator(migrate::SQLITE).await?;
        if in_memory {
            // An in-memory database dies with its last connection: keep exactly one.
            let pool = pool_options(1, options)
                .min_connections(1)
                .idle_timeout(None)
                .max_lifetime(None)
                .connect_with(base)
                .await?;
            check_migrations(&pool).await?;
            migrator.run(&pool).await?;
            return Ok(Engine {
                writer: pool.clone(),
                reader: pool,
            });
        }
        let writer = pool_options(1, options)
            .connect_with(
                base.clone()
                    .journal_mode(SqliteJournalMode::Wal)
                    // 32 MiB of page cache for the writer: the cache and index
                    // pages it touches at random stay in memory.
                    .pragma("cache_size", "-32768")
                    // Temporary tables and indices (sorts, `json_each`)
                    // stay in memory.
                    .pragma("temp_store", "memory")
                    // The WAL is checkpointed in the background (see
                    // `checkpoint_in_background`); the writer checkpoints
                    // itself only if that falls behind by 64 MiB.
                    .pragma("wal_autocheckpoint", WRITER_BACKSTOP_PAGES),
            )
            .await?;
        check_migrations(&writer).await?;
        migrator.run(&writer).await?;
        let checkpointer = pool_options(1, options)
            .connect_with(base.clone().create_if_missing(false))
            .await?;
        checkpoint_in_background(&writer, checkpointer);
        // WAL is a property of the file now; readers must not try to set it.
        let reader = pool_options(options.max_connections.max(1), options)
            .connect_with(base.read_only(true).create_if_missing(false))
            .await?;
        Ok(Engine { writer, reader })
    }

    /// Closes the readers, then folds the WAL back into the database file
    /// (`wal_checkpoint(TRUNCATE)`: the `-wal` file is left empty) and
    /// closes the writer, so a stopped coordinator leaves one whole file.
    pub(crate) async fn close(&self) {
        self.reader.close().await;
        if !self.writer.is_closed() {
            if let Err(e) = sqlx::query("PRAGMA wal_checkpoint(TRUNCATE)")
                .execute(&self.writer)
                .await
            {
                tracing::warn!(error = %e, "checkpointing the SQLite WAL on close");
            }
        }
        self.writer.close().await;
    }

    #[cfg(test)]
    pub(crate) fn reader(&self) -> &SqlitePool {
        &self.reader
    }
}

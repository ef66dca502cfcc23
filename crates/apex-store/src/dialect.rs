//! What the two engines do differently, and nothing else.
//!
//! The store's algorithms are written once, in the modules under
//! `engine/`, generic over a [`Dialect`]. A dialect supplies the sqlx
//! database, how an id is stored (hyphenated text on SQLite, `uuid` on
//! PostgreSQL), how a batch of rows travels as parameters (one JSON array
//! read with `json_each` on SQLite, one array per column `UNNEST`ed on
//! PostgreSQL), how a write transaction begins (`BEGIN IMMEDIATE` on
//! SQLite's single writer; READ COMMITTED with row locks on PostgreSQL)
//! and the statements whose text differs (locking clauses, index hints,
//! batch readers). Statements that read the same on both engines are
//! written where they are used; `$1`-style placeholders work on both.

use std::fmt::Write as _;
use std::future::Future;

use sqlx::{Database, Decode, Encode, Pool, Transaction, Type};
use uuid::Uuid;

use crate::{Result, StoreError};

/// Why a transaction is opened: PostgreSQL relaxes durability for lease
/// bookkeeping (see `postgres.rs`); SQLite treats both alike.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TxKind {
    /// Jobs, reports, advances: fully durable.
    Write,
    /// Leases taken, extended, released or expired: losing one on a crash
    /// only makes its candidates pending again.
    Lease,
}

/// One column of a batch bound as parameters, row `i` of every column
/// together making row `i` of the batch.
pub(crate) enum Column<'a> {
    Ids(Vec<Uuid>),
    OptIds(Vec<Option<Uuid>>),
    Ints(Vec<i64>),
    Texts(Vec<&'a str>),
    OptTexts(Vec<Option<&'a str>>),
    Bytes(Vec<&'a [u8]>),
}

impl Column<'_> {
    /// About how many bytes row `row` takes as JSON (exact for ids, texts
    /// without escapes and bytes), so that a batch's text is allocated once.
    fn json_width(&self, row: usize) -> usize {
        match self {
            Column::Ids(_) | Column::OptIds(_) => 38,
            Column::Ints(_) => 20,
            Column::Texts(v) => v[row].len() + 2,
            Column::OptTexts(v) => v[row].map_or(4, |t| t.len() + 2),
            Column::Bytes(v) => 2 * v[row].len() + 2,
        }
    }

    fn len(&self) -> usize {
        match self {
            Column::Ids(v) => v.len(),
            Column::OptIds(v) => v.len(),
            Column::Ints(v) => v.len(),
            Column::Texts(v) => v.len(),
            Column::OptTexts(v) => v.len(),
            Column::Bytes(v) => v.len(),
        }
    }

    /// Row `row` of this column as a JSON value: ids and texts as strings,
    /// bytes as a hex string (SQL `unhex`es them), `None` as `null`.
    fn write_json(&self, row: usize, out: &mut String) {
        match self {
            Column::Ids(v) => json_id(Some(v[row]), out),
            Column::OptIds(v) => json_id(v[row], out),
            Column::Ints(v) => {
                let _ = write!(out, "{}", v[row]);
            }
            Column::Texts(v) => json_text(Some(v[row]), out),
            Column::OptTexts(v) => json_text(v[row], out),
            Column::Bytes(v) => {
                out.push('"');
                out.push_str(&crate::hash::hex(v[row]));
                out.push('"');
            }
        }
    }
}

fn json_id(id: Option<Uuid>, out: &mut String) {
    match id {
        Some(id) => {
            let _ = write!(out, "\"{id}\"");
        }
        None => out.push_str("null"),
    }
}

fn json_text(text: Option<&str>, out: &mut String) {
    let Some(text) = text else {
        out.push_str("null");
        return;
    };
    out.reserve(text.len() + 2);
    out.push('"');
    // Runs that need no escape (all of a decision vector's or a result's
    // text) are copied whole; only `"`, `\` and control characters are
    // written one by one. All three are ASCII, so a run ends on a char
    // boundary.
    let mut run = 0;
    for (i, b) in text.bytes().enumerate() {
        if b == b'"' || b == b'\\' || b < 0x20 {
            out.push_str(&text[run..i]);
            match b {
                b'"' => out.push_str("\\\""),
                b'\\' => out.push_str("\\\\"),
                _ => {
                    let _ = write!(out, "\\u{:04x}", b);
                }
            }
            run = i + 1;
        }
    }
    out.push_str(&text[run..]);
    out.push('"');
}

/// A batch as one JSON text, what SQLite's `json_each` reads: a flat array
/// for one column (`value`), else an array of row arrays (`value ->> i`).
pub(crate) fn batch_json(columns: &[Column<'_>]) -> String {
    let rows = columns.first().map_or(0, Column::len);
    let tuple = columns.len() > 1;
    let width: usize = (0..rows)
        .map(|row| 3 + columns.iter().map(|c| c.json_width(row) + 1).sum::<usize>())
        .sum();
    let mut out = String::with_capacity(2 + width);
    out.push('[');
    for row in 0..rows {
        if row > 0 {
            out.push(',');
        }
        if tuple {
            out.push('[');
        }
        for (i, column) in columns.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            column.write_json(row, &mut out);
        }
        if tuple {
            out.push(']');
        }
    }
    out.push(']');
    out
}

/// An engine: its sqlx database, its storage of ids and batches, its
/// transactions and the statements it words its own way.
///
/// Each statement constant documents its parameters; the shared code binds
/// them in that order ([`crate::engine::Args`]), a batch taking one
/// parameter on SQLite and one per column on PostgreSQL.
pub(crate) trait Dialect: Send + Sync + Sized + 'static {
    type DB: Database;
    /// An id as its columns hold it.
    type Id: Send
        + Sync
        + Unpin
        + 'static
        + Type<Self::DB>
        + for<'q> Encode<'q, Self::DB>
        + for<'r> Decode<'r, Self::DB>;

    /// The engine's name in log spans and errors.
    const NAME: &'static str;

    /// Whether a write of one statement runs without an explicit
    /// transaction (PostgreSQL: one round trip). SQLite wraps it in
    /// `BEGIN IMMEDIATE` like every write, so that it queues for the write
    /// lock under `busy_timeout` instead of failing to upgrade a read.
    const AUTOCOMMIT_ONE_STATEMENT: bool;

    /// Whether statements whose best plan depends on their parameters (the
    /// lease pick, the fenced report, completeness, expiry) are prepared and
    /// kept. PostgreSQL would switch them to a generic plan that, not
    /// knowing the `LIMIT` or the arrays, walks whole tables.
    const PREPARE_PARAMETER_SENSITIVE: bool;

    /// How many lease transactions are worth running at once
    /// ([`crate::Store::lease_calls_at_once`]).
    const LEASE_CALLS_AT_ONCE: usize;

    /// Appended to a `SELECT` that reads a row the transaction then writes:
    /// a row lock on PostgreSQL; nothing on SQLite, whose write transaction
    /// holds the database's one write lock from its start.
    const FOR_UPDATE: &'static str;

    fn id(id: Uuid) -> Self::Id;
    /// An id read back; `column` names it in the error when it is not one.
    fn uuid(column: &str, stored: Self::Id) -> Result<Uuid>;
    /// Binds a batch (equal-length columns) as the next parameter(s).
    fn batch<'q>(
        args: &mut <Self::DB as Database>::Arguments<'q>,
        columns: Vec<Column<'q>>,
    ) -> Result<()>;
    fn rows_affected(done: &<Self::DB as Database>::QueryResult) -> u64;
    /// A write transaction on `pool`.
    fn begin(
        pool: &Pool<Self::DB>,
        kind: TxKind,
    ) -> impl Future<Output = Result<Transaction<'static, Self::DB>>> + Send;

    // ---- teams and jobs -------------------------------------------------

    /// A condition on `jobs.status`: true when it is one of the statuses in
    /// the batch of one text column at `$2`, or that batch is empty.
    const STATUS_FILTER: &'static str;
    /// Deletes up to `$2` candidates of job `$1`.
    const DELETE_CANDIDATE_SLICE: &'static str;

    // ---- generations ------------------------------------------------------

    /// Whether job `$1` has a candidate of generation `$2` not done.
    const GENERATION_OPEN: &'static str;
    /// `(candidate_id, result)` of the done candidates of job `$1`,
    /// generation `$2`, by candidate id.
    const GENERATION_RESULTS: &'static str;
    /// `(cache_key, result)` of the cache rows for the keys in a batch of
    /// one bytes column (`$1`) from team `$2` or the fleet, team `$2`'s last.
    const CACHE_HITS: &'static str;
    /// Inserts job `$1`'s candidates of generation `$2` at time `$3` from a
    /// batch (id, x, cache key, status, lease, result).
    const INSERT_CANDIDATES: &'static str;

    // ---- leases -------------------------------------------------------------

    /// `last_seen_at` of the workers of a batch (`$2`, one id column) moved
    /// to `$1` where it is older than `$1 - $3`; returns the ids found.
    const SEE_WORKERS: &'static str;
    /// `last_seen_at` of worker `$2` moved to `$1` if later.
    const SEE_WORKER: &'static str;
    /// `(id, generation, team_id, weight, problem, problem_spec)` of the
    /// running jobs whose problem is in a batch of one text column (`$1`),
    /// of team `$2` if not null, least recently served first.
    const ELIGIBLE_JOBS: &'static str;
    /// `(job, leased count)` for a batch of (job, generation).
    const IN_FLIGHT: &'static str;
    /// `(candidate_id, x)` of up to `$3` pending candidates of job `$1`,
    /// generation `$2`, by candidate id.
    const PICK: &'static str;
    /// [`Dialect::PICK`] that also leases what it picks: marks the rows
    /// leased to `$4` and writes that lease (worker `$5`, created at `$6`,
    /// deadline `$7`) when it picked any. For a call that serves one ask
    /// from one job, one round trip instead of a pick and a mark (PostgreSQL);
    /// `None`: the pick and the mark run one after the other (SQLite, in
    /// process, gains nothing from one).
    const PICK_LEASING: Option<&'static str>;
    /// Leases the candidates of a batch (job, candidate, lease).
    const MARK_LEASED: &'static str;
    /// Inserts active leases from a batch (id, worker, items), then the
    /// creation time and the deadline.
    const INSERT_LEASES: &'static str;
    /// Both of the above in one statement, where the engine has one: the
    /// candidates' batch, the leases' batch, the creation time, the
    /// deadline; its count is that of the candidates leased. `None`: the two
    /// run one after the other (SQLite, in process, gains nothing from one).
    const MARK_LEASED_WRITING_LEASES: Option<&'static str>;
    /// `(worker_id, state, expires_at)` of lease `$1`, locked.
    const LEASE_ROW: &'static str;
    /// Moves lease `$2`'s deadline to `$1` if later; returns the deadline.
    const EXTEND_LEASE: &'static str;
    /// Expires the active leases due at `$1` (on PostgreSQL those no other
    /// transaction holds); returns their ids.
    const EXPIRE_LEASES: &'static str;
    /// Puts the candidates still leased under the leases of a batch of one
    /// id column back to pending.
    const RETURN_CANDIDATES: &'static str;

    // ---- reports ------------------------------------------------------------

    /// `(id, worker, worker's team, state, expires_at)` of the leases of a
    /// batch of one id column, locked in id order.
    const REPORT_LEASES: &'static str;
    /// `(job, candidate, status, lease, generation, cache key)` of the
    /// candidates of a batch (job, candidate).
    const REPORTED_CANDIDATES: &'static str;
    /// Marks done at `$1` the candidates of a batch (job, candidate,
    /// result, lease) still leased under that lease.
    const MARK_REPORTED: &'static str;
    /// Inserts the cache rows of a batch (key, team, result), then the
    /// creation time; rows already there stay.
    const INSERT_CACHE: &'static str;
    /// Adds to each worker of a batch (worker, count) its count, seen at `$1`.
    const COUNT_WORKERS: &'static str;
    /// `(lease, count)` of the candidates still leased under the leases of a
    /// batch of one id column.
    const LEASES_LEFT: &'static str;
    /// Completes the leases of a batch of one id column.
    const COMPLETE_LEASES: &'static str;
    /// [`Self::MARK_REPORTED`], [`Self::INSERT_CACHE`] and
    /// [`Self::COUNT_WORKERS`] in one statement, where the engine has one:
    /// the time, then the three batches; its count is that of the candidates
    /// marked. `None`: the three run one after the other (SQLite, in
    /// process, gains nothing from one).
    const MARK_REPORTED_CACHING_COUNTING: Option<&'static str>;
    /// [`Self::LEASES_LEFT`] that also completes the leases of its batch
    /// that hold nothing any more ([`Self::COMPLETE_LEASES`]), where the
    /// engine has one statement for both.
    const LEASES_LEFT_COMPLETING: Option<&'static str>;
}

/// `impl<D: Dialect> Engine<D> { … }` with the sqlx bounds its statements
/// need on `D::DB` (executors, arguments, the column types): written once
/// here for every module of shared code, since Rust does not infer them
/// from the trait.
macro_rules! shared_impl {
    ($($body:tt)*) => {
        impl<D: $crate::dialect::Dialect> $crate::engine::Engine<D>
        where
            D::DB: sqlx::database::HasStatementCache,
            for<'c> &'c mut <D::DB as sqlx::Database>::Connection:
                sqlx::Executor<'c, Database = D::DB>,
            for<'q> <D::DB as sqlx::Database>::Arguments<'q>: sqlx::IntoArguments<'q, D::DB>,
            usize: sqlx::ColumnIndex<<D::DB as sqlx::Database>::Row>,
            for<'a> &'a str: sqlx::ColumnIndex<<D::DB as sqlx::Database>::Row>,
            bool: sqlx::Type<D::DB> + for<'r> sqlx::Decode<'r, D::DB>,
            i64: sqlx::Type<D::DB> + for<'q> sqlx::Encode<'q, D::DB> + for<'r> sqlx::Decode<'r, D::DB>,
            f64: sqlx::Type<D::DB> + for<'q> sqlx::Encode<'q, D::DB> + for<'r> sqlx::Decode<'r, D::DB>,
            String: sqlx::Type<D::DB> + for<'q> sqlx::Encode<'q, D::DB> + for<'r> sqlx::Decode<'r, D::DB>,
            Vec<u8>: sqlx::Type<D::DB> + for<'q> sqlx::Encode<'q, D::DB> + for<'r> sqlx::Decode<'r, D::DB>,
            for<'a> &'a str: sqlx::Type<D::DB> + sqlx::Encode<'a, D::DB>,
            for<'q> Option<i64>: sqlx::Encode<'q, D::DB>,
            for<'q> Option<f64>: sqlx::Encode<'q, D::DB>,
            for<'q> Option<String>: sqlx::Encode<'q, D::DB>,
            for<'a> Option<&'a str>: sqlx::Encode<'a, D::DB>,
            for<'q> Option<D::Id>: sqlx::Encode<'q, D::DB>,
        {
            $($body)*
        }
    };
}
pub(crate) use shared_impl;

/// Turns an encoding failure of a parameter into the store's error.
pub(crate) fn encode_error(e: sqlx::error::BoxDynError) -> StoreError {
    StoreError::Database(sqlx::Error::Encode(e))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What `json_each` reads back is what was bound: texts with quotes,
    /// backslashes, control characters and non-ASCII survive, and the other
    /// column kinds are written as SQL expects them.
    #[test]
    fn a_batch_reads_back_as_bound() {
        let texts = [
            "[1.5,-2.0,3e-7]",
            r#"{"objectives":[1,2],"why":"a \"quoted\" \\ path"}"#,
            "tab\tnew line\ncarriage\r bell\u{7} unit\u{1f} end",
            "ünïcödé → ✓",
            "",
        ];
        let id = Uuid::from_u128(0x0123_4567_89ab_cdef_0123_4567_89ab_cdef);
        let columns = [
            Column::Texts(texts.to_vec()),
            Column::OptTexts(vec![Some("x"), None, Some("\""), None, Some("")]),
            Column::Ints(vec![0, -1, i64::MAX, i64::MIN, 42]),
            Column::Ids(vec![id; 5]),
            Column::OptIds(vec![None, Some(id), None, Some(id), None]),
            Column::Bytes(vec![&[0u8, 255][..], &[], &[16], &[1, 2, 3], &[0xab]]),
        ];
        let text = batch_json(&columns);
        let rows: Vec<serde_json::Value> = serde_json::from_str(&text).expect("valid JSON");
        assert_eq!(rows.len(), texts.len());
        let hex = ["00ff", "", "10", "010203", "ab"];
        for (i, row) in rows.iter().enumerate() {
            assert_eq!(row[0], serde_json::json!(texts[i]), "row {i}");
            assert_eq!(
                row[2],
                serde_json::json!([0, -1, i64::MAX, i64::MIN, 42][i])
            );
            assert_eq!(row[3], serde_json::json!(id.to_string()));
            assert_eq!(row[5], serde_json::json!(hex[i]));
        }
        assert_eq!(rows[1][1], serde_json::Value::Null);
        assert_eq!(rows[2][1], serde_json::json!("\""));
        assert_eq!(rows[1][4], serde_json::json!(id.to_string()));
        assert_eq!(rows[0][4], serde_json::Value::Null);
        // One column: a flat array.
        let flat = batch_json(&[Column::Texts(vec!["a\"b", "c"])]);
        assert_eq!(flat, r#"["a\"b","c"]"#);
    }
}

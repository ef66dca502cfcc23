//! PostgreSQL: READ COMMITTED transactions, row locks where rows are
//! read-then-written, `FOR UPDATE SKIP LOCKED` where coordinators compete
//! for work, and batches as one array per column `UNNEST`ed, so that a
//! batch is one round trip.

use std::str::FromStr;

use sqlx::postgres::{PgArguments, PgConnectOptions, PgPoolOptions, PgQueryResult};
use sqlx::{Arguments as _, Pool, Postgres, Transaction};
use uuid::Uuid;

use crate::dialect::{encode_error, Column, Dialect, TxKind};
use crate::engine::Engine;
use crate::{migrate, Result, StoreOptions};

/// The PostgreSQL dialect: one pool (`Engine::writer` and `reader` are
/// clones), shared by several coordinators.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PgDialect;

/// The lease pick of `$1`'s generation `$2`, up to `$3` rows by candidate
/// id, selecting the given columns: written once for `PICK` and
/// `PICK_LEASING`. Rows another transaction is leasing are skipped, not
/// waited for.
macro_rules! pick {
    ($columns:literal) => {
        concat!(
            "SELECT ",
            $columns,
            " FROM candidates \
             WHERE job_id = $1 AND generation = $2 AND status = 'pending' AND status <> 'done' \
             ORDER BY candidate_id LIMIT $3 FOR UPDATE SKIP LOCKED"
        )
    };
}

impl Dialect for PgDialect {
    type DB = Postgres;
    /// Ids are `uuid` columns.
    type Id = Uuid;
    const NAME: &'static str = "postgres";
    /// A one-statement write is its own transaction: no BEGIN and COMMIT
    /// round trips.
    const AUTOCOMMIT_ONE_STATEMENT: bool = true;
    /// After a few executions PostgreSQL would switch a prepared statement to
    /// a generic plan that, not knowing the `LIMIT` or the arrays, hash-joins
    /// the whole candidates table (100 ms instead of 2 ms at 10⁵ rows).
    const PREPARE_PARAMETER_SENSITIVE: bool = false;
    /// Two lease transactions pick disjoint rows (`SKIP LOCKED`), as two
    /// coordinators' do, so one's round trips overlap the other's. Two, not
    /// more: while both run the next asks queue and go together in one call,
    /// and every call holds a pooled connection (a judgement).
    const LEASE_CALLS_AT_ONCE: usize = 2;
    /// Rows read and then written are locked; writers of other rows go on.
    const FOR_UPDATE: &'static str = " FOR UPDATE";

    fn id(id: Uuid) -> Uuid {
        id
    }

    fn uuid(_column: &str, stored: Uuid) -> Result<Uuid> {
        Ok(stored)
    }

    fn batch<'q>(args: &mut PgArguments, columns: Vec<Column<'q>>) -> Result<()> {
        for column in columns {
            match column {
                Column::Ids(v) => args.add(v),
                Column::OptIds(v) => args.add(v),
                Column::Ints(v) => args.add(v),
                Column::Texts(v) => args.add(v),
                Column::OptTexts(v) => args.add(v),
                Column::Bytes(v) => args.add(v),
            }
            .map_err(encode_error)?;
        }
        Ok(())
    }

    fn rows_affected(done: &PgQueryResult) -> u64 {
        done.rows_affected()
    }

    /// A lease transaction's commit does not wait for the WAL flush: if the
    /// server crashes right after such a commit the lease is forgotten; its
    /// candidates are simply pending again and the worker's report is
    /// refused (`LeaseNotHeld`), so nothing is counted twice or lost.
    /// Reports, jobs and advances keep full durability.
    ///
    /// Its `BEGIN` and `SET LOCAL` go to the server as one simple query:
    /// one round trip.
    async fn begin(pool: &Pool<Postgres>, kind: TxKind) -> Result<Transaction<'static, Postgres>> {
        Ok(match kind {
            TxKind::Lease => {
                pool.begin_with("BEGIN; SET LOCAL synchronous_commit = off")
                    .await?
            }
            TxKind::Write => pool.begin().await?,
        })
    }

    const STATUS_FILTER: &'static str = "(cardinality($2::text[]) = 0 OR status = ANY($2::text[]))";
    const DELETE_CANDIDATE_SLICE: &'static str =
        "DELETE FROM candidates WHERE (job_id, candidate_id) IN \
         (SELECT job_id, candidate_id FROM candidates WHERE job_id = $1 LIMIT $2)";

    const GENERATION_OPEN: &'static str = "SELECT EXISTS (SELECT 1 FROM candidates \
         WHERE job_id = $1 AND generation = $2 AND status <> 'done')";
    const GENERATION_RESULTS: &'static str = "SELECT candidate_id, result FROM candidates \
         WHERE job_id = $1 AND generation = $2 AND status = 'done' ORDER BY candidate_id";
    const CACHE_HITS: &'static str =
        "SELECT cache_key, result FROM eval_cache WHERE cache_key = ANY($1::bytea[]) \
           AND (team_id = $2 OR team_id IN (SELECT id FROM teams WHERE fleet)) \
         ORDER BY team_id = $2";
    const INSERT_CANDIDATES: &'static str =
        "INSERT INTO candidates (job_id, candidate_id, generation, x, cache_key, status, \
                                 lease_id, result, done_at) \
         SELECT $1, u.id, $2, u.x, u.k, u.s, u.l, u.r, CASE WHEN u.s = 'done' THEN $3 END \
         FROM UNNEST($4::int8[], $5::text[], $6::bytea[], $7::text[], $8::uuid[], $9::text[]) \
              AS u(id, x, k, s, l, r)";

    // The workers are read without a lock, and a row is written (and
    // locked) only when its sighting is older than `$3`: a report of the
    // same worker (in another transaction, holding the row until its commit
    // is flushed) then never holds a lease up, nor the lease the report.
    const SEE_WORKERS: &'static str =
        "WITH asked AS (SELECT id FROM workers WHERE id = ANY($2::uuid[])), \
              seen AS (UPDATE workers w SET last_seen_at = $1 FROM asked a \
                       WHERE w.id = a.id AND w.last_seen_at < $1 - $3) \
         SELECT id FROM asked";
    const SEE_WORKER: &'static str =
        "UPDATE workers SET last_seen_at = GREATEST(last_seen_at, $1) WHERE id = $2";
    const ELIGIBLE_JOBS: &'static str = "SELECT j.id, j.generation, j.team_id, t.weight, \
         j.problem, j.problem_spec \
         FROM jobs j JOIN teams t ON t.id = j.team_id \
         WHERE j.status = 'running' AND j.problem = ANY($1::text[]) \
           AND ($2::uuid IS NULL OR j.team_id = $2) \
         ORDER BY j.updated_at, j.created_at, j.id";
    const IN_FLIGHT: &'static str = "SELECT u.id, (SELECT count(*) FROM candidates c \
                       WHERE c.job_id = u.id AND c.generation = u.g \
                         AND c.status = 'leased' AND c.status <> 'done') \
         FROM unnest($1::uuid[], $2::bigint[]) AS u(id, g)";
    // Rows another transaction is leasing are skipped, not waited for.
    const PICK: &'static str = pick!("candidate_id, x");
    // The picked rows are locked by the CTE (skipping those another
    // transaction holds), marked by the next, and counted into the lease row
    // by the last; the lease is written only when something was picked.
    const PICK_LEASING: Option<&'static str> = Some(concat!(
        "WITH picked AS (",
        pick!("job_id, candidate_id, x"),
        "), \
         marked AS ( \
             UPDATE candidates c SET status = 'leased', lease_id = $4 \
             FROM picked p WHERE c.job_id = p.job_id AND c.candidate_id = p.candidate_id \
             RETURNING c.candidate_id, p.x), \
         written AS ( \
             INSERT INTO leases (id, worker_id, state, items, created_at, expires_at) \
             SELECT $4, $5, 'active', count(*), $6, $7 FROM marked HAVING count(*) > 0) \
         SELECT candidate_id, x FROM marked ORDER BY candidate_id"
    ));
    const MARK_LEASED: &'static str =
        "UPDATE candidates c SET status = 'leased', lease_id = v.lease_id \
         FROM unnest($1::uuid[], $2::bigint[], $3::uuid[]) AS v(job_id, candidate_id, lease_id) \
         WHERE c.job_id = v.job_id AND c.candidate_id = v.candidate_id";
    const INSERT_LEASES: &'static str =
        "INSERT INTO leases (id, worker_id, state, items, created_at, expires_at) \
         SELECT id, worker_id, 'active', items, $4, $5 \
         FROM unnest($1::uuid[], $2::uuid[], $3::bigint[]) AS v(id, worker_id, items)";
    // One round trip instead of two: the lease rows are written by a
    // data-modifying CTE beside the candidates' update (no statement reads
    // what the other writes; nothing references `leases` from `candidates`).
    const MARK_LEASED_WRITING_LEASES: Option<&'static str> = Some(
        "WITH written AS ( \
             INSERT INTO leases (id, worker_id, state, items, created_at, expires_at) \
             SELECT id, worker_id, 'active', items, $7, $8 \
             FROM unnest($4::uuid[], $5::uuid[], $6::bigint[]) AS l(id, worker_id, items)) \
         UPDATE candidates c SET status = 'leased', lease_id = v.lease_id \
         FROM unnest($1::uuid[], $2::bigint[], $3::uuid[]) AS v(job_id, candidate_id, lease_id) \
         WHERE c.job_id = v.job_id AND c.candidate_id = v.candidate_id",
    );
    const LEASE_ROW: &'static str =
        "SELECT worker_id, state, expires_at FROM leases WHERE id = $1 FOR UPDATE";
    const EXTEND_LEASE: &'static str = "UPDATE leases SET expires_at = GREATEST(expires_at, $1) \
         WHERE id = $2 RETURNING expires_at";
    // Leases locked by a report, a release or another coordinator's expiry
    // are skipped: each expired lease is counted by exactly one transaction.
    const EXPIRE_LEASES: &'static str = "WITH due AS ( \
             SELECT id FROM leases WHERE state = 'active' AND expires_at <= $1 \
             ORDER BY id FOR UPDATE SKIP LOCKED) \
         UPDATE leases l SET state = 'expired' FROM due WHERE l.id = due.id RETURNING l.id";
    const RETURN_CANDIDATES: &'static str =
        "UPDATE candidates SET status = 'pending', lease_id = NULL \
         WHERE lease_id = ANY($1::uuid[]) AND status = 'leased'";

    const REPORT_LEASES: &'static str =
        "SELECT l.id, l.worker_id, w.team_id, l.state, l.expires_at \
         FROM leases l JOIN workers w ON w.id = l.worker_id \
         WHERE l.id = ANY($1::uuid[]) ORDER BY l.id FOR UPDATE OF l";
    const REPORTED_CANDIDATES: &'static str =
        "SELECT c.job_id, c.candidate_id, c.status, c.lease_id, c.generation, c.cache_key \
         FROM candidates c \
         JOIN UNNEST($1::uuid[], $2::int8[]) AS v(job_id, candidate_id) \
           ON c.job_id = v.job_id AND c.candidate_id = v.candidate_id";
    const MARK_REPORTED: &'static str =
        "UPDATE candidates c SET status = 'done', result = v.result, done_at = $1 \
         FROM UNNEST($2::uuid[], $3::int8[], $4::text[], $5::uuid[]) \
              AS v(job_id, candidate_id, result, lease_id) \
         WHERE c.job_id = v.job_id AND c.candidate_id = v.candidate_id \
           AND c.lease_id = v.lease_id AND c.status = 'leased'";
    const INSERT_CACHE: &'static str =
        "INSERT INTO eval_cache (cache_key, team_id, result, created_at) \
         SELECT u.k, u.t, u.r, $4 FROM UNNEST($1::bytea[], $2::uuid[], $3::text[]) AS u(k, t, r) \
         ORDER BY u.k, u.t \
         ON CONFLICT DO NOTHING";
    const COUNT_WORKERS: &'static str = "UPDATE workers w SET evaluations = w.evaluations + v.n, \
         last_seen_at = GREATEST(w.last_seen_at, $1) \
         FROM UNNEST($2::uuid[], $3::int8[]) AS v(id, n) WHERE w.id = v.id";
    const LEASES_LEFT: &'static str = "SELECT lease_id, count(*) FROM candidates \
         WHERE lease_id = ANY($1::uuid[]) AND status = 'leased' GROUP BY lease_id";
    const COMPLETE_LEASES: &'static str =
        "UPDATE leases SET state = 'completed' WHERE id = ANY($1::uuid[])";
    // One round trip instead of three. The three statements write
    // different tables and none reads what another writes; PostgreSQL runs
    // the main update first and then the unreferenced CTEs in order, so the
    // rows are locked in the order of the three statements (candidates,
    // cache keys sorted, workers).
    const MARK_REPORTED_CACHING_COUNTING: Option<&'static str> = Some(
        "WITH cached AS ( \
             INSERT INTO eval_cache (cache_key, team_id, result, created_at) \
             SELECT u.k, u.t, u.r, $1 FROM UNNEST($6::bytea[], $7::uuid[], $8::text[]) AS u(k, t, r) \
             ORDER BY u.k, u.t \
             ON CONFLICT DO NOTHING), \
         counted AS ( \
             UPDATE workers w SET evaluations = w.evaluations + v.n, \
                                  last_seen_at = GREATEST(w.last_seen_at, $1) \
             FROM UNNEST($9::uuid[], $10::int8[]) AS v(id, n) WHERE w.id = v.id) \
         UPDATE candidates c SET status = 'done', result = v.result, done_at = $1 \
         FROM UNNEST($2::uuid[], $3::int8[], $4::text[], $5::uuid[]) \
              AS v(job_id, candidate_id, result, lease_id) \
         WHERE c.job_id = v.job_id AND c.candidate_id = v.candidate_id \
           AND c.lease_id = v.lease_id AND c.status = 'leased'",
    );
    // One round trip instead of two. The count reads the candidates as this
    // transaction's mark left them (an earlier statement); the leases are
    // locked by it, so nothing else changes what they hold meanwhile.
    const LEASES_LEFT_COMPLETING: Option<&'static str> = Some(
        "WITH held AS ( \
             SELECT lease_id, count(*) AS n FROM candidates \
             WHERE lease_id = ANY($1::uuid[]) AND status = 'leased' GROUP BY lease_id), \
         completed AS ( \
             UPDATE leases SET state = 'completed' \
             WHERE id = ANY($1::uuid[]) AND id NOT IN (SELECT lease_id FROM held)) \
         SELECT lease_id, n FROM held",
    );
}

impl Engine<PgDialect> {
    pub(crate) async fn connect(url: &str, options: &StoreOptions) -> Result<Engine<PgDialect>> {
        let connect = PgConnectOptions::from_str(url)?;
        let pool = PgPoolOptions::new()
            .max_connections(options.max_connections.max(1))
            .acquire_timeout(options.acquire_timeout)
            .connect_with(connect)
            .await?;
        // A schema up to a release newer is fine (expand/contract, see migrate.rs).
        let exists: bool = sqlx::query_scalar("SELECT to_regclass('_sqlx_migrations') IS NOT NULL")
            .fetch_one(&pool)
            .await?;
        if exists {
            let applied: Vec<i64> =
                sqlx::query_scalar("SELECT version FROM _sqlx_migrations ORDER BY version")
                    .fetch_all(&pool)
                    .await?;
            migrate::check_applied(migrate::POSTGRES, &applied)?;
        }
        // sqlx's migrator takes an advisory lock: coordinators starting together
        // migrate once.
        migrate::migrator(migrate::POSTGRES)
            .await?
            .run(&pool)
            .await?;
        Ok(Engine {
            writer: pool.clone(),
            reader: pool,
        })
    }

    pub(crate) async fn close(&self) {
        self.writer.close().await;
    }

    #[cfg(test)]
    pub(crate) fn pool(&self) -> &sqlx::PgPool {
        &self.writer
    }
}

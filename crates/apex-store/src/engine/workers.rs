//! Workers, the evaluation cache's one-key lookup, metrics and the
//! coordinator roles.

use serde_json::Value;

use super::rows::WORKER_COLUMNS;
use super::{found, id};
use crate::checks;
use crate::dialect::shared_impl;
use crate::error::{map_constraint, worker_taken};
use crate::hash::cache_key;
use crate::stored::{parse_json, stored_u64};
use crate::types::*;
use crate::{Result, StoreError};

shared_impl! {
    // ---- evaluation cache ---------------------------------------------------

    pub(crate) async fn cached_result(&self, team: TeamId, problem_hash: &str, x_hash: &str) -> Result<Option<Value>> {
        let row: Option<String> = sqlx::query_scalar(
            "SELECT result FROM eval_cache WHERE cache_key = $1 \
             AND (team_id = $2 OR team_id IN (SELECT id FROM teams WHERE fleet = TRUE)) \
             ORDER BY team_id = $2 DESC LIMIT 1",
        )
        .bind(cache_key(problem_hash, x_hash).to_vec())
        .bind(id::<D>(team))
        .fetch_optional(&mut *self.read().await?)
        .await?;
        row.map(|r| parse_json("result", &r)).transpose()
    }

    // ---- workers ------------------------------------------------------------

    pub(crate) async fn register_worker(&self, registration: &checks::Registration<'_>, now: i64) -> Result<WorkerId> {
        let problems = registration.check()?;
        let checks::Registration { worker, name, threads, evaluation_version, owner, .. } = *registration;
        let mut w = self.begin_one().await?;
        // A known id of the same credential: a new session of that worker
        // (counts start again); of another credential: refused.
        let done = sqlx::query(
            "INSERT INTO workers (id, name, problems, threads, registered_at, last_seen_at, \
             team_id, credential, evaluation_version) VALUES ($1, $2, $3, $4, $5, $5, $6, $7, $8) \
             ON CONFLICT (id) DO UPDATE SET name = excluded.name, problems = excluded.problems, \
             threads = excluded.threads, registered_at = excluded.registered_at, \
             last_seen_at = excluded.last_seen_at, evaluations = 0, \
             evaluation_version = excluded.evaluation_version \
             WHERE workers.team_id IS NOT DISTINCT FROM excluded.team_id \
             AND workers.credential IS NOT DISTINCT FROM excluded.credential",
        )
        .bind(id::<D>(worker))
        .bind(name)
        .bind(problems)
        .bind(i64::from(threads))
        .bind(now)
        .bind(id::<D>(owner.team))
        .bind(&owner.credential)
        .bind(i64::from(evaluation_version))
        .execute(&mut *w)
        .await
        .map_err(|e| map_constraint(e, worker_taken, || StoreError::NotFound { what: "team" }))?;
        if D::rows_affected(&done) == 0 {
            return Err(worker_taken());
        }
        w.commit().await?;
        Ok(worker)
    }

    pub(crate) async fn deregister_worker(&self, worker: WorkerId, owner: &WorkerOwner, now: i64) -> Result<()> {
        let mut tx = self.begin().await?;
        let sql = format!("SELECT team_id, credential FROM workers WHERE id = $1{}", D::FOR_UPDATE);
        let found: Option<(Option<D::Id>, Option<String>)> = sqlx::query_as(&sql)
            .bind(id::<D>(worker))
            .fetch_optional(&mut *tx)
            .await?;
        let Some((team, credential)) = found else {
            return Err(StoreError::NotFound { what: "worker" });
        };
        let team = team.map(|t| D::uuid("workers.team_id", t)).transpose()?;
        if team != Some(owner.team.0) || credential.as_deref() != Some(owner.credential.as_str()) {
            return Err(StoreError::NotFound { what: "worker" });
        }
        let active: i64 = sqlx::query_scalar(
            "SELECT count(*) FROM leases WHERE worker_id = $1 AND state = 'active' AND expires_at > $2",
        )
        .bind(id::<D>(worker))
        .bind(now)
        .fetch_one(&mut *tx)
        .await?;
        if active > 0 {
            return Err(StoreError::Conflict {
                what: "the worker still holds a lease: report or release it first".into(),
            });
        }
        // Its finished leases go with it: a late report on one is refused
        // as for any lease not held.
        Self::exec_id(&mut tx, "DELETE FROM leases WHERE worker_id = $1", worker).await?;
        Self::exec_id(&mut tx, "DELETE FROM workers WHERE id = $1", worker).await?;
        tx.commit().await?;
        Ok(())
    }

    pub(crate) async fn heartbeat(&self, worker: WorkerId, now: i64) -> Result<()> {
        let mut w = self.begin_one().await?;
        found(Self::see_worker(&mut w, worker, now).await?, "worker")?;
        w.commit().await?;
        Ok(())
    }

    pub(crate) async fn worker(&self, worker: WorkerId, now: i64, window: i64) -> Result<Option<WorkerInfo>> {
        let sql = format!("SELECT {WORKER_COLUMNS} FROM workers WHERE id = $1");
        let row = sqlx::query(&sql)
            .bind(id::<D>(worker))
            .fetch_optional(&mut *self.read().await?)
            .await?;
        row.map(|r| Self::worker_of(&r, now, window)).transpose()
    }

    pub(crate) async fn list_workers(&self, now: i64, window: i64) -> Result<Vec<WorkerInfo>> {
        let sql = format!("SELECT {WORKER_COLUMNS} FROM workers ORDER BY last_seen_at DESC, id");
        let rows = sqlx::query(&sql).fetch_all(&mut *self.read().await?).await?;
        rows.iter().map(|r| Self::worker_of(r, now, window)).collect()
    }

    // ---- metrics ------------------------------------------------------------

    pub(crate) async fn jobs_by_status(&self) -> Result<Vec<(String, i64)>> {
        Ok(sqlx::query_as("SELECT status, count(*) FROM jobs GROUP BY status")
            .fetch_all(&mut *self.read().await?)
            .await?)
    }

    pub(crate) async fn metrics(&self, now: i64, window: i64) -> Result<Metrics> {
        let (queue, leased, expired, alive, evaluations): (i64, i64, i64, i64, i64) =
            sqlx::query_as(
                "SELECT \
                 (SELECT count(*) FROM candidates c JOIN jobs j ON j.id = c.job_id \
                  WHERE j.status = 'running' AND c.status = 'pending' AND c.status <> 'done'), \
                 (SELECT count(*) FROM candidates WHERE status = 'leased'), \
                 (SELECT value FROM counters WHERE name = 'leases_expired'), \
                 (SELECT count(*) FROM workers WHERE last_seen_at >= $1), \
                 (SELECT CAST(coalesce(sum(evaluations), 0) AS BIGINT) FROM workers)",
            )
            .bind(now.saturating_sub(window))
            .fetch_one(&mut *self.read().await?)
            .await?;
        Ok(Metrics {
            queue_depth: stored_u64(queue)?,
            leased: stored_u64(leased)?,
            leases_expired_total: stored_u64(expired)?,
            workers_alive: stored_u64(alive)?,
            evaluations_total: stored_u64(evaluations)?,
        })
    }

    // ---- coordinator roles ----------------------------------------------------

    pub(crate) async fn claim_role(&self, role: &str, holder: &str, ttl_ms: i64, now: i64) -> Result<bool> {
        let mut w = self.begin_one().await?;
        let held: Option<(String,)> = sqlx::query_as(
            "INSERT INTO coordinator_roles (role, holder, expires_at) VALUES ($1, $2, $3) \
             ON CONFLICT (role) DO UPDATE SET holder = excluded.holder, expires_at = excluded.expires_at \
             WHERE coordinator_roles.holder = excluded.holder OR coordinator_roles.expires_at < $4 \
             RETURNING holder",
        )
        .bind(role)
        .bind(holder)
        .bind(now.saturating_add(ttl_ms))
        .bind(now)
        .fetch_optional(&mut *w)
        .await?;
        w.commit().await?;
        Ok(held.is_some_and(|(h,)| h == holder))
    }
}

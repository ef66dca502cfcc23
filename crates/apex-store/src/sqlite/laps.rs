//! Laps on SQLite (see `migrations/sqlite/0006_laps.sql`).

use sqlx::sqlite::SqliteRow;
use sqlx::Row;

use super::SqliteStore;
use crate::types::{JobStatus, LapId, LapRecord, LapUpdate, NewLap, TeamId};
use crate::validate::parse_json;
use crate::{Result, StoreError};

const LAP_COLUMNS: &str =
    "id, team_id, name, status, spec, state, result, version, failure_reason, created_at, updated_at";

fn lap_of(row: &SqliteRow) -> Result<LapRecord> {
    let text = |c: &str| -> Result<String> { Ok(row.try_get::<String, _>(c)?) };
    let id: String = row.try_get("id")?;
    let team: String = row.try_get("team_id")?;
    let result: Option<String> = row.try_get("result")?;
    Ok(LapRecord {
        id: id
            .parse()
            .map_err(|_| StoreError::Corrupt(format!("lap id {id:?}")))?,
        team_id: team
            .parse()
            .map_err(|_| StoreError::Corrupt(format!("team id {team:?}")))?,
        name: text("name")?,
        status: text("status")?.parse()?,
        spec: parse_json("laps.spec", &text("spec")?)?,
        state: parse_json("laps.state", &text("state")?)?,
        result: result.map(|r| parse_json("laps.result", &r)).transpose()?,
        version: row.try_get("version")?,
        failure_reason: row.try_get("failure_reason")?,
        created_at: row.try_get("created_at")?,
        updated_at: row.try_get("updated_at")?,
    })
}

impl SqliteStore {
    pub(crate) async fn create_lap(
        &self,
        team: TeamId,
        lap: &NewLap,
        now: i64,
    ) -> Result<LapRecord> {
        let id = LapId::new_random();
        let mut tx = self.begin().await?;
        sqlx::query(
            "INSERT INTO laps (id, team_id, name, status, spec, state, version, created_at, updated_at) \
             VALUES (?1, ?2, ?3, 'queued', ?4, ?5, 0, ?6, ?6)",
        )
        .bind(id.to_string())
        .bind(team.to_string())
        .bind(&lap.name)
        .bind(lap.spec.to_string())
        .bind(lap.state.to_string())
        .bind(now)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        self.load_lap(Some(team), id).await
    }

    pub(crate) async fn load_lap(&self, team: Option<TeamId>, id: LapId) -> Result<LapRecord> {
        let sql = format!(
            "SELECT {LAP_COLUMNS} FROM laps WHERE id = ?1 AND (?2 IS NULL OR team_id = ?2)"
        );
        let row = sqlx::query(&sql)
            .bind(id.to_string())
            .bind(team.map(|t| t.to_string()))
            .fetch_optional(&self.reader)
            .await?
            .ok_or(StoreError::NotFound { what: "lap" })?;
        lap_of(&row)
    }

    pub(crate) async fn list_laps(&self, team: Option<TeamId>) -> Result<Vec<LapRecord>> {
        let sql = format!(
            "SELECT {LAP_COLUMNS} FROM laps WHERE (?1 IS NULL OR team_id = ?1) \
             ORDER BY created_at, id"
        );
        let rows = sqlx::query(&sql)
            .bind(team.map(|t| t.to_string()))
            .fetch_all(&self.reader)
            .await?;
        rows.iter().map(lap_of).collect()
    }

    pub(crate) async fn laps_to_drive(&self) -> Result<Vec<LapId>> {
        let rows = sqlx::query(
            "SELECT id FROM laps WHERE status IN ('queued', 'running') ORDER BY created_at, id",
        )
        .fetch_all(&self.reader)
        .await?;
        rows.iter()
            .map(|r| {
                let id: String = r.try_get("id")?;
                id.parse()
                    .map_err(|_| StoreError::Corrupt(format!("lap id {id:?}")))
            })
            .collect()
    }

    pub(crate) async fn update_lap(
        &self,
        id: LapId,
        expected_version: i64,
        update: &LapUpdate,
        now: i64,
    ) -> Result<bool> {
        let mut tx = self.begin().await?;
        let done = sqlx::query(
            "UPDATE laps SET status = ?1, state = ?2, result = ?3, failure_reason = ?4, \
             version = version + 1, updated_at = ?5 WHERE id = ?6 AND version = ?7",
        )
        .bind(update.status.as_str())
        .bind(update.state.to_string())
        .bind(update.result.as_ref().map(|r| r.to_string()))
        .bind(&update.failure_reason)
        .bind(now)
        .bind(id.to_string())
        .bind(expected_version)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(done == 1)
    }

    pub(crate) async fn set_lap_status(
        &self,
        team: TeamId,
        id: LapId,
        to: JobStatus,
        now: i64,
    ) -> Result<LapRecord> {
        let mut tx = self.begin().await?;
        let row: Option<(String,)> =
            sqlx::query_as("SELECT status FROM laps WHERE id = ?1 AND team_id = ?2")
                .bind(id.to_string())
                .bind(team.to_string())
                .fetch_optional(&mut *tx)
                .await?;
        let from: JobStatus = row.ok_or(StoreError::NotFound { what: "lap" })?.0.parse()?;
        if from != to {
            if !from.can_become(to) {
                return Err(StoreError::InvalidTransition { from, to });
            }
            sqlx::query(
                "UPDATE laps SET status = ?1, version = version + 1, updated_at = ?2 WHERE id = ?3",
            )
            .bind(to.as_str())
            .bind(now)
            .bind(id.to_string())
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        self.load_lap(Some(team), id).await
    }
}

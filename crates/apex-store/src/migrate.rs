//! The SQL under `migrations/`, embedded in the binary and applied by `Store::connect`.
//!
//! Expand/contract: a release's migrations only add (tables, nullable or
//! defaulted columns, indexes); what a release stops using is dropped by a
//! migration of a later release. So the binary of release N works on the
//! schema of release N+1, and a rolling update or a rollback can run both
//! side by side. [`check_applied`] lets a binary start on a database that
//! has applied migrations newer than all it knows (it logs them); one it does
//! not know *between* its own (another branch's schema) is refused.
//!
//! sqlx's `Migrator` does the bookkeeping (`_sqlx_migrations`, checksums, an
//! advisory lock on PostgreSQL so that coordinators starting together migrate
//! once); the files are embedded with `include_str!` instead of the
//! `migrate!` macro so that the crate needs no proc-macro build of sqlx.

use std::borrow::Cow;
use std::future::Future;
use std::pin::Pin;

use sqlx::error::BoxDynError;
use sqlx::migrate::{Migration, MigrationSource, MigrationType, Migrator};

use crate::StoreError;

/// (version, description, SQL)
type Embedded = &'static [(i64, &'static str, &'static str)];

pub(crate) const SQLITE: Embedded = &[
    (
        1,
        "init",
        include_str!("../../../migrations/sqlite/0001_init.sql"),
    ),
    (
        2,
        "job states",
        include_str!("../../../migrations/sqlite/0002_job_states.sql"),
    ),
    (
        3,
        "front size",
        include_str!("../../../migrations/sqlite/0003_front_size.sql"),
    ),
    (
        4,
        "best objectives",
        include_str!("../../../migrations/sqlite/0004_best_objectives.sql"),
    ),
    (
        5,
        "tenancy",
        include_str!("../../../migrations/sqlite/0005_tenancy.sql"),
    ),
    (
        6,
        "laps",
        include_str!("../../../migrations/sqlite/0006_laps.sql"),
    ),
    (
        7,
        "coordinator roles",
        include_str!("../../../migrations/sqlite/0007_coordinator_roles.sql"),
    ),
    (
        8,
        "evaluation version",
        include_str!("../../../migrations/sqlite/0008_evaluation_version.sql"),
    ),
];

pub(crate) const POSTGRES: Embedded = &[
    (
        1,
        "init",
        include_str!("../../../migrations/postgres/0001_init.sql"),
    ),
    (
        2,
        "job states",
        include_str!("../../../migrations/postgres/0002_job_states.sql"),
    ),
    (
        3,
        "front size",
        include_str!("../../../migrations/postgres/0003_front_size.sql"),
    ),
    (
        4,
        "uncompressed blobs",
        include_str!("../../../migrations/postgres/0004_uncompressed_blobs.sql"),
    ),
    (
        5,
        "best objectives",
        include_str!("../../../migrations/postgres/0005_best_objectives.sql"),
    ),
    (
        6,
        "tenancy",
        include_str!("../../../migrations/postgres/0006_tenancy.sql"),
    ),
    (
        7,
        "laps",
        include_str!("../../../migrations/postgres/0007_laps.sql"),
    ),
    (
        8,
        "coordinator roles",
        include_str!("../../../migrations/postgres/0008_coordinator_roles.sql"),
    ),
    (
        9,
        "evaluation version",
        include_str!("../../../migrations/postgres/0009_evaluation_version.sql"),
    ),
];

#[derive(Debug)]
struct Source(Embedded);

impl<'s> MigrationSource<'s> for Source {
    fn resolve(
        self,
    ) -> Pin<Box<dyn Future<Output = Result<Vec<Migration>, BoxDynError>> + Send + 's>> {
        Box::pin(async move {
            Ok(self
                .0
                .iter()
                .map(|&(version, description, sql)| {
                    Migration::new(
                        version,
                        Cow::Borrowed(description),
                        MigrationType::Simple,
                        Cow::Borrowed(sql),
                        false,
                    )
                })
                .collect())
        })
    }
}

/// The migrator of `files`, tolerating applied migrations it does not know
/// (checked first by [`check_applied`]).
pub(crate) async fn migrator(files: Embedded) -> Result<Migrator, sqlx::migrate::MigrateError> {
    let mut migrator = Migrator::new(Source(files)).await?;
    migrator.set_ignore_missing(true);
    Ok(migrator)
}

/// Decides whether a binary that knows `files` may run on a database that
/// has applied `applied` (the versions in `_sqlx_migrations`): every unknown
/// version must be newer than the newest known one (a later release's
/// additive migrations). Logs those and returns them.
pub(crate) fn check_applied(files: Embedded, applied: &[i64]) -> Result<Vec<i64>, StoreError> {
    let newest_known = files.iter().map(|&(v, _, _)| v).max().unwrap_or(0);
    let mut newer = Vec::new();
    for &v in applied {
        if files.iter().any(|&(k, _, _)| k == v) {
            continue;
        }
        if v < newest_known {
            return Err(StoreError::UnknownMigration {
                version: v,
                newest_known,
            });
        }
        newer.push(v);
    }
    if !newer.is_empty() {
        tracing::warn!(
            newest_known,
            newer = ?newer,
            "the database schema is newer than this binary (migrations it does not know); \
             running on it, as the expand/contract rule allows"
        );
    }
    Ok(newer)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn newer_unknown_migrations_pass_and_unknown_ones_between_known_ones_are_refused() {
        let known: Vec<i64> = SQLITE.iter().map(|m| m.0).collect();
        let newest = *known.iter().max().unwrap();
        assert_eq!(check_applied(SQLITE, &known).unwrap(), Vec::<i64>::new());
        // A fresh database, or one behind this binary: nothing unknown.
        assert_eq!(check_applied(SQLITE, &[]).unwrap(), Vec::<i64>::new());
        assert_eq!(
            check_applied(SQLITE, &known[..2]).unwrap(),
            Vec::<i64>::new()
        );
        // The next release's additive migrations: tolerated and named.
        let mut ahead = known.clone();
        ahead.extend([newest + 1, newest + 2]);
        assert_eq!(
            check_applied(SQLITE, &ahead).unwrap(),
            vec![newest + 1, newest + 2]
        );
        // Version 0 is older than the newest known and unknown: another branch.
        let mut odd = known.clone();
        odd.push(0);
        match check_applied(SQLITE, &odd) {
            Err(StoreError::UnknownMigration {
                version: 0,
                newest_known,
            }) => assert_eq!(newest_known, newest),
            other => panic!("{other:?}"),
        }
    }
}

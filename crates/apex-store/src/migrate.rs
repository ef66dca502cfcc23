//! The SQL under `migrations/`, embedded in the binary and applied by `Store::connect`.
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

pub(crate) async fn migrator(files: Embedded) -> Result<Migrator, sqlx::migrate::MigrateError> {
    Migrator::new(Source(files)).await
}

//! The store's operations, written once for both engines ([`Dialect`]).
//!
//! [`Engine`] holds the pools; the modules below hold its operations by
//! subject. Each runs the same statements in the same order on SQLite and
//! PostgreSQL; where an engine words a statement its own way the text comes
//! from the dialect.

mod jobs;
mod laps;
mod leases;
mod reports;
mod rows;
mod teams;
mod workers;

#[cfg(test)]
pub(crate) use leases::LEASE_SIGHTING_MS;

use std::ops::{Deref, DerefMut};

use sqlx::pool::PoolConnection;
use sqlx::{Arguments as _, Database, Encode, Pool, Transaction, Type};
use uuid::Uuid;

use crate::dialect::{encode_error, Column, Dialect, TxKind};
use crate::types::{JobId, LapId, LeaseId, TeamId, TokenId, WorkerId};
use crate::Result;

/// A store on one engine. SQLite has one writer connection and a read-only
/// pool beside it (the same single connection for an in-memory database);
/// PostgreSQL one pool that is both.
pub(crate) struct Engine<D: Dialect> {
    pub(crate) writer: Pool<D::DB>,
    pub(crate) reader: Pool<D::DB>,
}

impl<D: Dialect> Clone for Engine<D> {
    fn clone(&self) -> Self {
        Engine {
            writer: self.writer.clone(),
            reader: self.reader.clone(),
        }
    }
}

impl<D: Dialect> std::fmt::Debug for Engine<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Engine")
            .field("engine", &D::NAME)
            .field("writer", &self.writer)
            .field("reader", &self.reader)
            .finish()
    }
}

pub(crate) type Tx<D> = Transaction<'static, <D as Dialect>::DB>;
pub(crate) type Conn<D> = <<D as Dialect>::DB as Database>::Connection;

impl<D: Dialect> Engine<D> {
    /// A write transaction (see [`Dialect::begin`]).
    pub(crate) async fn begin(&self) -> Result<Tx<D>> {
        D::begin(&self.writer, TxKind::Write).await
    }

    /// A transaction for lease bookkeeping (see [`TxKind::Lease`]).
    pub(crate) async fn begin_lease(&self) -> Result<Tx<D>> {
        D::begin(&self.writer, TxKind::Lease).await
    }

    /// Where a write of one statement runs ([`Dialect::AUTOCOMMIT_ONE_STATEMENT`]).
    pub(crate) async fn begin_one(&self) -> Result<OneWrite<D>> {
        Ok(if D::AUTOCOMMIT_ONE_STATEMENT {
            OneWrite::Autocommit(self.writer.acquire().await?)
        } else {
            OneWrite::Tx(self.begin().await?)
        })
    }

    /// A read connection: several reads of one call share it.
    pub(crate) async fn read(&self) -> Result<PoolConnection<D::DB>> {
        Ok(self.reader.acquire().await?)
    }
}

/// A connection for one write statement: in a transaction, or autocommit.
pub(crate) enum OneWrite<D: Dialect> {
    Tx(Tx<D>),
    Autocommit(PoolConnection<D::DB>),
}

impl<D: Dialect> OneWrite<D> {
    /// Makes the write stick (a no-op in autocommit). Dropped without it,
    /// a transaction's write is rolled back.
    pub(crate) async fn commit(self) -> Result<()> {
        if let OneWrite::Tx(tx) = self {
            tx.commit().await?;
        }
        Ok(())
    }
}

impl<D: Dialect> Deref for OneWrite<D> {
    type Target = Conn<D>;
    fn deref(&self) -> &Conn<D> {
        match self {
            OneWrite::Tx(tx) => tx,
            OneWrite::Autocommit(c) => c,
        }
    }
}

impl<D: Dialect> DerefMut for OneWrite<D> {
    fn deref_mut(&mut self) -> &mut Conn<D> {
        match self {
            OneWrite::Tx(tx) => &mut *tx,
            OneWrite::Autocommit(c) => &mut *c,
        }
    }
}

/// The parameters of a statement with a batch, in order: scalars by
/// [`Args::bind`], the batch by [`Args::batch`].
pub(crate) struct Args<'q, D: Dialect>(pub(crate) <D::DB as Database>::Arguments<'q>);

impl<'q, D: Dialect> Args<'q, D> {
    pub(crate) fn new() -> Self {
        Args(Default::default())
    }

    pub(crate) fn bind<T: 'q + Encode<'q, D::DB> + Type<D::DB>>(
        mut self,
        value: T,
    ) -> Result<Self> {
        self.0.add(value).map_err(encode_error)?;
        Ok(self)
    }

    pub(crate) fn batch(mut self, columns: Vec<Column<'q>>) -> Result<Self> {
        D::batch(&mut self.0, columns)?;
        Ok(self)
    }
}

/// The store's typed ids, each a UUID underneath.
pub(crate) trait RawId: Copy {
    fn raw(self) -> Uuid;
}

macro_rules! raw_ids {
    ($($name:ty),*) => {
        $(impl RawId for $name {
            fn raw(self) -> Uuid {
                self.0
            }
        })*
    };
}
raw_ids!(TeamId, TokenId, JobId, LeaseId, WorkerId, LapId);

/// An id as `D` binds it.
pub(crate) fn id<D: Dialect>(id: impl RawId) -> D::Id {
    D::id(id.raw())
}

/// An id read back, as the typed id `T`.
pub(crate) fn typed<D: Dialect, T: From<Uuid>>(column: &str, stored: D::Id) -> Result<T> {
    D::uuid(column, stored).map(T::from)
}

/// A count as stored.
pub(crate) fn count(n: usize) -> i64 {
    i64::try_from(n).unwrap_or(i64::MAX)
}

/// `NotFound` for `what` when a statement changed no row.
pub(crate) fn found(rows: u64, what: &'static str) -> Result<()> {
    if rows == 0 {
        Err(crate::StoreError::NotFound { what })
    } else {
        Ok(())
    }
}

crate::dialect::shared_impl! {
    /// Runs `sql`, whose one parameter is an id; how many rows it changed.
    pub(crate) async fn exec_id(conn: &mut Conn<D>, sql: &str, id: impl RawId) -> Result<u64> {
        let done = sqlx::query(sql).bind(D::id(id.raw())).execute(&mut *conn).await?;
        Ok(D::rows_affected(&done))
    }

    /// Records that `worker` is alive at `now` (never moving its last sighting
    /// back); 0 when there is no such worker.
    pub(crate) async fn see_worker(conn: &mut Conn<D>, worker: WorkerId, now: i64) -> Result<u64> {
        let done = sqlx::query(D::SEE_WORKER).bind(now).bind(D::id(worker.0)).execute(&mut *conn).await?;
        Ok(D::rows_affected(&done))
    }
}

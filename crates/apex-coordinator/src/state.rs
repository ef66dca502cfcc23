//! The shared state of the request handlers.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use apex_store::{Store, TeamId, WorkerId};
use tokio::sync::watch;

use crate::config::Config;
use crate::driver::{DriverHandles, ProblemCache};

/// Cheap to clone: everything is shared.
#[derive(Clone)]
pub struct AppState {
    pub store: Store,
    pub config: Arc<Config>,
    /// The team of the admin token.
    pub admin_team: TeamId,
    pub problems: ProblemCache,
    pub driver: DriverHandles,
    /// Turns true when the server shuts down: long-polls return at once.
    pub shutdown: watch::Receiver<bool>,
    /// Problems each worker registered with (also found in the store after a
    /// restart).
    pub workers: Arc<Mutex<HashMap<WorkerId, Vec<String>>>>,
    /// Last sample of the evaluation counter, for evaluations per second.
    pub rate: Arc<Mutex<Option<(Instant, u64, f64)>>>,
    /// Serves lease requests together (see `dispatch.rs`).
    pub leases: crate::dispatch::LeaseDispatcher,
    /// Serves reports together on SQLite (see `dispatch.rs`).
    pub reports: crate::dispatch::ReportDispatcher,
    /// Simulated traces of the dashboard's solution figures.
    pub figures: crate::plots::FigureCache,
}

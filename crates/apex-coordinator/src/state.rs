//! The shared state of the request handlers.
//!
//! It holds values of the modules below the handlers (caches, slots,
//! dispatchers, the gatekeeper, the driver's handles) and none of the
//! handler modules' own types, so that those may all depend on it without
//! a cycle (the tidy test `module_imports_have_no_cycle` checks it).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use apex_store::{Store, TeamId, WorkerId, WorkerOwner};
use tokio::sync::watch;

use crate::auth::Gatekeeper;
use crate::caches::{BaselineCache, FigureCache, ObjectivesCache, ProblemCache};
use crate::config::Config;
use crate::dispatch::{LeaseDispatcher, ReportDispatcher};
use crate::driver::DriverHandles;
use crate::slots::{SetupSlots, StreamSlots};

/// What the handlers keep of a registered worker (also found in the store
/// after a restart).
#[derive(Clone, Debug)]
pub struct WorkerEntry {
    pub problems: Vec<String>,
    /// Who registered it; `None` for a worker registered before workers had
    /// owners (it must register again).
    pub owner: Option<WorkerOwner>,
    /// The version of what its evaluations return (see
    /// `apex_problems::EVALUATION_VERSION`).
    pub evaluation_version: u32,
}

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
    /// Registered workers by id.
    pub workers: Arc<Mutex<HashMap<WorkerId, WorkerEntry>>>,
    /// Serves lease requests together (see `dispatch.rs`).
    pub leases: LeaseDispatcher,
    /// Serves reports together on SQLite (see `dispatch.rs`).
    pub reports: ReportDispatcher,
    /// Simulated traces of the dashboard's solution figures.
    pub figures: FigureCache,
    /// Best objectives read off optimiser states (jobs of an older store).
    pub objectives: ObjectivesCache,
    /// Baseline section times and exit speeds by problem.
    pub baselines: BaselineCache,
    /// The brake on failed authentications, the memory of stored tokens.
    pub gate: Arc<Gatekeeper>,
    /// Event streams open per token.
    pub streams: StreamSlots,
    /// CPU-bound set-ups of submissions, a few at once.
    pub setups: SetupSlots,
    /// Wakes the lap driver (`laps.rs`).
    pub laps: Arc<tokio::sync::Notify>,
}

//! The coordinator's settings.

use std::time::Duration;

/// Everything `Application::build` needs. `Config::default()` is the
/// `apex serve` default; tests shorten the lease and the tick.
#[derive(Clone, Debug)]
pub struct Config {
    /// `sqlite://apex.db?mode=rwc`, `postgres://user@host/db`, …
    pub database_url: String,
    /// Address to listen on; port 0 picks a free port (tests).
    pub bind: String,
    /// The admin token (`APEX_ADMIN_TOKEN`); `None`: no built-in admin.
    pub admin_token: Option<String>,
    /// A fleet-wide worker token (`APEX_WORKER_TOKEN`): role `worker` of the
    /// admin team, so it serves every team's jobs. Lets a deployment hand
    /// workers a secret without an `apex token create` round trip.
    pub worker_token: Option<String>,
    /// How long a lease lasts unless a heartbeat extends it.
    pub lease_duration: Duration,
    /// How often workers are asked to heartbeat.
    pub heartbeat_interval: Duration,
    /// Period of the optimiser driver (lease expiry, advancing generations).
    pub driver_tick: Duration,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            database_url: "sqlite://apex.db?mode=rwc".into(),
            bind: "127.0.0.1:8080".into(),
            admin_token: None,
            worker_token: None,
            lease_duration: Duration::from_secs(60),
            heartbeat_interval: Duration::from_secs(10),
            driver_tick: Duration::from_millis(150),
        }
    }
}

impl Config {
    pub(crate) fn lease_ms(&self) -> i64 {
        i64::try_from(self.lease_duration.as_millis())
            .unwrap_or(apex_store::MAX_LEASE_MS)
            .clamp(1, apex_store::MAX_LEASE_MS)
    }

    pub(crate) fn heartbeat_ms(&self) -> u64 {
        u64::try_from(self.heartbeat_interval.as_millis()).unwrap_or(u64::MAX)
    }

    /// A worker counts as alive when seen within this window.
    pub(crate) fn alive_window_ms(&self) -> i64 {
        let hb = i64::try_from(self.heartbeat_interval.as_millis()).unwrap_or(i64::MAX / 4);
        hb.saturating_mul(3).max(self.lease_ms())
    }
}

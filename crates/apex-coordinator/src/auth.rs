//! Bearer tokens. The store keeps only their SHA-256; the admin token of
//! `APEX_ADMIN_TOKEN` is compared in the process and stands for the built-in
//! `admin` team; so is the fleet-wide worker token of `APEX_WORKER_TOKEN`
//! (role `worker` of the admin team).

use apex_proto::Role;
use apex_store::TeamId;
use axum::extract::FromRequestParts;
use axum::http::{header, request::Parts};

use crate::error::ApiError;
use crate::state::AppState;

/// Name of the team the admin token belongs to.
pub const ADMIN_TEAM: &str = "admin";

/// Who is calling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Caller {
    pub team: TeamId,
    pub role: Role,
    /// The `APEX_ADMIN_TOKEN` holder: may manage every team's tokens.
    pub super_admin: bool,
}

impl Caller {
    /// Viewer, submitter and admin may read jobs.
    pub fn require_viewer(&self) -> Result<(), ApiError> {
        match self.role {
            Role::Admin | Role::Submitter | Role::Viewer => Ok(()),
            Role::Worker => Err(ApiError::forbidden("a worker token cannot read jobs")),
        }
    }

    /// Submitter and admin may submit and steer jobs.
    pub fn require_submitter(&self) -> Result<(), ApiError> {
        match self.role {
            Role::Admin | Role::Submitter => Ok(()),
            r => Err(ApiError::forbidden(format!(
                "a {} token cannot submit or change jobs",
                role_name(r)
            ))),
        }
    }

    /// Workers (and admins) may lease and report.
    pub fn require_worker(&self) -> Result<(), ApiError> {
        match self.role {
            Role::Admin | Role::Worker => Ok(()),
            r => Err(ApiError::forbidden(format!(
                "a {} token cannot act as a worker",
                role_name(r)
            ))),
        }
    }

    pub fn require_admin(&self) -> Result<(), ApiError> {
        match self.role {
            Role::Admin => Ok(()),
            r => Err(ApiError::forbidden(format!(
                "a {} token cannot create tokens",
                role_name(r)
            ))),
        }
    }
}

pub fn role_name(r: Role) -> &'static str {
    match r {
        Role::Admin => "admin",
        Role::Submitter => "submitter",
        Role::Viewer => "viewer",
        Role::Worker => "worker",
    }
}

pub fn to_store_role(r: Role) -> apex_store::Role {
    match r {
        Role::Admin => apex_store::Role::Admin,
        Role::Submitter => apex_store::Role::Submitter,
        Role::Viewer => apex_store::Role::Viewer,
        Role::Worker => apex_store::Role::Worker,
    }
}

pub fn from_store_role(r: apex_store::Role) -> Role {
    match r {
        apex_store::Role::Admin => Role::Admin,
        apex_store::Role::Submitter => Role::Submitter,
        apex_store::Role::Viewer => Role::Viewer,
        apex_store::Role::Worker => Role::Worker,
    }
}

/// Equal length and bytes, in time independent of where they differ.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

impl FromRequestParts<AppState> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, state: &AppState) -> Result<Self, ApiError> {
        let header = parts.headers.get(header::AUTHORIZATION).ok_or_else(|| {
            ApiError::unauthorized("an `Authorization: Bearer <token>` header is required")
        })?;
        let secret = header
            .to_str()
            .ok()
            .and_then(|h| h.strip_prefix("Bearer "))
            .map(str::trim)
            .filter(|s| !s.is_empty() && s.len() <= 512)
            .ok_or_else(|| {
                ApiError::unauthorized("the Authorization header must be `Bearer <token>`")
            })?;
        if let Some(admin) = &state.config.admin_token {
            if constant_time_eq(admin.as_bytes(), secret.as_bytes()) {
                return Ok(Caller {
                    team: state.admin_team,
                    role: Role::Admin,
                    super_admin: true,
                });
            }
        }
        if let Some(worker) = &state.config.worker_token {
            if constant_time_eq(worker.as_bytes(), secret.as_bytes()) {
                return Ok(Caller {
                    team: state.admin_team,
                    role: Role::Worker,
                    super_admin: false,
                });
            }
        }
        match state.store.authenticate(secret).await? {
            Some(info) => Ok(Caller {
                team: info.team_id,
                role: from_store_role(info.role),
                super_admin: false,
            }),
            None => Err(ApiError::unauthorized("unknown or revoked token")),
        }
    }
}

//! The one error type of the HTTP layer: every refusal is an
//! `application/problem+json` body (RFC 9457). Client errors say what was
//! wrong; internal errors say nothing private (the cause goes to the log).

use apex_proto::ProblemDetails;
use apex_store::StoreError;
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

/// An error answer: status, problem kind (`/problems/{kind}`), title, detail.
#[derive(Debug, thiserror::Error)]
#[error("{title}: {detail}")]
pub struct ApiError {
    pub status: StatusCode,
    pub kind: &'static str,
    pub title: &'static str,
    pub detail: String,
    /// Sent as `Retry-After` [s] (429 and 503 answers).
    pub retry_after_s: Option<u64>,
    /// A refused limit: (name, current use, requested, maximum), sent as the
    /// problem's `limit`, `current`, `requested` and `maximum` members.
    pub limit: Option<(&'static str, u64, u64, u64)>,
}

impl ApiError {
    pub fn new(
        status: StatusCode,
        kind: &'static str,
        title: &'static str,
        detail: impl Into<String>,
    ) -> Self {
        ApiError {
            status,
            kind,
            title,
            detail: detail.into(),
            retry_after_s: None,
            limit: None,
        }
    }

    /// The same answer with `Retry-After: seconds`.
    pub fn retry_after(mut self, seconds: u64) -> Self {
        self.retry_after_s = Some(seconds.max(1));
        self
    }

    /// Too many requests of one kind (429), with `Retry-After`.
    pub fn too_many(kind: &'static str, detail: impl Into<String>, retry_after_s: u64) -> Self {
        Self::new(
            StatusCode::TOO_MANY_REQUESTS,
            kind,
            "Too many requests",
            detail,
        )
        .retry_after(retry_after_s)
    }

    /// Malformed JSON or a malformed request (400).
    pub fn bad_request(kind: &'static str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, kind, "Bad request", detail)
    }

    /// Well-formed but unacceptable input (422).
    pub fn invalid(kind: &'static str, detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            kind,
            "Unprocessable content",
            detail,
        )
    }

    pub fn not_found(what: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "not-found",
            "Not found",
            format!("{what} not found"),
        )
    }

    pub fn conflict(kind: &'static str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, kind, "Conflict", detail)
    }

    pub fn unauthorized(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNAUTHORIZED,
            "unauthorized",
            "Unauthorized",
            detail,
        )
    }

    pub fn forbidden(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::FORBIDDEN, "forbidden", "Forbidden", detail)
    }

    /// A fault of ours: logged with its cause, answered without it.
    pub fn internal(cause: &dyn std::fmt::Display) -> Self {
        tracing::error!(error = %cause, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal server error",
            "the coordinator could not complete the request; see its log",
        )
    }

    /// Try again later (503, `Retry-After: 5`).
    pub fn unavailable(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "unavailable",
            "Service unavailable",
            detail,
        )
        .retry_after(UNAVAILABLE_RETRY_AFTER_S)
    }

    /// The body as sent.
    pub fn details(&self) -> ProblemDetails {
        let mut p = ProblemDetails::new(
            format!("/problems/{}", self.kind),
            self.title,
            self.status.as_u16(),
            self.detail.clone(),
        );
        if let Some((limit, current, requested, maximum)) = self.limit {
            p.limit = Some(limit.to_owned());
            p.current = Some(current);
            p.requested = Some(requested);
            p.maximum = Some(maximum);
        }
        p
    }
}

/// `Retry-After` of a 503 [s].
pub const UNAVAILABLE_RETRY_AFTER_S: u64 = 5;

/// `Retry-After` of a 429 for a limit that passes with time (a job finishing).
const LIMIT_RETRY_AFTER_S: u64 = 30;

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound { what } => ApiError::not_found(what),
            StoreError::Conflict { what } => ApiError::conflict("conflict", what),
            StoreError::LeaseNotHeld => ApiError::conflict(
                "lease-not-held",
                "the lease is not held by this worker, or a reported candidate is not part of it",
            ),
            StoreError::LeaseExpired => ApiError::conflict(
                "lease-expired",
                "the lease has expired; its candidates went back to the queue and this report was not stored",
            ),
            StoreError::AlreadyReported => ApiError::conflict(
                "already-reported",
                "these results were already accepted under this lease; nothing was changed",
            ),
            e @ StoreError::InvalidTransition { .. } => {
                ApiError::conflict("invalid-transition", e.to_string())
            }
            e @ StoreError::GenerationIncomplete { .. } => {
                ApiError::conflict("generation-incomplete", e.to_string())
            }
            StoreError::InvalidInput(detail) => ApiError::invalid("invalid-input", detail),
            StoreError::LimitExceeded {
                limit,
                current,
                requested,
                maximum,
            } => {
                let refusal = StoreError::LimitExceeded {
                    limit,
                    current,
                    requested,
                    maximum,
                };
                let detail = format!(
                    "{refusal}; nothing was stored. {}",
                    if limit.passes_with_time() {
                        "Try again when some of the team's jobs have finished."
                    } else {
                        "Delete finished jobs or ask an admin to raise the limit (apex team set-limits)."
                    }
                );
                let mut answer = if limit.passes_with_time() {
                    ApiError::too_many("limit-exceeded", detail, LIMIT_RETRY_AFTER_S)
                } else {
                    ApiError::new(
                        StatusCode::FORBIDDEN,
                        "limit-exceeded",
                        "Forbidden",
                        detail,
                    )
                };
                answer.limit = Some((limit.as_str(), current, requested, maximum));
                answer
            }
            e if e.is_unavailable() => {
                tracing::warn!(error = %e, "the database is unavailable");
                ApiError::unavailable("the database is unavailable; try again later")
            }
            e if e.is_transient() => {
                tracing::warn!(error = %e, "transient database error");
                ApiError::unavailable("the database is busy; try again")
            }
            e => ApiError::internal(&e),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self.details()).unwrap_or_default();
        let mut response = (self.status, body).into_response();
        let headers = response.headers_mut();
        headers.insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/problem+json"),
        );
        // RFC 9110 §11.6.1: a 401 names the scheme it wants.
        if self.status == StatusCode::UNAUTHORIZED {
            headers.insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"apex\""),
            );
        }
        if let Some(s) = self.retry_after_s {
            headers.insert(header::RETRY_AFTER, HeaderValue::from(s));
        }
        response
    }
}

/// Short for `Result<T, ApiError>`.
pub type ApiResult<T> = Result<T, ApiError>;

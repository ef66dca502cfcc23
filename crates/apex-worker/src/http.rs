//! The coordinator as the worker sees it: a list of base URLs with fail-over,
//! JSON over HTTP, and answers sorted into "retry" and "refused".

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use apex_proto::ProblemDetails;
use serde::Serialize;

/// How a call to the coordinator went wrong.
#[derive(Debug)]
pub(crate) enum CallError {
    /// Unreachable, timed out, or a 5xx answer: worth retrying, maybe elsewhere.
    Transient(String),
    /// A 4xx answer: retrying the same request will not help.
    Refused { status: u16, detail: String },
}

impl std::fmt::Display for CallError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CallError::Transient(m) => write!(f, "{m}"),
            CallError::Refused { status, detail } => write!(f, "HTTP {status}: {detail}"),
        }
    }
}

/// A successful answer: its status and body.
pub(crate) struct Answer {
    pub status: u16,
    pub body: Vec<u8>,
}

impl Answer {
    pub(crate) fn json<T: serde::de::DeserializeOwned>(&self) -> Result<T, CallError> {
        serde_json::from_slice(&self.body).map_err(|e| {
            CallError::Transient(format!("the coordinator sent an unreadable answer: {e}"))
        })
    }
}

/// Normalises a coordinator address to the base of API v1
/// (`http://host:port` → `http://host:port/api/v1`).
pub fn api_base(url: &str) -> String {
    let trimmed = url.trim().trim_end_matches('/');
    let trimmed = trimmed.strip_suffix("/api/v1").unwrap_or(trimmed);
    let with_scheme = if trimmed.contains("://") {
        trimmed.to_string()
    } else {
        format!("http://{trimmed}")
    };
    format!("{with_scheme}/api/v1")
}

/// Shared by the worker's loop and its report tasks (hence the atomic index:
/// a fail-over by one is seen by all).
pub(crate) struct Coordinators {
    bases: Vec<String>,
    current: AtomicUsize,
    http: reqwest::Client,
    token: String,
}

impl Coordinators {
    pub(crate) fn new(urls: &[String], token: &str) -> Result<Self, String> {
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(5))
            .build()
            .map_err(|e| e.to_string())?;
        Ok(Coordinators {
            bases: urls.iter().map(|u| api_base(u)).collect(),
            current: AtomicUsize::new(0),
            http,
            token: token.to_string(),
        })
    }

    /// The coordinator currently spoken to.
    pub(crate) fn url(&self) -> &str {
        &self.bases[self.current.load(Ordering::Relaxed) % self.bases.len()]
    }

    /// Moves on to the next coordinator; `true` if there is another one.
    pub(crate) fn fail_over(&self) -> bool {
        if self.bases.len() < 2 {
            return false;
        }
        let n = self.bases.len();
        let _ = self
            .current
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |c| Some((c + 1) % n));
        true
    }

    /// DELETE `path` (under `/api/v1`); any 2xx is success.
    pub(crate) async fn delete(&self, path: &str, timeout: Duration) -> Result<u16, CallError> {
        let url = format!("{}{}", self.url(), path);
        let response = self
            .http
            .delete(&url)
            .bearer_auth(&self.token)
            .timeout(timeout)
            .send()
            .await
            .map_err(|e| CallError::Transient(format!("DELETE {url}: {}", describe(&e))))?;
        let status = response.status().as_u16();
        let bytes = response.bytes().await.unwrap_or_default();
        match status {
            200..=299 => Ok(status),
            400..=499 => Err(CallError::Refused {
                status,
                detail: problem_text(&bytes),
            }),
            _ => Err(CallError::Transient(format!(
                "DELETE {url}: HTTP {status}: {}",
                problem_text(&bytes)
            ))),
        }
    }

    /// POSTs a JSON body to `path` (under `/api/v1`).
    pub(crate) async fn post<B: Serialize>(
        &self,
        path: &str,
        body: &B,
        timeout: Duration,
    ) -> Result<Answer, CallError> {
        let url = format!("{}{}", self.url(), path);
        let response = self
            .http
            .post(&url)
            .bearer_auth(&self.token)
            .json(body)
            .timeout(timeout)
            .send()
            .await
            .map_err(|e| CallError::Transient(format!("POST {url}: {}", describe(&e))))?;
        let status = response.status().as_u16();
        let bytes = response
            .bytes()
            .await
            .map_err(|e| CallError::Transient(format!("POST {url}: reading the answer: {e}")))?;
        match status {
            200..=299 => Ok(Answer {
                status,
                body: bytes.to_vec(),
            }),
            400..=499 => Err(CallError::Refused {
                status,
                detail: problem_text(&bytes),
            }),
            _ => Err(CallError::Transient(format!(
                "POST {url}: HTTP {status}: {}",
                problem_text(&bytes)
            ))),
        }
    }
}

fn describe(e: &reqwest::Error) -> String {
    if e.is_timeout() {
        "timed out".into()
    } else if e.is_connect() {
        "cannot connect".into()
    } else {
        let mut s = e.to_string();
        let mut src = std::error::Error::source(e);
        while let Some(inner) = src {
            s.push_str(": ");
            s.push_str(&inner.to_string());
            src = inner.source();
        }
        s
    }
}

/// `title: detail` of a problem+json body, or the body's text (shortened).
pub(crate) fn problem_text(body: &[u8]) -> String {
    if let Ok(p) = serde_json::from_slice::<ProblemDetails>(body) {
        return format!("{}: {}", p.title, p.detail);
    }
    let text = String::from_utf8_lossy(body);
    let text = text.trim();
    if text.chars().count() > 200 {
        format!("{}…", text.chars().take(200).collect::<String>())
    } else {
        text.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bases_are_normalised() {
        assert_eq!(api_base("http://a:1"), "http://a:1/api/v1");
        assert_eq!(api_base("http://a:1/"), "http://a:1/api/v1");
        assert_eq!(api_base("http://a:1/api/v1/"), "http://a:1/api/v1");
        assert_eq!(api_base("a:1"), "http://a:1/api/v1");
    }
}

//! What one request may take of the coordinator's shared resources.
//!
//! * [`SetupSlots`]: CPU-bound set-ups run off the async threads, at most a
//!   few at once, each bounded in time. A submitted corner problem runs its
//!   baseline simulation before anything is stored; that must neither block
//!   the runtime nor, flooded, take every core.
//! * [`StreamSlots`]: event streams open per token. Each one polls the
//!   database every 250 ms; 400 of them took 18 % of a core.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::Semaphore;

use crate::auth::Credential;
use crate::error::ApiError;

/// At most `n` set-ups at once on the blocking pool, each given up on (503)
/// after the timeout, counted from when the request asked for a slot.
#[derive(Clone)]
pub struct SetupSlots {
    permits: Arc<Semaphore>,
    timeout: Duration,
}

impl SetupSlots {
    pub fn new(n: usize, timeout: Duration) -> SetupSlots {
        SetupSlots {
            permits: Arc::new(Semaphore::new(n.max(1))),
            timeout,
        }
    }

    /// Runs `f` on the blocking pool when a slot is free. A request that
    /// gives up leaves the work running to its end (it cannot be cut short)
    /// and its slot taken until then, so the bound holds.
    pub async fn run<T: Send + 'static>(
        &self,
        what: &str,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, ApiError> {
        let deadline = tokio::time::Instant::now() + self.timeout;
        let busy = || {
            ApiError::unavailable(format!(
                "{what} did not finish within {} s (the coordinator is busy, or it is too \
                 expensive); nothing was stored",
                self.timeout.as_secs_f64()
            ))
        };
        let permit = tokio::time::timeout_at(deadline, self.permits.clone().acquire_owned())
            .await
            .map_err(|_| busy())?
            .map_err(|e| ApiError::internal(&e))?;
        let task = tokio::task::spawn_blocking(move || {
            let _slot = permit;
            f()
        });
        match tokio::time::timeout_at(deadline, task).await {
            Ok(Ok(value)) => Ok(value),
            Ok(Err(e)) => Err(ApiError::internal(&e)),
            Err(_) => Err(busy()),
        }
    }
}

/// Open event streams per credential, at most `max` each.
#[derive(Clone)]
pub struct StreamSlots {
    open: Arc<Mutex<HashMap<Credential, usize>>>,
    max: usize,
}

/// One open stream; dropping it (the stream ended or the client left)
/// frees its place.
pub struct StreamSlot {
    open: Arc<Mutex<HashMap<Credential, usize>>>,
    credential: Credential,
}

impl StreamSlots {
    pub fn new(max: usize) -> StreamSlots {
        StreamSlots {
            open: Arc::default(),
            max: max.max(1),
        }
    }

    /// A place for one more stream of `credential`, or 429.
    pub fn take(&self, credential: Credential) -> Result<StreamSlot, ApiError> {
        let mut open = self
            .open
            .lock()
            .map_err(|_| ApiError::internal(&"the stream count is unusable"))?;
        let n = open.entry(credential).or_insert(0);
        if *n >= self.max {
            return Err(ApiError::too_many(
                "too-many-streams",
                format!(
                    "this token has {} event streams open, the most it may; close one first",
                    self.max
                ),
                5,
            ));
        }
        *n += 1;
        Ok(StreamSlot {
            open: self.open.clone(),
            credential,
        })
    }
}

impl Drop for StreamSlot {
    fn drop(&mut self) {
        if let Ok(mut open) = self.open.lock() {
            if let Some(n) = open.get_mut(&self.credential) {
                *n = n.saturating_sub(1);
                if *n == 0 {
                    open.remove(&self.credential);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_are_counted_per_credential_and_freed_on_drop() {
        let slots = StreamSlots::new(2);
        let a = Credential::AdminEnv;
        let b = Credential::WorkerEnv;
        let first = slots.take(a).unwrap();
        let _second = slots.take(a).unwrap();
        let refused = slots.take(a).err().expect("a third is refused");
        assert_eq!(refused.status.as_u16(), 429);
        assert!(refused.retry_after_s.is_some());
        let _other = slots.take(b).unwrap();
        drop(first);
        assert!(slots.take(a).is_ok());
    }

    #[tokio::test]
    async fn a_setup_that_takes_too_long_is_answered_503_and_keeps_its_slot() {
        let slots = SetupSlots::new(1, Duration::from_millis(50));
        let slow = slots
            .run("the set-up", || {
                std::thread::sleep(Duration::from_millis(300))
            })
            .await
            .expect_err("too slow");
        assert_eq!(slow.status.as_u16(), 503);
        assert!(slow.detail.contains("did not finish"), "{}", slow.detail);
        // Its work still holds the only slot: the next one waits and gives up.
        let waiting = slots.run("the next", || 1).await.expect_err("no slot");
        assert_eq!(waiting.status.as_u16(), 503);
        tokio::time::sleep(Duration::from_millis(400)).await;
        assert_eq!(slots.run("later", || 2).await.unwrap(), 2);
    }
}

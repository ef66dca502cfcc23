//! The leases a worker holds while their candidates wait in the evaluation
//! queue or run: what has come back of each, and when a lease is complete.
//!
//! A worker holds more than one lease when it asked for the next while the
//! last was still being evaluated (see the crate docs); the threads take
//! candidates from all of them in the order they came.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use apex_proto::ReportItem;
use uuid::Uuid;

use crate::eval::Finished;

/// One held lease.
struct Batch {
    lease_id: Uuid,
    worker_id: Uuid,
    /// Outcomes by position in the lease; `None` until it comes back, and for
    /// a candidate that was never started.
    results: Vec<Option<ReportItem>>,
    /// Outcomes back so far (started or not).
    outcomes: usize,
    /// Thread time of the evaluated candidates [s].
    seconds: f64,
    abort: Arc<AtomicBool>,
}

/// A lease all of whose candidates have come back.
pub(crate) struct Complete {
    pub lease_id: Uuid,
    /// The registration the lease was granted to.
    pub worker_id: Uuid,
    /// Candidates the lease held.
    pub leased: usize,
    /// The evaluated ones, in lease order.
    pub results: Vec<ReportItem>,
    /// Thread time per evaluated candidate [s], if any was evaluated.
    pub seconds_per_candidate: Option<f64>,
}

/// Every lease in hand, by the worker's own slot number.
pub(crate) struct Batches {
    next_slot: u64,
    held: BTreeMap<u64, Batch>,
    /// Candidates queued on the threads and not yet started, all leases
    /// together (the threads count them down as they start one).
    unstarted: Arc<AtomicUsize>,
}

impl Batches {
    pub(crate) fn new() -> Self {
        Batches {
            next_slot: 0,
            held: BTreeMap::new(),
            unstarted: Arc::new(AtomicUsize::new(0)),
        }
    }

    /// Takes a granted lease of `n` candidates into hand: its slot, abort
    /// flag and the queue counter its candidates count down.
    pub(crate) fn hold(
        &mut self,
        lease_id: Uuid,
        worker_id: Uuid,
        n: usize,
    ) -> (u64, Arc<AtomicBool>, Arc<AtomicUsize>) {
        let slot = self.next_slot;
        self.next_slot += 1;
        let abort = Arc::new(AtomicBool::new(false));
        self.held.insert(
            slot,
            Batch {
                lease_id,
                worker_id,
                results: vec![None; n],
                outcomes: 0,
                seconds: 0.0,
                abort: abort.clone(),
            },
        );
        self.unstarted.fetch_add(n, Ordering::Relaxed);
        (slot, abort, self.unstarted.clone())
    }

    /// Records one candidate's outcome; the lease once it is complete (it
    /// leaves the hand then). Outcomes of an abandoned lease are ignored.
    pub(crate) fn finish(&mut self, f: Finished) -> Option<Complete> {
        let batch = self.held.get_mut(&f.slot)?;
        if let Some(place) = batch.results.get_mut(f.index) {
            if f.item.is_some() {
                batch.seconds += f.seconds;
            }
            *place = f.item;
            batch.outcomes += 1;
        }
        if batch.outcomes < batch.results.len() {
            return None;
        }
        let batch = self.held.remove(&f.slot)?;
        let leased = batch.results.len();
        let results: Vec<ReportItem> = batch.results.into_iter().flatten().collect();
        let seconds_per_candidate =
            (!results.is_empty()).then(|| batch.seconds / results.len() as f64);
        Some(Complete {
            lease_id: batch.lease_id,
            worker_id: batch.worker_id,
            leased,
            results,
            seconds_per_candidate,
        })
    }

    /// Gives up a lease the coordinator no longer extends: its candidates
    /// not yet started are skipped, its results dropped. `false` if it was
    /// not in hand.
    pub(crate) fn abandon(&mut self, lease_id: Uuid) -> bool {
        let Some(slot) = self
            .held
            .iter()
            .find(|(_, b)| b.lease_id == lease_id)
            .map(|(s, _)| *s)
        else {
            return false;
        };
        if let Some(b) = self.held.remove(&slot) {
            b.abort.store(true, Ordering::Relaxed);
        }
        true
    }

    /// Stops every lease in hand from starting more candidates (shutdown
    /// past its grace period): each completes with what was done.
    pub(crate) fn abort_all(&self) {
        for b in self.held.values() {
            b.abort.store(true, Ordering::Relaxed);
        }
    }

    pub(crate) fn lease_ids(&self) -> Vec<Uuid> {
        self.held.values().map(|b| b.lease_id).collect()
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.held.is_empty()
    }

    /// Candidates of the leases in hand still waiting for a thread.
    pub(crate) fn unstarted(&self) -> usize {
        self.unstarted.load(Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use apex_opt::Evaluation;

    fn outcome(slot: u64, index: usize, evaluated: bool) -> Finished {
        Finished {
            slot,
            index,
            item: evaluated.then(|| ReportItem {
                job_id: Uuid::nil(),
                candidate_id: index as u64,
                evaluation: Evaluation::failed("test"),
            }),
            seconds: 0.5,
        }
    }

    #[test]
    fn a_lease_completes_when_every_candidate_is_back_in_lease_order() {
        let mut b = Batches::new();
        let (lease_a, lease_b, w) = (Uuid::new_v4(), Uuid::new_v4(), Uuid::new_v4());
        let (a, _, queue) = b.hold(lease_a, w, 3);
        let (c, _, _) = b.hold(lease_b, w, 1);
        assert_eq!(queue.load(Ordering::Relaxed), 4);
        assert!(b.finish(outcome(a, 2, true)).is_none());
        assert!(b.finish(outcome(a, 0, true)).is_none());
        let done = b.finish(outcome(c, 0, true)).expect("b is complete");
        assert_eq!(done.lease_id, lease_b);
        let done = b.finish(outcome(a, 1, false)).expect("a is complete");
        assert_eq!((done.lease_id, done.leased), (lease_a, 3));
        let ids: Vec<u64> = done.results.iter().map(|r| r.candidate_id).collect();
        assert_eq!(ids, vec![0, 2], "the unstarted one is left out");
        assert_eq!(done.seconds_per_candidate, Some(0.5));
        assert!(b.is_empty());
    }

    #[test]
    fn an_abandoned_lease_raises_its_flag_and_ignores_late_outcomes() {
        let mut b = Batches::new();
        let lease = Uuid::new_v4();
        let (slot, abort, _) = b.hold(lease, Uuid::new_v4(), 2);
        assert!(b.abandon(lease));
        assert!(abort.load(Ordering::Relaxed));
        assert!(!b.abandon(lease));
        assert!(b.finish(outcome(slot, 0, true)).is_none());
        assert!(b.finish(outcome(slot, 1, true)).is_none());
        assert!(b.lease_ids().is_empty());
    }
}

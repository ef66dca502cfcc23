//! Evaluating a leased batch: problems built once per (name, options) and
//! cached, candidates queued one by one on the worker's rayon pool.

use std::collections::HashMap;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use apex_opt::{Evaluation, Problem};
use apex_proto::{LeaseItem, ReportItem};
use tokio::sync::mpsc::UnboundedSender;

/// A built problem, or why it could not be built.
type Built = Result<Arc<dyn Problem>, String>;
type BuiltMap = HashMap<(String, String), Built>;

type BuildFn = dyn Fn(&str, &serde_json::Value) -> Result<Box<dyn Problem>, String> + Send + Sync;

/// The problems a worker can evaluate and how to build them.
///
/// [`Registry::builtin`] is `apex_problems` (the corner and the benchmarks);
/// [`Registry::custom`] lets an embedding program or a test bring its own.
#[derive(Clone)]
pub struct Registry {
    names: Vec<String>,
    build: Arc<BuildFn>,
}

impl std::fmt::Debug for Registry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Registry")
            .field("names", &self.names)
            .finish_non_exhaustive()
    }
}

impl Registry {
    /// The problems of `apex_problems`.
    pub fn builtin() -> Self {
        Registry {
            names: apex_problems::names()
                .into_iter()
                .map(String::from)
                .collect(),
            build: Arc::new(|name, options| {
                apex_problems::build(name, options).map_err(|e| e.to_string())
            }),
        }
    }

    /// A registry of the given names, built by `build`.
    pub fn custom(
        names: Vec<String>,
        build: impl Fn(&str, &serde_json::Value) -> Result<Box<dyn Problem>, String>
            + Send
            + Sync
            + 'static,
    ) -> Self {
        Registry {
            names,
            build: Arc::new(build),
        }
    }

    /// The problem names announced at registration.
    pub fn names(&self) -> &[String] {
        &self.names
    }
}

/// Built problems kept for the next batches. Building the corner runs a
/// baseline simulation, so a worker builds each (name, options) once.
/// A problem that failed to build is remembered too (as its error).
pub(crate) struct ProblemCache {
    registry: Registry,
    built: Mutex<BuiltMap>,
}

/// More distinct problems than this and the cache starts afresh.
const CACHE_LIMIT: usize = 64;

impl ProblemCache {
    pub(crate) fn new(registry: Registry) -> Self {
        ProblemCache {
            registry,
            built: Mutex::new(HashMap::new()),
        }
    }

    pub(crate) fn get(&self, name: &str, options: &serde_json::Value) -> Built {
        let key = (name.to_string(), options.to_string());
        if let Some(found) = self.lock().get(&key) {
            return found.clone();
        }
        // Built outside the lock: a batch builds its problems one after the other anyway.
        let built = match catch_unwind(AssertUnwindSafe(|| (self.registry.build)(name, options))) {
            Ok(Ok(p)) => Ok(Arc::from(p)),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(format!("building problem `{name}` panicked")),
        };
        let mut map = self.lock();
        if map.len() >= CACHE_LIMIT {
            map.clear();
        }
        map.insert(key, built.clone());
        built
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, BuiltMap> {
        self.built
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// Evaluates one candidate; never panics (a panic or a malformed vector is a
/// failed evaluation).
pub(crate) fn evaluate_one(problem: &dyn Problem, x: &[f64]) -> Evaluation {
    let n = problem.spec().variables.len();
    if x.len() != n {
        return Evaluation::failed(format!(
            "decision vector has {} values, problem `{}` has {n} variables",
            x.len(),
            problem.name()
        ));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Evaluation::failed(format!("decision variable {i} is not a finite number"));
    }
    match catch_unwind(AssertUnwindSafe(|| problem.evaluate(x))) {
        Ok(e) => e,
        Err(_) => Evaluation::failed("the evaluation panicked"),
    }
}

/// One candidate's outcome, sent back from the evaluation threads.
pub(crate) struct Finished {
    /// The worker's own number of the lease the candidate came with.
    pub slot: u64,
    /// Its position in that lease.
    pub index: usize,
    /// `None`: not started, because its lease was aborted first.
    pub item: Option<ReportItem>,
    /// Thread time it took [s].
    pub seconds: f64,
}

/// Queues a leased batch on `pool`, candidate after candidate in lease
/// order (rayon's FIFO spawn), each sending its [`Finished`] to `done`.
/// The threads take the next queued candidate as soon as they are free,
/// whichever lease it came with: a thread never waits for the rest of a
/// batch, nor for the network. Candidates not yet started when `abort` is
/// raised come back as `None`; `unstarted` counts those still queued (the
/// caller adds the batch's size to it before queueing it).
pub(crate) fn queue_batch(
    pool: &rayon::ThreadPool,
    cache: Arc<ProblemCache>,
    slot: u64,
    items: Vec<LeaseItem>,
    abort: Arc<AtomicBool>,
    unstarted: Arc<AtomicUsize>,
    done: UnboundedSender<Finished>,
) {
    pool.spawn_fifo(move || {
        // Each distinct problem built once (on an evaluation thread: the
        // corner's build runs a baseline simulation).
        let mut built: HashMap<(String, String), Arc<Built>> = HashMap::new();
        for (index, item) in items.into_iter().enumerate() {
            let key = (item.problem.name.clone(), item.problem.options.to_string());
            let problem = built
                .entry(key)
                .or_insert_with(|| Arc::new(cache.get(&item.problem.name, &item.problem.options)))
                .clone();
            let (abort, unstarted, done) = (abort.clone(), unstarted.clone(), done.clone());
            rayon::spawn_fifo(move || {
                unstarted.fetch_sub(1, Ordering::Relaxed);
                if abort.load(Ordering::Relaxed) {
                    let _ = done.send(Finished {
                        slot,
                        index,
                        item: None,
                        seconds: 0.0,
                    });
                    return;
                }
                let started = Instant::now();
                let evaluation = match problem.as_ref() {
                    Ok(p) => evaluate_one(p.as_ref(), &item.x),
                    Err(e) => Evaluation::failed(format!("cannot build the problem: {e}")),
                };
                let _ = done.send(Finished {
                    slot,
                    index,
                    item: Some(ReportItem {
                        job_id: item.job_id,
                        candidate_id: item.candidate_id,
                        evaluation,
                    }),
                    seconds: started.elapsed().as_secs_f64(),
                });
            });
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use apex_proto::ProblemRef;
    use uuid::Uuid;

    fn item(name: &str, x: Vec<f64>, id: u64) -> LeaseItem {
        LeaseItem {
            job_id: Uuid::nil(),
            candidate_id: id,
            generation: 0,
            problem: ProblemRef {
                name: name.into(),
                options: serde_json::Value::Null,
            },
            x,
        }
    }

    /// Queues `items` as one batch and collects its outcomes in lease order.
    fn evaluate(items: &[LeaseItem], abort: bool) -> Vec<Option<ReportItem>> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let cache = Arc::new(ProblemCache::new(Registry::builtin()));
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let unstarted = Arc::new(AtomicUsize::new(items.len()));
        let abort = Arc::new(AtomicBool::new(abort));
        queue_batch(
            &pool,
            cache,
            7,
            items.to_vec(),
            abort,
            unstarted.clone(),
            tx,
        );
        let mut out: Vec<Option<ReportItem>> = vec![None; items.len()];
        for _ in 0..items.len() {
            let f = rx.blocking_recv().expect("every candidate answers");
            assert_eq!(f.slot, 7);
            out[f.index] = f.item;
        }
        assert_eq!(unstarted.load(Ordering::Relaxed), 0);
        out
    }

    #[test]
    fn batch_matches_direct_evaluation_and_bad_input_fails_cleanly() {
        let zdt1 = apex_problems::build("zdt1", &serde_json::Value::Null).unwrap();
        let n = zdt1.spec().variables.len();
        let x: Vec<f64> = (0..n).map(|i| i as f64 / n as f64).collect();
        let items = vec![
            item("zdt1", x.clone(), 1),
            item("zdt1", vec![0.5], 2),
            item("no-such-problem", x.clone(), 3),
            item("zdt1", vec![f64::NAN; n], 4),
        ];
        let out: Vec<ReportItem> = evaluate(&items, false).into_iter().flatten().collect();
        assert_eq!(out.len(), 4);
        assert_eq!(out[0].candidate_id, 1);
        assert_eq!(out[0].evaluation, zdt1.evaluate(&x));
        for r in &out[1..] {
            assert!(r.evaluation.failure.is_some(), "{r:?}");
            assert!(r.evaluation.violation.is_infinite());
        }
        assert!(evaluate(&items, true).iter().all(Option::is_none));
    }
}

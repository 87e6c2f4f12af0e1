//! Parallelism across spectral lines.
//!
//! Lines are independent, so the batch is cut into contiguous ranges of
//! lines, one rayon task each; a task allocates its workspace once and runs
//! faer sequentially (`Par::Seq`) on every line of its range: nested
//! parallelism on small matrices only costs. Every line is computed by the
//! same sequential code whatever the thread count, so results do not depend
//! on it.
//!
//! Errors: the first offending line wins (the smallest line index), so the
//! message does not depend on scheduling either.

use crate::error::{FbsError, Result};
use rayon::prelude::*;
use std::ops::Range;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// The most worker threads a call may ask for (more is an error at the
/// Python boundary, and clamped here).
pub const MAX_THREADS: usize = 256;

/// How many pools of different sizes are kept alive at once: a program that
/// asks for many different counts does not accumulate threads.
const KEPT_POOLS: usize = 4;

/// A kept pool and its size.
type Kept = (usize, Arc<rayon::ThreadPool>);

/// A rayon pool with exactly `threads` workers (at most [`MAX_THREADS`]),
/// reused by every call with that count; the least recently used of more
/// than `KEPT_POOLS` pools is dropped (its threads end with its last use).
pub fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>> {
    static POOLS: OnceLock<Mutex<Vec<Kept>>> = OnceLock::new();
    let threads = threads.clamp(1, MAX_THREADS);
    let mut pools = POOLS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(i) = pools.iter().position(|(n, _)| *n == threads) {
        let entry = pools.remove(i);
        let p = entry.1.clone();
        pools.push(entry); // most recently used last
        return Ok(p);
    }
    if pools.len() >= KEPT_POOLS {
        pools.remove(0);
    }
    let p = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fbsfast-{i}"))
            .build()
            .map_err(|e| {
                FbsError::invalid(
                    "threads",
                    format!("= {threads}: cannot start the worker threads ({e})"),
                )
            })?,
    );
    pools.push((threads, p.clone()));
    Ok(p)
}

/// The number of logical cores available to this process (read once: the
/// standard library reads the cgroup limits on every call).
pub fn available_threads() -> usize {
    static CORES: OnceLock<usize> = OnceLock::new();
    *CORES.get_or_init(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
}

/// The smallest-line error seen by any task.
struct FirstError {
    line: AtomicUsize,
    error: Mutex<Option<(usize, FbsError)>>,
}

impl FirstError {
    fn new() -> Self {
        Self {
            line: AtomicUsize::new(usize::MAX),
            error: Mutex::new(None),
        }
    }
    /// Lines after an already failed one need not be computed.
    fn skip(&self, line: usize) -> bool {
        line > self.line.load(Ordering::Relaxed)
    }
    fn record(&self, line: usize, e: FbsError) {
        self.line.fetch_min(line, Ordering::Relaxed);
        let mut slot = self.error.lock().unwrap_or_else(|e| e.into_inner());
        match &*slot {
            Some((l, _)) if *l <= line => {}
            _ => *slot = Some((line, e)),
        }
    }
    fn into_result(self) -> Result<()> {
        match self.error.into_inner().unwrap_or_else(|e| e.into_inner()) {
            Some((_, e)) => Err(e),
            None => Ok(()),
        }
    }
}

/// Run `per_line(workspace, line)` for every line in `0..n_lines` on a pool
/// of `threads` workers. `init` builds one workspace per task; it is called
/// once before any line is computed, so that a workspace too large for the
/// machine fails fast with [`FbsError::Memory`] and no work done.
pub fn for_each_line<W, I, F>(n_lines: usize, threads: usize, init: I, per_line: F) -> Result<()>
where
    W: Send,
    I: Fn() -> Result<W> + Sync,
    F: Fn(&mut W, usize) -> Result<()> + Sync,
{
    if n_lines == 0 {
        return Ok(());
    }
    // the first task's workspace, built here: its size is every task's
    let mut first_work = Some(init()?);
    let first_work = Mutex::new(first_work.take());
    let first = FirstError::new();
    let threads = threads.clamp(1, MAX_THREADS);
    let run_range = |range: Range<usize>| {
        let reuse = first_work.lock().unwrap_or_else(|e| e.into_inner()).take();
        let mut work = match reuse.map(Ok).unwrap_or_else(&init) {
            Ok(w) => w,
            Err(e) => {
                first.record(range.start, e);
                return;
            }
        };
        for line in range {
            if first.skip(line) {
                return;
            }
            if let Err(e) = per_line(&mut work, line) {
                first.record(line, e);
                return;
            }
        }
    };
    if threads == 1 {
        run_range(0..n_lines);
    } else {
        // A few ranges per worker balance uneven lines (SVD iterations vary)
        // while keeping workspace set-up negligible.
        let n_tasks = threads.saturating_mul(4).min(n_lines);
        let per_task = n_lines.div_ceil(n_tasks);
        pool(threads)?.install(|| {
            (0..n_lines.div_ceil(per_task))
                .into_par_iter()
                .for_each(|t| {
                    run_range(t * per_task..((t + 1) * per_task).min(n_lines));
                })
        });
    }
    first.into_result()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn visits_every_line_once() {
        for threads in [1, 2, 3] {
            let hits: Vec<AtomicUsize> = (0..101).map(|_| AtomicUsize::new(0)).collect();
            for_each_line(
                101,
                threads,
                || Ok(()),
                |_, k| {
                    hits[k].fetch_add(1, Ordering::Relaxed);
                    Ok(())
                },
            )
            .unwrap();
            assert!(hits.iter().all(|h| h.load(Ordering::Relaxed) == 1));
        }
    }

    #[test]
    fn reports_the_first_failing_line() {
        for threads in [1, 2, 4] {
            let r = for_each_line(
                200,
                threads,
                || Ok(()),
                |_, k| {
                    if k % 37 == 36 {
                        Err(FbsError::NoConvergence { line: k })
                    } else {
                        Ok(())
                    }
                },
            );
            assert_eq!(r, Err(FbsError::NoConvergence { line: 36 }));
        }
    }
}

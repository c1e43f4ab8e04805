//! Thread pools: the one place that builds one. A simulation keeps its pool for
//! its life; a coarse-graining call builds one for the call. `None` everywhere
//! means rayon's global pool, sized by `RAYON_NUM_THREADS` (default: all cores).
//! Imports only the error type.

use std::sync::Arc;

use rayon::ThreadPool;

use crate::error::{Error, Result};
use crate::invalid;

/// A pool of `threads` threads, or `None` for rayon's global pool.
pub fn build(threads: Option<usize>) -> Result<Option<Arc<ThreadPool>>> {
    match threads {
        None => Ok(None),
        Some(0) => Err(invalid!("threads = 0: expected at least 1 (or None for RAYON_NUM_THREADS, default all cores)")),
        Some(t) => rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .map(|p| Some(Arc::new(p)))
            .map_err(|e| Error::ThreadPool(format!("threads = {t}: cannot start a thread pool ({e})"))),
    }
}

/// Runs `f` on `pool`, or on rayon's global pool if none.
pub fn install<R: Send>(pool: &Option<Arc<ThreadPool>>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None => f(),
    }
}

/// Runs `f` on a thread of `pool` (of rayon's global pool if none), so that the
/// parallel loops inside it start from a thread of the pool: handed from an outside
/// thread, each loop would wake the pool and put the caller to sleep and back, some
/// tens of microseconds a loop, and a step has three. A run of many steps enters
/// once. Which thread runs `f` changes no result.
pub fn enter<R: Send>(pool: &Option<Arc<ThreadPool>>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(p) => p.install(f),
        None if rayon::current_thread_index().is_some() => f(),
        None => rayon::join(f, || ()).0,
    }
}

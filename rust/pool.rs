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

//! Thread pools by requested thread count. The library never touches rayon's global pool (the
//! host may own it); callers that go through the C ABI or the CLI get a pool cached per count.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use rayon::ThreadPool;

use crate::error::{Error, Result};

/// Most worker threads a caller may ask for (the C ABI's LM_MAX_THREADS).
pub const MAX_THREADS: usize = 1024;

/// Runs `f` on a pool of `num_threads` workers (0 = all cores, at most `MAX_THREADS`). Pools
/// are created once per count and reused, so repeated calls do not spawn threads.
pub fn with_threads<T: Send>(num_threads: usize, f: impl FnOnce() -> T + Send) -> Result<T> {
    if num_threads > MAX_THREADS {
        return Err(Error::InvalidArgument(format!("num_threads {num_threads} exceeds {MAX_THREADS}")));
    }
    let n = if num_threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        num_threads
    };
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<ThreadPool>>>> = OnceLock::new();
    let pool = {
        let mut pools = POOLS.get_or_init(Default::default).lock().unwrap_or_else(|e| e.into_inner());
        match pools.get(&n) {
            Some(p) => p.clone(),
            None => {
                let p = rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .thread_name(|i| format!("layermesh-{i}"))
                    .build()
                    .map_err(|e| Error::InvalidArgument(format!("cannot start {n} threads: {e}")))?;
                let p = Arc::new(p);
                pools.insert(n, p.clone());
                p
            }
        }
    };
    Ok(pool.install(f))
}

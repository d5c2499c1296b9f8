//! Worker threads: the rayon pools occufit runs its parallel work in, with the stack that nested
//! parallel work needs.
//!
//! A comparison's step fits its structures at once, each structure its trials, each trial's
//! search its particles and starts: parallel loops three deep. A rayon worker that waits for an
//! inner loop runs other queued jobs on top of its own stack meanwhile, so the stack a worker
//! needs grows with the jobs outstanding, not with one fit's depth. rayon's default (2 MiB) is
//! what a single fit needs with room to spare; every pool here gets [`WORKER_STACK_BYTES`]
//! (address space only: pages a thread never touches cost no memory).

use crate::error::{Error, Result};

/// The stack of every worker thread occufit starts, bytes (64 MiB).
pub const WORKER_STACK_BYTES: usize = 64 << 20;

/// A pool of `n` workers (at least one).
///
/// Errors: the threads cannot be started.
pub fn pool(n: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(n.max(1))
        .stack_size(WORKER_STACK_BYTES)
        .build()
        .map_err(|e| Error::Invalid(format!("cannot start {n} threads: {e}")))
}

/// `f` in a pool of `threads` workers, or in the current pool (rayon's global one, or the pool
/// `f`'s caller runs in) for `None`.
///
/// Errors: the threads cannot be started.
pub fn install<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        Some(n) => Ok(pool(n)?.install(f)),
        None => Ok(f()),
    }
}

/// Give rayon's global pool (one worker per core) [`WORKER_STACK_BYTES`] of stack. The CLI and
/// the Python module call it before any parallel work; once the global pool exists (rayon
/// starts it on first use) it stays as it is, and so does a library user's own choice.
pub fn init_global() {
    // An error means the global pool was already built: nothing to do.
    let _ = rayon::ThreadPoolBuilder::new().stack_size(WORKER_STACK_BYTES).build_global();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recursion that needs more than rayon's default 2 MiB runs in a worker of [`pool`].
    #[test]
    fn workers_have_the_stack_nested_work_needs() {
        fn deep(n: usize) -> u64 {
            // About 4 KiB of frame per level that the optimiser cannot drop.
            let mut buf = [0u8; 4096];
            buf[n % 4096] = n as u8;
            let v = std::hint::black_box(&buf)[(n * 7) % 4096] as u64;
            if n == 0 {
                v
            } else {
                v + deep(n - 1)
            }
        }
        // 2,000 levels of 4 KiB: 8 MiB, four times rayon's default.
        let got = install(Some(2), || rayon::join(|| deep(2000), || deep(10)).0).unwrap();
        assert_eq!(got, deep_on_big_thread(2000));
        fn deep_on_big_thread(n: usize) -> u64 {
            std::thread::Builder::new().stack_size(WORKER_STACK_BYTES).spawn(move || deep(n)).unwrap().join().unwrap()
        }
        assert!(matches!(install(None, || 7), Ok(7)));
    }
}

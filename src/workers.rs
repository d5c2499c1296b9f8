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
/// `f`'s caller runs in) for `None`. A caller already on a worker of a pool of `threads`
/// workers runs `f` in place: the parallel work nested in a comparison's step (its structures,
/// their trials, each trial's search) shares the step's pool rather than start a pool of that
/// many more threads per structure (the results are the same: no result depends on the
/// thread count).
///
/// Errors: the threads cannot be started.
pub fn install<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match threads {
        Some(n) if !in_pool_of(n) => Ok(pool(n)?.install(f)),
        _ => Ok(f()),
    }
}

/// Whether the calling thread is a worker of a rayon pool of `n` workers (at least one).
fn in_pool_of(n: usize) -> bool {
    rayon::current_thread_index().is_some() && rayon::current_num_threads() == n.max(1)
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

    /// A nested `install` of the size of the pool it runs in stays in that pool (no new
    /// threads); another size gets a pool of its own.
    #[test]
    fn a_nested_install_of_the_same_size_runs_in_place() {
        let outer = pool(3).unwrap();
        let (same, other) = outer.install(|| {
            let me = std::thread::current().id();
            let same = install(Some(3), || (std::thread::current().id() == me, rayon::current_num_threads())).unwrap();
            let other = install(Some(2), || (std::thread::current().id() == me, rayon::current_num_threads())).unwrap();
            (same, other)
        });
        assert_eq!(same, (true, 3));
        assert_eq!(other, (false, 2));
        // Outside any pool, a pool of the size asked.
        assert_eq!(install(Some(3), rayon::current_num_threads).unwrap(), 3);
        assert!(rayon::current_thread_index().is_none());
    }
}

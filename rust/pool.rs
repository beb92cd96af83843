//! Thread pools that survive `fork`.
//!
//! A process forked while a rayon pool exists keeps the pool's state but none of its threads:
//! the child's first parallel call waits forever for workers that are not there (Python's
//! `ProcessPoolExecutor` forks by default on Linux). Every parallel call of the core therefore
//! runs in a pool from here, never in rayon's global pool: [`Pool`] remembers the fork
//! generation its threads were started in, and a process that has forked since (counted by a
//! `pthread_atfork` child handler) starts new threads on first use. The old pool's memory is
//! leaked in the child, not dropped: its locks may have been held by threads that no longer
//! exist.

use crate::error::{CoreError, CoreResult};
use rayon::ThreadPool;
use std::sync::atomic::{AtomicPtr, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, Once};

/// Forks this process has gone through (as a child), since the core was loaded.
static GENERATION: AtomicU64 = AtomicU64::new(0);

#[cfg(unix)]
extern "C" fn forked_child() {
    // Async-signal-safe: one atomic add.
    GENERATION.fetch_add(1, Ordering::SeqCst);
}

/// Installs the fork handler once.
fn watch_forks() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        #[cfg(unix)]
        {
            extern "C" {
                fn pthread_atfork(
                    prepare: Option<extern "C" fn()>,
                    parent: Option<extern "C" fn()>,
                    child: Option<extern "C" fn()>,
                ) -> std::ffi::c_int;
            }
            // SAFETY: the declaration matches POSIX's `int pthread_atfork(void (*)(void),
            // void (*)(void), void (*)(void))`: `Option<extern "C" fn()>` has the layout of a
            // nullable C function pointer, and null is allowed for each handler. The child
            // handler is a plain function, so it lives as long as the program, and it does one
            // atomic add, which is async-signal-safe, as a handler run in the child of a
            // multithreaded fork must be. A failure (ENOMEM) installs nothing; that is
            // reported by the return value, ignored here, and is not unsound.
            unsafe {
                pthread_atfork(None, None, Some(forked_child));
            }
        }
    });
}

/// The current fork generation.
pub fn generation() -> u64 {
    watch_forks();
    GENERATION.load(Ordering::SeqCst)
}

fn build(threads: Option<usize>) -> CoreResult<ThreadPool> {
    let mut b = rayon::ThreadPoolBuilder::new();
    if let Some(t) = threads {
        if t == 0 {
            return Err(CoreError::invalid("threads", "must be >= 1 (or unset for all cores)"));
        }
        b = b.num_threads(t);
    }
    b.build().map_err(|e| {
        let t = threads.map_or_else(|| "the default".to_string(), |t| t.to_string());
        CoreError::invalid("threads", format!("cannot start {t} threads: {e}"))
    })
}

/// The default pool (one thread per core), shared by everything that does not ask for a
/// thread count; rebuilt after a fork.
fn shared() -> CoreResult<Arc<ThreadPool>> {
    struct Slot {
        generation: u64,
        pool: Arc<ThreadPool>,
    }
    static SHARED: AtomicPtr<Slot> = AtomicPtr::new(std::ptr::null_mut());
    let generation = generation();
    loop {
        let now = SHARED.load(Ordering::Acquire);
        // SAFETY: `now` is null or a pointer that `Box::into_raw` made below and the
        // exchange published; a published slot is never freed (a replaced one is leaked), so
        // it stays valid for the rest of the program. This Acquire load pairs with the AcqRel
        // exchange that published it, so its fields are initialised here, and it is only
        // read (`&Slot`), never written, after publication.
        if let Some(slot) = unsafe { now.as_ref() } {
            if slot.generation == generation {
                return Ok(slot.pool.clone());
            }
        }
        let fresh = Box::into_raw(Box::new(Slot { generation, pool: Arc::new(build(None)?) }));
        match SHARED.compare_exchange(now, fresh, Ordering::AcqRel, Ordering::Acquire) {
            // The replaced slot (a parent's, before a fork) is leaked on purpose.
            Ok(_) => {}
            // SAFETY: `fresh` comes from `Box::into_raw` just above and the failed exchange
            // did not store it, so no other thread has seen it: this is its only owner, and
            // it is turned back into a box and freed exactly once.
            Err(_) => drop(unsafe { Box::from_raw(fresh) }),
        }
    }
}

/// A pool's threads and the fork generation they were started in.
type Started = (u64, Arc<ThreadPool>);

/// A thread pool of a given size (or the shared default), started on first use and again in a
/// forked child.
#[derive(Debug, Clone)]
pub struct Pool {
    threads: Option<usize>,
    /// The pool started for this process's fork generation; clones share it.
    own: Arc<Mutex<Option<Started>>>,
}

impl Pool {
    /// A pool of `threads` threads (`None`: the shared pool of one per core); checks the count.
    pub fn new(threads: Option<usize>) -> CoreResult<Pool> {
        if threads == Some(0) {
            return Err(CoreError::invalid("threads", "must be >= 1 (or unset for all cores)"));
        }
        Ok(Pool { threads, own: Arc::default() })
    }

    /// The thread count asked for (`None`: one per core).
    pub fn threads(&self) -> Option<usize> {
        self.threads
    }

    /// The rayon pool to run in, started now if this process has none of its own yet.
    pub fn get(&self) -> CoreResult<Arc<ThreadPool>> {
        let Some(t) = self.threads else { return shared() };
        let generation = generation();
        let mut own = self.own.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((g, pool)) = own.as_ref() {
            if *g == generation {
                return Ok(pool.clone());
            }
        }
        if let Some(old) = own.take() {
            // Started before a fork: its threads are gone, its locks may be held.
            std::mem::forget(old);
        }
        let pool = Arc::new(build(Some(t))?);
        *own = Some((generation, pool.clone()));
        Ok(pool)
    }

    /// Runs `op` in this pool.
    pub fn install<T: Send>(&self, op: impl FnOnce() -> T + Send) -> CoreResult<T> {
        Ok(self.get()?.install(op))
    }

    /// Runs `op(true)` in this pool when `parallel`, from outside any pool; `op(parallel)`
    /// where the caller is (already on a pool's thread, or serial); `op(false)` if the threads
    /// cannot be started (results are the same bits on any thread count).
    pub fn run<T: Send>(&self, parallel: bool, op: impl FnOnce(bool) -> T + Send) -> T {
        if !parallel || rayon::current_thread_index().is_some() {
            return op(parallel);
        }
        match self.get() {
            Ok(pool) => pool.install(|| op(true)),
            Err(_) => op(false),
        }
    }

    /// Threads the pool runs (without starting it: the count asked for or the core count).
    pub fn current_num_threads(&self) -> usize {
        self.threads.unwrap_or_else(cores)
    }
}

/// Cores of this machine (1 if unknown).
pub fn cores() -> usize {
    static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
    *CORES.get_or_init(|| std::thread::available_parallelism().map_or(1, |c| c.get()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn pools_run_work_and_keep_their_size() {
        let p = Pool::new(Some(3)).unwrap();
        assert_eq!(p.install(rayon::current_num_threads).unwrap(), 3);
        let sum: u64 = p.install(|| (0..10_000u64).into_par_iter().sum()).unwrap();
        assert_eq!(sum, 49_995_000);
        // The same threads on the next call.
        assert!(Arc::ptr_eq(&p.get().unwrap(), &p.get().unwrap()));
        assert!(Arc::ptr_eq(&shared().unwrap(), &shared().unwrap()));
        assert!(matches!(Pool::new(Some(0)), Err(CoreError::Invalid { .. })));
    }

    #[test]
    fn a_new_generation_starts_new_threads() {
        let p = Pool::new(Some(2)).unwrap();
        let before = p.get().unwrap();
        let shared_before = shared().unwrap();
        // As the fork handler does in a child.
        forked_child();
        let after = p.get().unwrap();
        assert!(!Arc::ptr_eq(&before, &after));
        assert!(!Arc::ptr_eq(&shared_before, &shared().unwrap()));
        assert_eq!(after.install(|| (0..100u32).into_par_iter().map(|v| v as u64).sum::<u64>()), 4950);
    }
}

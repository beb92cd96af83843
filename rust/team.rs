//! A team of threads that steps a run together: the pieces of the sorted storage's team
//! (`sim::sorted`), and their unsafe parts, in one place with their own tests.
//!
//! A fork-join per step has the pool's idle threads fall asleep between steps, and every step
//! then waits for them to wake up (tens of microseconds on a virtual machine). A team instead
//! takes every thread of the current rayon pool for the whole run ([`broadcast`]); its threads
//! meet at a [`SpinBarrier`] between phases, and between two barriers each value they share is
//! accessed either by one thread ([`Exclusive::get`]) or read by all ([`Exclusive::read`]);
//! arrays they write at once are [`Shared`], each thread at its own indices.
//!
//! The rules that make this sound are the callers' (each unsafe function says its own); what
//! this module guarantees is the barrier's: everything a thread did before a
//! [`SpinBarrier::wait`] is visible to every thread after it, and a thread that panics makes
//! the others panic at their next wait instead of waiting for it forever.

use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Runs `work(k)` on every thread `k` of the current rayon pool at once, with `barrier` (made
/// for that many threads) aborted if one of them panics (the panic then reaches the caller).
pub(crate) fn broadcast(barrier: &SpinBarrier, work: impl Fn(usize) + Sync) {
    assert_eq!(barrier.threads, rayon::current_num_threads(), "a barrier for every thread of the pool");
    rayon::broadcast(|ctx| {
        // A thread that panics stops the others at their next barrier instead of leaving
        // them waiting for it.
        let guard = Abort(barrier);
        work(ctx.index());
        std::mem::forget(guard);
    });
}

/// A counter in a cache line of its own (its thread updates it chunk by chunk, the others
/// rarely).
#[repr(align(128))]
pub(crate) struct Cursor(AtomicUsize);

impl Cursor {
    /// A cursor at `at`.
    pub fn new(at: usize) -> Self {
        Cursor(AtomicUsize::new(at))
    }

    /// The next value (each value is taken by one thread only).
    #[inline(always)]
    pub fn take(&self) -> usize {
        self.0.fetch_add(1, Ordering::Relaxed)
    }

    /// Puts the cursor back at `at` (between barriers, before anyone takes from it again).
    pub fn reset(&self, at: usize) {
        self.0.store(at, Ordering::Relaxed);
    }
}

/// A value that threads take turns at, exclusively, as their barriers order them.
pub(crate) struct Exclusive<T>(UnsafeCell<T>);

// SAFETY: `Exclusive` hands out `&mut T` only under `get`'s contract (no other thread touches
// the value until a barrier, which orders the accesses), and `&T` to several threads only
// under `read`'s, which asks `T: Sync`. The value moves between threads, hence `T: Send`.
unsafe impl<T: Send> Sync for Exclusive<T> {}

impl<T> Exclusive<T> {
    /// Wraps `v`.
    pub fn new(v: T) -> Self {
        Exclusive(UnsafeCell::new(v))
    }

    /// The value, to change.
    ///
    /// # Safety
    /// No other thread accesses the value until this thread next passes a barrier, and this
    /// thread holds no other reference to it meanwhile.
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn get(&self) -> &mut T {
        // SAFETY: the access is exclusive (the caller's word).
        unsafe { &mut *self.0.get() }
    }

    /// The value, to read.
    ///
    /// # Safety
    /// No thread writes the value until this thread next passes a barrier (`T` is then read
    /// by several threads at once: it must be `Sync`).
    pub unsafe fn read(&self) -> &T
    where
        T: Sync,
    {
        // SAFETY: nobody writes while the reference lives (the caller's word).
        unsafe { &*self.0.get() }
    }
}

/// A barrier for threads that each have a core: they spin while they wait (then yield, in
/// case they share one), so that none falls asleep between two steps.
pub(crate) struct SpinBarrier {
    threads: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
    aborted: AtomicBool,
}

impl SpinBarrier {
    /// A barrier for `threads` threads.
    pub fn new(threads: usize) -> Self {
        SpinBarrier { threads, arrived: 0.into(), generation: 0.into(), aborted: false.into() }
    }

    /// Waits until every thread has called `wait` as often as this one (everything each did
    /// before is then visible to all: the last to arrive releases the generation that the
    /// others acquire); panics if a thread panicked instead.
    pub fn wait(&self) {
        use Ordering::{AcqRel, Acquire, Relaxed, Release};
        let generation = self.generation.load(Acquire);
        if self.arrived.fetch_add(1, AcqRel) + 1 == self.threads {
            self.arrived.store(0, Relaxed);
            self.generation.fetch_add(1, Release);
            return;
        }
        let mut spins = 0u32;
        while self.generation.load(Acquire) == generation {
            assert!(!self.aborted.load(Relaxed), "another thread of the team panicked");
            if spins < 1 << 12 {
                spins += 1;
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }
}

/// Marks its barrier aborted when dropped (by a panic: it is forgotten otherwise).
struct Abort<'a>(&'a SpinBarrier);

impl Drop for Abort<'_> {
    fn drop(&mut self) {
        self.0.aborted.store(true, Ordering::Relaxed);
    }
}

/// An array that several threads write at disjoint indices.
#[derive(Debug)]
pub(crate) struct Shared<T>(*mut T);

impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Shared<T> {}

// SAFETY: a `Shared` is a pointer; every access through it is an unsafe method whose contract
// keeps threads to disjoint elements (or to reading elements nobody writes).
unsafe impl<T> Send for Shared<T> {}
// SAFETY: as for `Send`.
unsafe impl<T> Sync for Shared<T> {}

impl<T> Shared<T> {
    /// The array that starts at `p`.
    pub fn new(p: *mut T) -> Self {
        Shared(p)
    }

    /// No array (for a `Shared` that is never accessed).
    pub const NONE: Self = Shared(std::ptr::null_mut());

    /// Writes element `i`.
    ///
    /// # Safety
    /// `i` is within the array, and no other thread accesses element `i` meanwhile.
    #[inline(always)]
    pub unsafe fn write(&self, i: usize, v: T) {
        // SAFETY: in bounds and exclusive (the caller's word).
        unsafe { *self.0.add(i) = v };
    }

    /// Elements `0..n`, to read.
    ///
    /// # Safety
    /// The array holds `n` elements, which no thread writes while the slice lives.
    #[inline(always)]
    pub unsafe fn slice<'a>(&self, n: usize) -> &'a [T] {
        // SAFETY: in bounds and unwritten (the caller's word).
        unsafe { std::slice::from_raw_parts(self.0, n) }
    }

    /// Elements `at..at + n`, to change.
    ///
    /// # Safety
    /// The array holds them, and no other thread accesses them while the slice lives.
    #[inline(always)]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn slice_mut<'a>(&self, at: usize, n: usize) -> &'a mut [T] {
        // SAFETY: in bounds and exclusive (the caller's word).
        unsafe { std::slice::from_raw_parts_mut(self.0.add(at), n) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rounds of the phase test (fewer under Miri, which runs some 10^4 times slower).
    const ROUNDS: usize = if cfg!(miri) { 20 } else { 2000 };

    fn pool(threads: usize) -> rayon::ThreadPool {
        rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap()
    }

    #[test]
    fn every_thread_sees_what_the_others_did_before_the_barrier() {
        for threads in if cfg!(miri) { vec![1, 3] } else { vec![1, 2, 3, 5] } {
            let slots: Vec<AtomicUsize> = (0..threads).map(|_| 0.into()).collect();
            let leader_total = Exclusive::new(0usize);
            let barrier = SpinBarrier::new(threads);
            pool(threads).install(|| {
                broadcast(&barrier, |k| {
                    for round in 1..=ROUNDS {
                        slots[k].store(round * (k + 1), Ordering::Relaxed);
                        barrier.wait();
                        let sum: usize = slots.iter().map(|s| s.load(Ordering::Relaxed)).sum();
                        assert_eq!(sum, round * threads * (threads + 1) / 2, "round {round}");
                        if k == 0 {
                            // SAFETY: the leader alone between these two barriers.
                            unsafe { *leader_total.get() += sum };
                        }
                        barrier.wait();
                        // SAFETY: nobody writes it until the next round's first barrier.
                        let seen = unsafe { *leader_total.read() };
                        assert_eq!(seen, threads * (threads + 1) / 2 * round * (round + 1) / 2);
                        barrier.wait();
                    }
                });
            });
        }
    }

    #[test]
    fn a_panic_on_one_thread_stops_the_team_instead_of_hanging_it() {
        let threads = 3;
        let barrier = SpinBarrier::new(threads);
        let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pool(threads).install(|| {
                broadcast(&barrier, |k| {
                    for round in 0..100 {
                        if k == 1 && round == 10 {
                            panic!("thread 1 fails");
                        }
                        barrier.wait();
                    }
                })
            })
        }));
        assert!(out.is_err());
    }

    #[test]
    fn threads_write_disjoint_parts_of_a_shared_array() {
        let (threads, n) = (4, if cfg!(miri) { 1000 } else { 10_000 });
        let mut v = vec![0usize; n];
        let cursor = Cursor::new(0);
        let shared = Shared::new(v.as_mut_ptr());
        let barrier = SpinBarrier::new(threads);
        pool(threads).install(|| {
            broadcast(&barrier, |_| loop {
                // Chunks of 100 taken from the cursor: each chunk by one thread only.
                let c = cursor.take();
                if c * 100 >= n {
                    break;
                }
                // SAFETY: chunk c is this thread's alone, within the array.
                let part = unsafe { shared.slice_mut(c * 100, 100) };
                for (j, e) in part.iter_mut().enumerate() {
                    *e = c * 100 + j + 1;
                }
            })
        });
        assert!(v.iter().enumerate().all(|(i, &e)| e == i + 1));
        cursor.reset(3);
        assert_eq!(cursor.take(), 3);
    }
}

//! A persistent pool of worker threads, one per core beside the caller's: a job is split into
//! parts, the calling thread runs part 0 and parked (or briefly spinning) workers the rest.
//! Nothing is spawned per job, and idle workers spin for at most [`SPIN`] before they park,
//! so they do not hold a core after the work (rayon's workers, spinning after a join, were
//! measured to slow the single-threaded work that followed).
//!
//! One job runs at a time: a job started while the pool is busy (from inside a part, or from
//! another thread) runs all its parts on its calling thread, one after the other.
//!
//! ```
//! use std::sync::atomic::{AtomicUsize, Ordering};
//! let sum = AtomicUsize::new(0);
//! gbac_gemm::pool::run(4, &|part| {
//!     sum.fetch_add(part + 1, Ordering::Relaxed);
//! });
//! assert_eq!(sum.into_inner(), 1 + 2 + 3 + 4);
//! ```

use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex, OnceLock, TryLockError};
use std::time::{Duration, Instant};

/// How long an idle worker (or a caller waiting for its workers) spins before it parks.
pub const SPIN: Duration = Duration::from_micros(50);

/// The parts a [`Parallelism::Pool`](crate::Parallelism::Pool) product is split into: the
/// machine's cores (`std::thread::available_parallelism`), or `GBAC_GEMM_THREADS` from the
/// environment when it is set (read once).
///
/// # Panics
/// When `GBAC_GEMM_THREADS` is set to anything but a positive integer.
///
/// ```
/// assert!(gbac_gemm::pool::threads() >= 1);
/// ```
pub fn threads() -> usize {
    static THREADS: OnceLock<usize> = OnceLock::new();
    *THREADS.get_or_init(|| match std::env::var("GBAC_GEMM_THREADS") {
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(n) if n >= 1 => n,
            _ => panic!(
                "gbac-gemm: GBAC_GEMM_THREADS={v:?} is not a positive integer; set it to the \
                 number of threads a product may use (1 for the calling thread alone), or \
                 unset it to use every core"
            ),
        },
        Err(_) => std::thread::available_parallelism().map_or(1, |n| n.get()),
    })
}

/// A job's function with its lifetime erased; valid while the job's caller waits in [`run`].
#[derive(Clone, Copy)]
struct JobRef(*const (dyn Fn(usize) + Sync + 'static));
// SAFETY: the pointee is `Sync`, and `run` does not return before every part has finished.
unsafe impl Send for JobRef {}

struct State {
    job: Option<(JobRef, usize)>,
    generation: u64,
}

struct Pool {
    /// Held by the one job running.
    busy: Mutex<()>,
    state: Mutex<State>,
    wake: Condvar,
    done: Condvar,
    /// Mirrors `state.generation`, for workers that spin.
    generation: AtomicU64,
    /// Parts of the current job not finished yet (beside the caller's).
    remaining: AtomicUsize,
    panicked: AtomicBool,
    workers: usize,
}

fn pool() -> &'static Pool {
    static POOL: OnceLock<&'static Pool> = OnceLock::new();
    POOL.get_or_init(|| {
        let workers = threads() - 1;
        let pool: &'static Pool = Box::leak(Box::new(Pool {
            busy: Mutex::new(()),
            state: Mutex::new(State {
                job: None,
                generation: 0,
            }),
            wake: Condvar::new(),
            done: Condvar::new(),
            generation: AtomicU64::new(0),
            remaining: AtomicUsize::new(0),
            panicked: AtomicBool::new(false),
            workers,
        }));
        for index in 1..=workers {
            std::thread::Builder::new()
                .name(format!("gbac-gemm-{index}"))
                .spawn(move || worker(pool, index))
                .expect("gbac-gemm: could not start a pool worker thread");
        }
        pool
    })
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn worker(pool: &'static Pool, index: usize) {
    let mut seen = 0u64;
    loop {
        // Spin a little for the next job, then park.
        let start = Instant::now();
        while pool.generation.load(Ordering::Acquire) == seen && start.elapsed() < SPIN {
            for _ in 0..64 {
                std::hint::spin_loop();
            }
        }
        let (job, parts) = {
            let mut state = lock(&pool.state);
            while state.generation == seen {
                state = pool.wake.wait(state).unwrap_or_else(|e| e.into_inner());
            }
            seen = state.generation;
            match state.job {
                Some(job) => job,
                None => continue,
            }
        };
        if index < parts {
            // SAFETY: the caller of `run` waits for this part before the function goes away.
            let f = unsafe { &*job.0 };
            if catch_unwind(AssertUnwindSafe(|| f(index))).is_err() {
                pool.panicked.store(true, Ordering::Relaxed);
            }
            if pool.remaining.fetch_sub(1, Ordering::AcqRel) == 1 {
                let _state = lock(&pool.state);
                pool.done.notify_all();
            }
        }
    }
}

/// Runs `f(0)`, ..., `f(parts - 1)` and returns when all have finished: part 0 on the calling
/// thread, the others on the pool's workers (beyond the workers' number, and whenever the
/// pool is busy, on the calling thread in turn). A panic in any part is raised again here,
/// after every part has finished.
pub fn run(parts: usize, f: &(dyn Fn(usize) + Sync)) {
    if parts <= 1 {
        if parts == 1 {
            f(0);
        }
        return;
    }
    let pool = pool();
    let guard = match pool.busy.try_lock() {
        Ok(g) => Some(g),
        Err(TryLockError::Poisoned(e)) => Some(e.into_inner()),
        Err(TryLockError::WouldBlock) => None,
    };
    let Some(_guard) = guard.filter(|_| pool.workers > 0) else {
        (0..parts).for_each(f);
        return;
    };
    let pooled = parts.min(pool.workers + 1);
    // SAFETY: only the lifetime is erased; this function does not return (nor unwind)
    // before every worker's part has finished, and workers touch the job only then.
    let job = JobRef(unsafe {
        std::mem::transmute::<*const (dyn Fn(usize) + Sync + '_), *const (dyn Fn(usize) + Sync)>(
            f as *const _,
        )
    });
    pool.panicked.store(false, Ordering::Relaxed);
    pool.remaining.store(pooled - 1, Ordering::Release);
    {
        let mut state = lock(&pool.state);
        state.job = Some((job, pooled));
        state.generation += 1;
        pool.generation.store(state.generation, Ordering::Release);
        pool.wake.notify_all();
    }
    let mine = catch_unwind(AssertUnwindSafe(|| {
        f(0);
        (pooled..parts).for_each(f);
    }));
    let start = Instant::now();
    while pool.remaining.load(Ordering::Acquire) != 0 && start.elapsed() < SPIN {
        std::hint::spin_loop();
    }
    {
        let mut state = lock(&pool.state);
        while pool.remaining.load(Ordering::Acquire) != 0 {
            state = pool.done.wait(state).unwrap_or_else(|e| e.into_inner());
        }
        state.job = None;
    }
    if let Err(payload) = mine {
        resume_unwind(payload);
    }
    if pool.panicked.load(Ordering::Relaxed) {
        panic!("gbac-gemm: a part of a pool job panicked on a worker thread");
    }
}

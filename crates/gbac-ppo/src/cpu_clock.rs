//! This process's CPU time, for the learner's average cores during an update
//! ([`Metrics::update_cores`](crate::Metrics::update_cores)).

/// CPU seconds this process's threads have run (user and system), or `None` where the
/// platform is not one where it is read (Linux, Android, Apple's: `CLOCK_PROCESS_CPUTIME_ID`).
pub(crate) fn process_seconds() -> Option<f64> {
    #[cfg(any(target_os = "linux", target_os = "android", target_vendor = "apple"))]
    {
        Some(seconds(rustix::time::ClockId::ProcessCPUTime))
    }
    #[cfg(not(any(target_os = "linux", target_os = "android", target_vendor = "apple")))]
    {
        None
    }
}

/// The reading of `clock` in seconds.
#[cfg(any(target_os = "linux", target_os = "android", target_vendor = "apple"))]
fn seconds(clock: rustix::time::ClockId) -> f64 {
    let t = rustix::time::clock_gettime(clock);
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// Average cores busy since `start` ([`process_seconds`] then) over `wall_s` seconds of
/// wall time; `None` without a clock or an empty interval.
pub(crate) fn cores_since(start: Option<f64>, wall_s: f64) -> Option<f64> {
    let (start, now) = (start?, process_seconds()?);
    (wall_s > 0.0).then(|| (now - start).max(0.0) / wall_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CPU seconds of the calling thread alone.
    #[cfg(target_os = "linux")]
    fn thread_seconds() -> f64 {
        seconds(rustix::time::ClockId::ThreadCPUTime)
    }

    /// The process clock counts every thread's CPU time, not the calling thread's alone:
    /// over two threads that each burn 0.1 CPU seconds (by their own thread clocks), it
    /// advances by at least both. CPU time, unlike wall time, does not depend on how busy
    /// the machine is, so the check holds beside other tests and other processes.
    #[test]
    #[cfg(target_os = "linux")]
    fn the_process_clock_counts_every_thread() {
        let burn = || {
            let t0 = thread_seconds();
            let mut x = 1.0f64;
            while thread_seconds() - t0 < 0.1 {
                for _ in 0..10_000 {
                    x = std::hint::black_box(x * 1.000_000_1 + 1e-9);
                }
            }
            thread_seconds() - t0
        };
        let start = process_seconds().unwrap();
        let (spawned, own) = std::thread::scope(|s| {
            let spawned = s.spawn(burn);
            let own = burn();
            (spawned.join().unwrap(), own)
        });
        let counted = process_seconds().unwrap() - start;
        assert!(spawned >= 0.1 && own >= 0.1, "{spawned} and {own}");
        assert!(
            counted >= (spawned + own) * 0.999,
            "the process clock counted {counted} s of two threads' {spawned} + {own} s"
        );
    }

    #[test]
    #[cfg(target_os = "linux")]
    fn cores_are_cpu_seconds_over_wall_seconds() {
        let start = process_seconds();
        let t0 = thread_seconds();
        while thread_seconds() - t0 < 0.05 {
            std::hint::black_box(t0);
        }
        // At least this thread's 0.05 CPU seconds over a wall time of 0.1 s.
        let cores = cores_since(start, 0.1).unwrap();
        assert!(cores >= 0.5 * 0.999, "{cores}");
    }

    #[test]
    fn no_interval_is_no_figure() {
        assert_eq!(cores_since(Some(1.0), 0.0), None);
        assert_eq!(cores_since(None, 1.0), None);
    }
}

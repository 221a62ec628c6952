//! This process's CPU time, for the learner's average cores during an update
//! ([`Metrics::update_cores`](crate::Metrics::update_cores)).

/// CPU seconds this process's threads have run (user and system), or `None` where the
/// platform is not one where it is read (Linux, Android, Apple's: `CLOCK_PROCESS_CPUTIME_ID`).
pub(crate) fn process_seconds() -> Option<f64> {
    #[cfg(any(target_os = "linux", target_os = "android", target_vendor = "apple"))]
    {
        let t = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
        Some(t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9)
    }
    #[cfg(not(any(target_os = "linux", target_os = "android", target_vendor = "apple")))]
    {
        None
    }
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

    #[test]
    #[cfg(target_os = "linux")]
    fn two_busy_threads_count_as_about_two_cores() {
        let busy = || {
            let t0 = std::time::Instant::now();
            let mut x = 1.0f64;
            while t0.elapsed().as_millis() < 200 {
                x = std::hint::black_box(x * 1.000_000_1 + 1e-9);
            }
            x
        };
        let start = process_seconds();
        let t0 = std::time::Instant::now();
        let one = cores_since(start, {
            busy();
            t0.elapsed().as_secs_f64()
        })
        .unwrap();
        let start = process_seconds();
        let t0 = std::time::Instant::now();
        std::thread::scope(|s| {
            s.spawn(busy);
            busy();
        });
        let two = cores_since(start, t0.elapsed().as_secs_f64()).unwrap();
        // One busy thread runs on at most one core; two run on more than one whenever the
        // machine has a second core to give them (a loaded machine may not).
        assert!(
            one > 0.2,
            "a busy thread counted as {one} cores: the clock did not move"
        );
        assert!(one <= 1.05, "one thread counted as {one} cores");
        assert!(two >= one * 0.9, "two threads {two} < one {one}");
        assert!(two <= 2.05, "two threads counted as {two} cores");
    }

    #[test]
    fn no_interval_is_no_figure() {
        assert_eq!(cores_since(Some(1.0), 0.0), None);
        assert_eq!(cores_since(None, 1.0), None);
    }
}

//! How the trainer reports progress and checkpoints, and what it says at a run's end.

use gbac_networks::summary::thousands;

/// How the trainer reports progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ProgressMode {
    /// A progress bar when stdout is a terminal, plain lines on stdout otherwise.
    #[default]
    Auto,
    /// Plain lines on stdout (one per update at most every 5 s, and the last).
    Lines,
    /// Nothing.
    Silent,
}

/// How often the trainer writes `latest.ckpt` during a call to [`Trainer::train_until`](super::Trainer::train_until). It
/// is always written at the end of the call and when a stop request ends it; `best.ckpt` on a
/// new best 100-episode average, at most once per this interval too (a newer best inside
/// the interval is written with the next checkpoint, at the end or on a stop).
///
/// The default, every 5 minutes, bounds what a run writes: GBAC's Pong checkpoint is 22 MB,
/// so at most ~0.15 MB/s (about 0.5 GB an hour, ~90 checkpoints), where writing every update
/// (every ~1 s) wrote ~20 MB/s, 320 GB over a 15M-step run; a crash loses at most 5 minutes.
///
/// ```
/// use gbac_ppo::CheckpointEvery;
///
/// assert_eq!("10".parse::<CheckpointEvery>().unwrap(), CheckpointEvery::Updates(10));
/// assert_eq!("90s".parse::<CheckpointEvery>().unwrap(), CheckpointEvery::Seconds(90.0));
/// assert_eq!("5m".parse::<CheckpointEvery>().unwrap(), CheckpointEvery::default());
/// assert!("0".parse::<CheckpointEvery>().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CheckpointEvery {
    /// Every this many updates (1: every update).
    Updates(u64),
    /// When at least this many seconds have passed since the last one.
    Seconds(f64),
}

impl Default for CheckpointEvery {
    fn default() -> Self {
        Self::Seconds(300.0)
    }
}

impl std::fmt::Display for CheckpointEvery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Updates(n) => write!(f, "{n}"),
            Self::Seconds(s) => write!(f, "{s}s"),
        }
    }
}

impl std::str::FromStr for CheckpointEvery {
    type Err = String;

    /// `N` updates, or a duration: `Ns`, `Nm`, `Nh`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "checkpoint interval `{s}`: give updates (`10`) or a positive duration (`90s`, \
                 `5m`, `1h`)"
            )
        };
        let t = s.trim();
        if let Ok(n) = t.parse::<u64>() {
            return if n > 0 {
                Ok(Self::Updates(n))
            } else {
                Err(bad())
            };
        }
        let (num, unit) = t.split_at(t.len().saturating_sub(1));
        let scale = match unit {
            "s" => 1.0,
            "m" => 60.0,
            "h" => 3600.0,
            _ => return Err(bad()),
        };
        match num.parse::<f64>() {
            Ok(v) if v > 0.0 && v.is_finite() => Ok(Self::Seconds(v * scale)),
            _ => Err(bad()),
        }
    }
}

/// How a call to [`Trainer::train`](super::Trainer::train) ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    /// Updates done in total.
    pub updates: u64,
    /// Environment steps done in total.
    pub global_step: u64,
    /// Episodes finished in total.
    pub episodes: u64,
    /// Mean return of the last 100 episodes.
    pub avg_return_last_100: Option<f64>,
    /// Best such mean during the run.
    pub best_avg_return: Option<f64>,
    /// Whether a stop request ended it early.
    pub interrupted: bool,
    /// Seconds of training in total (earlier runs of a resumed run included).
    pub elapsed_s: f64,
}

impl std::fmt::Display for TrainSummary {
    /// One human line: what was trained, in how long, and how it ended.
    ///
    /// ```
    /// let summary = gbac_ppo::TrainSummary {
    ///     updates: 977,
    ///     global_step: 1_000_448,
    ///     episodes: 1_075,
    ///     avg_return_last_100: Some(-20.2),
    ///     best_avg_return: Some(-19.99),
    ///     interrupted: false,
    ///     elapsed_s: 2_596.4,
    /// };
    /// assert_eq!(
    ///     summary.to_string(),
    ///     "trained 1,000,448 steps (977 updates, 1,075 episodes) in 43m 16s, 385 steps/s; \
    ///      last 100 episodes -20.20, best -19.99"
    /// );
    /// ```
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let avg = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        write!(
            f,
            "{} {} steps ({} updates, {} episodes) in {}, {:.0} steps/s; last 100 episodes {}, \
             best {}",
            if self.interrupted {
                "stopped after"
            } else {
                "trained"
            },
            thousands(self.global_step as usize),
            thousands(self.updates as usize),
            thousands(self.episodes as usize),
            duration(self.elapsed_s),
            self.global_step as f64 / self.elapsed_s.max(1e-9),
            avg(self.avg_return_last_100),
            avg(self.best_avg_return),
        )
    }
}

/// Seconds as `2h 05m`, `43m 16s` or `9s`.
pub(super) fn duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    match (s / 3600, s % 3600 / 60, s % 60) {
        (0, 0, s) => format!("{s}s"),
        (0, m, s) => format!("{m}m {s:02}s"),
        (h, m, _) => format!("{h}h {m:02}m"),
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn durations_read_as_hours_minutes_seconds() {
        assert_eq!(super::duration(9.4), "9s");
        assert_eq!(super::duration(2_596.4), "43m 16s");
        assert_eq!(super::duration(12_304.0), "3h 25m");
    }
}

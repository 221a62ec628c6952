//! SIGINT and SIGTERM during training (the runner's): stop after the current update, with a
//! checkpoint.

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::{Arc, Mutex};

use super::Result;

/// The trainer a signal stops: set once per process, pointed at each run in turn.
static CURRENT_STOP: Mutex<Option<Arc<AtomicBool>>> = Mutex::new(None);
static HANDLER: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
/// The signal that stopped the last run (0: none).
static STOPPED_BY: AtomicI32 = AtomicI32::new(0);

/// The signal (`SIGINT` 2, `SIGTERM` 15) that stopped the last run of this process, if one
/// did. A program that trains exits with `128 + signal` then (130, 143), as shells expect
/// of a process a signal ended; the examples' [`cli::main`](super::cli::main) does.
pub fn stopped_by_signal() -> Option<i32> {
    match STOPPED_BY.load(Ordering::SeqCst) {
        0 => None,
        sig => Some(sig),
    }
}

pub(crate) fn signal_name(sig: i32) -> &'static str {
    match sig {
        signal_hook::consts::SIGINT => "SIGINT (Ctrl-C)",
        signal_hook::consts::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}

/// While alive, SIGINT (Ctrl-C) and SIGTERM (what schedulers such as Slurm send before they
/// kill a job) ask this trainer to stop after its current update, with a checkpoint; a second
/// signal stops the process at once. Outside training a signal ends the process as usual.
pub(super) struct StopGuard;

impl StopGuard {
    pub(super) fn install(stop: Arc<AtomicBool>) -> Result<Self> {
        HANDLER
            .get_or_init(|| {
                use signal_hook::consts::{SIGINT, SIGTERM};
                let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])
                    .map_err(|e| format!("cannot handle SIGINT/SIGTERM: {e}"))?;
                std::thread::Builder::new()
                    .name("gbac-signals".into())
                    .spawn(move || {
                        for sig in signals.forever() {
                            let current = CURRENT_STOP
                                .lock()
                                .unwrap_or_else(|p| p.into_inner())
                                .clone();
                            match current {
                                Some(stop) if !stop.load(Ordering::SeqCst) => {
                                    STOPPED_BY.store(sig, Ordering::SeqCst);
                                    eprintln!(
                                        "\n{} received: stopping after this update with a \
                                         checkpoint (send it again to stop at once)...",
                                        signal_name(sig)
                                    );
                                    stop.store(true, Ordering::SeqCst);
                                }
                                Some(_) => {
                                    eprintln!(
                                        "\n{} again: stopping now, without waiting for the \
                                         update (the last checkpoint stays)",
                                        signal_name(sig)
                                    );
                                    std::process::exit(128 + sig);
                                }
                                None => std::process::exit(128 + sig),
                            }
                        }
                    })
                    .map(|_| ())
                    .map_err(|e| format!("cannot start the signal thread: {e}"))
            })
            .clone()?;
        STOPPED_BY.store(0, Ordering::SeqCst);
        *CURRENT_STOP.lock().unwrap_or_else(|p| p.into_inner()) = Some(stop);
        Ok(Self)
    }
}

impl Drop for StopGuard {
    fn drop(&mut self) {
        *CURRENT_STOP.lock().unwrap_or_else(|p| p.into_inner()) = None;
    }
}

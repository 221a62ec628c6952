//! Run directories cannot collide and stops stop: a directory another process writes is
//! refused (named by that process's id and command) and a killed holder leaves no stale
//! lock; a stop request during the last update still skips what follows training; a failed
//! checkpoint write says what is kept and how to go on; a budget below one rollout is refused.
#![cfg(feature = "runner")]

use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

use clap::Parser;
use gbac::experiment::cli::{self, Cli};
use gbac::experiment::{Algo, Experiment, Game};

/// The environment variable that turns [`child_process_holding_a_run_lock`] into a lock
/// holder for the directory it names.
const HOLD: &str = "GBAC_TEST_HOLD_RUN_LOCK";

/// Not a test of its own: the child process the tests below start (this test binary again,
/// running only this function). With `GBAC_TEST_HOLD_RUN_LOCK=<dir>` it locks `<dir>` as a
/// trainer would, says so in `<dir>/held`, and waits to be killed; without it, it returns.
#[test]
fn child_process_holding_a_run_lock() {
    let Some(dir) = std::env::var_os(HOLD) else {
        return;
    };
    let dir = Path::new(&dir);
    let _lock = gbac::ppo::RunLock::acquire(dir).unwrap();
    std::fs::write(dir.join("held"), "").unwrap();
    std::thread::sleep(Duration::from_secs(120));
}

/// Starts a process that holds `dir`'s lock, once it does.
fn hold(dir: &Path) -> Child {
    let child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "child_process_holding_a_run_lock",
            "--test-threads=1",
        ])
        .env(HOLD, dir)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !dir.join("held").exists() {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the holder did not start"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

fn catch(total: u64) -> Experiment {
    let mut exp = Experiment::new(Game::Catch, Algo::PpoLstm);
    exp.train.total_timesteps = total;
    exp.eval_episodes = 2;
    exp
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |s| s.lines().count())
}

#[test]
fn a_second_process_on_a_run_directory_is_refused_and_a_killed_one_leaves_no_lock() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    let exp = catch(512);
    exp.train(&dir, false).unwrap();
    let logged = lines(&dir.join("metrics.jsonl"));
    let ckpt = std::fs::read(dir.join("latest.ckpt")).unwrap();

    let mut holder = hold(&dir);
    let pid = holder.id();
    let refused = |what: &str, e: gbac::experiment::Error| {
        let text = e.to_string();
        assert!(
            text.contains(&format!("is in use by process {pid} (`"))
                && text.contains("child_process_holding_a_run_lock")
                && text.contains("--run-dir"),
            "{what}: {text}"
        );
    };
    // The same run again, a resume and a test of it: all refused, nothing touched.
    refused("train", exp.train(&dir, false).unwrap_err());
    refused("resume", exp.train(&dir, true).unwrap_err());
    refused("eval", exp.evaluate(&dir).unwrap_err());
    assert_eq!(lines(&dir.join("metrics.jsonl")), logged);
    assert_eq!(std::fs::read(dir.join("latest.ckpt")).unwrap(), ckpt);
    // Readers do not lock: the logs and the checkpoint read while the holder lives.
    assert!(gbac::ppo::Checkpoint::load_meta(&dir.join("latest.ckpt")).is_ok());
    // Another directory is free meanwhile (each seed, sweep point or array task has its own).
    catch(256).train(&root.path().join("other"), false).unwrap();

    // kill -9: the operating system drops the lock with the process.
    holder.kill().unwrap();
    holder.wait().unwrap();
    let mut longer = exp.clone();
    longer.train.total_timesteps = 768;
    let summary = longer.train(&dir, true).unwrap();
    assert_eq!(summary.global_step, 768);
}

#[test]
fn a_stop_during_the_last_update_skips_what_follows_training() {
    use gbac::envs::native::{Catch, CatchConfig};
    use gbac::envs::{ThreadedVecEnv, wrappers::EpisodeStatistics};
    use gbac::networks::{ActionSpec, FrameShape, PpoLstmConfig};
    use gbac::ppo::{ProgressMode, TrainConfig, Trainer};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicU64, Ordering};

    let dir = tempfile::tempdir().unwrap();
    let game = CatchConfig {
        height: 40,
        width: 32,
        ..CatchConfig::default()
    };
    let envs = (0..4)
        .map(|_| EpisodeStatistics::new(Catch::new(game).unwrap()))
        .collect();
    let device = gbac::device::default_device().autodiff();
    let model = PpoLstmConfig::new(
        FrameShape::new(1, game.height, game.width),
        ActionSpec::Discrete(3),
    )
    .with_layers(Some(vec![gbac::networks::cnn::ConvLayer::square(8, 4, 2)]))
    .with_hidden(16)
    .with_lstm_hidden(8)
    .init(&device)
    .unwrap();
    let config = TrainConfig {
        num_envs: 4,
        num_steps: 8,
        num_minibatches: 2,
        total_timesteps: 3 * 32,
        ..TrainConfig::atari()
    };
    let mut trainer = Trainer::new(model, ThreadedVecEnv::new(envs).unwrap(), config)
        .unwrap()
        .with_run_dir(dir.path())
        .unwrap()
        .with_progress(ProgressMode::Silent);
    // The stop request arrives while the last update (the third) runs: between its rollout
    // and its update, where a probe is called.
    let stop = trainer.stop_handle();
    let rollouts = Arc::new(AtomicU64::new(0));
    let seen = rollouts.clone();
    trainer = trainer.with_probe(move |_, _| {
        if seen.fetch_add(1, Ordering::SeqCst) + 1 == 3 {
            stop.store(true, Ordering::SeqCst);
        }
        Vec::new()
    });
    let summary = trainer.train().unwrap();
    assert_eq!(summary.updates, 3, "the update under way finishes");
    assert!(summary.interrupted, "the stop is reported: {summary:?}");
    let meta = gbac::ppo::Checkpoint::load_meta(&dir.path().join("latest.ckpt")).unwrap();
    assert_eq!(meta.update, 3, "its checkpoint is written");
}

#[cfg(target_os = "linux")]
#[test]
fn a_failed_checkpoint_write_says_what_is_kept_and_how_to_go_on() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    std::fs::create_dir_all(&dir).unwrap();
    // The temp file is a link to /dev/full: each write fails with ENOSPC, as on a full disk.
    std::os::unix::fs::symlink("/dev/full", dir.join(".latest.ckpt.tmp")).unwrap();
    let args = [
        "catch",
        "--algo",
        "ppo-lstm",
        "--total-steps",
        "512",
        "--run-dir",
        dir.to_str().unwrap(),
    ];
    let err = cli::run(Game::Catch, Cli::try_parse_from(args).unwrap())
        .unwrap_err()
        .to_string();
    assert!(err.contains("No space left on device"), "{err}");
    assert!(err.contains("no checkpoint exists yet"), "{err}");
    assert!(err.contains("nothing to resume yet"), "{err}");
    assert!(std::fs::symlink_metadata(dir.join(".latest.ckpt.tmp")).is_err());
}

#[test]
fn a_budget_below_one_rollout_is_refused_with_the_smallest_one() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        "catch",
        "--num-envs",
        "64",
        "--total-steps",
        "100",
        "--run-dir",
        dir.path().to_str().unwrap(),
    ];
    let err = cli::run(Game::Catch, Cli::try_parse_from(args).unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--total-steps (100) is less than one rollout of --num-envs (64) x --num-steps (32) = 2048 steps")
            && err.contains("at least 2048"),
        "{err}"
    );
    assert!(!dir.path().join("metrics.jsonl").exists());
}

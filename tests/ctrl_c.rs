//! A terminal's Ctrl-C on a Pong run: the terminal sends SIGINT to the whole foreground
//! process group, the Python workers included. The trainer must be the only one to take
//! it: it stops after its update, saves the games through its workers and the checkpoint,
//! exits 130, and nothing prints a Python traceback; the resume equals an uninterrupted run.
//!
//! The trainer runs in a child process (this test binary again, running only
//! [`child_pong_trainer`]) that leads a process group of its own, started through Python
//! with SIGINT at its default disposition: a test started with `&` from a non-interactive
//! shell inherits SIGINT ignored, and workers that ignore it would hide the bug.
//! Needs gbac's Python (skipped without it, failed with `GBAC_REQUIRE_PYTHON=1`, as CI
//! sets it).
#![cfg(all(feature = "runner", unix))]

use std::os::unix::process::CommandExt as _;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use clap::Parser;
use gbac::experiment::cli::{self, Cli};
use gbac::experiment::{Experiment, Game, ModelTask, stopped_by_signal};
use gbac::gym::{Backend, Python};
use gbac::networks::Agent;
use gbac::ppo::Checkpoint;
use gbac::ppo::load_model_bytes;

/// The environment variable that turns [`child_pong_trainer`] into a trainer: the game
/// (`pong` or `car_racing`), then the command line's arguments, one per line.
const ARGS: &str = "GBAC_TEST_CTRL_C_ARGS";

/// Whether gbac's Python with `backend` is there; `GBAC_REQUIRE_PYTHON=1` makes its absence
/// a failure.
fn python(backend: Backend) -> Option<Python> {
    if let Some(python) = Python::find(backend) {
        return Some(python);
    }
    let why = format!(
        "no Python with {backend:?} (cargo run --release -p gbac-gym --example gym_setup -- --envpool)"
    );
    if std::env::var_os("GBAC_REQUIRE_PYTHON").is_some_and(|v| v != "0") {
        panic!("{why} (GBAC_REQUIRE_PYTHON is set)");
    }
    eprintln!("skipped: {why}");
    None
}

/// Whether this process ignores SIGINT (`SigIgn` in `/proc/self/status`).
fn ignores_sigint() -> Option<bool> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let mask = status.lines().find_map(|l| l.strip_prefix("SigIgn:"))?;
    let mask = u64::from_str_radix(mask.trim(), 16).ok()?;
    Some(mask & (1 << (signal_hook::consts::SIGINT - 1)) != 0)
}

/// Not a test of its own: the child process the tests below start. With
/// `GBAC_TEST_CTRL_C_ARGS` it runs the pong (or car_racing) example's command line and
/// exits as the example does (130 after a SIGINT); without it, it returns.
#[test]
fn child_pong_trainer() {
    let Some(args) = std::env::var_os(ARGS) else {
        return;
    };
    if let Some(ignored) = ignores_sigint() {
        assert!(
            !ignored,
            "the trainer must start with SIGINT at its default disposition"
        );
    }
    let args = args.to_string_lossy().into_owned();
    let mut lines = args.lines();
    let game = match lines.next() {
        Some("car_racing") => Game::CarRacing,
        _ => Game::Pong,
    };
    let cli = Cli::try_parse_from(std::iter::once(game.name()).chain(lines)).unwrap();
    let code = match cli::run(game, cli) {
        Ok(()) => stopped_by_signal().map_or(0, |sig| 128 + sig),
        Err(e) => {
            eprintln!("error: {e}");
            1
        }
    };
    std::process::exit(code);
}

fn pong_args(run_dir: &Path, backend: &str) -> Vec<String> {
    game_args(run_dir, backend, 1024)
}

/// A small run's flags: 2 envs x 32 steps, `total` steps, 1 test episode.
fn game_args(run_dir: &Path, backend: &str, total: u64) -> Vec<String> {
    run_args(run_dir, backend, 32, total)
}

/// A small run's flags: 2 envs x `num_steps` steps, `total` steps, 1 test episode.
fn run_args(run_dir: &Path, backend: &str, num_steps: u64, total: u64) -> Vec<String> {
    let (num_steps, total) = (num_steps.to_string(), total.to_string());
    [
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--env-backend",
        backend,
        "--num-envs",
        "2",
        "--num-steps",
        &num_steps,
        "--num-minibatches",
        "2",
        "--total-steps",
        &total,
        "--eval-episodes",
        "1",
        "--no-tensorboard",
    ]
    .map(String::from)
    .to_vec()
}

/// Every float parameter of a checkpoint's model bytes, in visiting order.
fn weights(exp: &Experiment, bytes: Vec<u8>) -> Vec<f32> {
    struct Flatten(Vec<u8>);
    impl ModelTask for Flatten {
        type Output = Vec<f32>;
        fn run<A: Agent + Clone + Send + 'static>(
            self,
            model: A,
            _: &Experiment,
        ) -> gbac::experiment::Result<Vec<f32>> {
            struct All(Vec<f32>);
            impl burn::module::ModuleVisitor for All {
                fn visit_float<const D: usize>(
                    &mut self,
                    param: &burn::module::Param<burn::tensor::Tensor<D>>,
                ) {
                    self.0
                        .extend(param.val().into_data().try_into_vec::<f32>().unwrap());
                }
            }
            let model = load_model_bytes(model, self.0)?;
            let mut all = All(Vec::new());
            model.visit(&mut all);
            Ok(all.0)
        }
    }
    exp.with_model(Flatten(bytes)).unwrap()
}

fn lines(path: &Path) -> usize {
    std::fs::read_to_string(path).map_or(0, |s| s.lines().count())
}

/// Starts the `game`'s trainer with `args` in a process group of its own (through `python`, which
/// resets SIGINT to its default), waits for its second logged update, sends SIGINT to the
/// whole group as a terminal's Ctrl-C does (once after each of `delays`), and returns its
/// exit code and its stdout and stderr.
fn ctrl_c_after_two_updates(
    python: &Python,
    game: Game,
    run_dir: &Path,
    args: &[String],
    delays: &[Duration],
) -> (i32, String) {
    let reset_sigint = "import os, signal, sys\n\
                        signal.signal(signal.SIGINT, signal.SIG_DFL)\n\
                        os.execv(sys.argv[1], sys.argv[1:])";
    let mut child = Command::new(python.executable())
        .arg("-c")
        .arg(reset_sigint)
        .arg(std::env::current_exe().unwrap())
        .args(["--exact", "child_pong_trainer", "--nocapture"])
        .args(["--test-threads", "1"])
        .env(ARGS, format!("{}\n{}", game.name(), args.join("\n")))
        .process_group(0)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pgid = child.id();
    let metrics = run_dir.join("metrics.jsonl");
    let start = Instant::now();
    while lines(&metrics) < 2 {
        if let Some(status) = child.try_wait().unwrap() {
            let out = child.wait_with_output().unwrap();
            panic!(
                "the trainer ended before its second update ({status}):\n{}\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the run did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    for &delay in delays {
        std::thread::sleep(delay);
        let kill = Command::new("kill")
            .args(["-INT", "--", &format!("-{pgid}")])
            .status()
            .unwrap();
        assert!(kill.success(), "kill -INT -{pgid} failed");
    }
    let out = child.wait_with_output().unwrap();
    let text = format!(
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.code().unwrap_or(-1), text)
}

/// What every backend's Ctrl-C leaves: exit 130, the trainer's own lines and no Python
/// traceback, a checkpoint of every logged update. Returns the checkpoint.
fn check_clean_stop(run_dir: &Path, code: i32, text: &str, updates: u64) -> Checkpoint {
    assert_eq!(code, 130, "{text}");
    assert!(text.contains("SIGINT (Ctrl-C) received"), "{text}");
    assert!(text.contains("stopped by SIGINT (Ctrl-C)"), "{text}");
    for bad in [
        "Traceback",
        "KeyboardInterrupt",
        "died",
        "warning:",
        "error:",
    ] {
        assert!(!text.contains(bad), "{bad:?} in the output:\n{text}");
    }
    let ckpt = Checkpoint::load(&run_dir.join("latest.ckpt")).unwrap();
    assert_eq!(
        ckpt.meta.update as usize,
        lines(&run_dir.join("metrics.jsonl")),
        "{text}"
    );
    assert!(ckpt.meta.update < updates, "the run was not stopped early");
    ckpt
}

/// Gymnasium saves its games: the resume continues them and equals a run never stopped,
/// bit for bit (weights, games, episodes).
#[test]
fn ctrl_c_on_gymnasium_pong_stops_cleanly_and_resumes_exactly() {
    let Some(python) = python(Backend::Gymnasium) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let stopped = dir.path().join("stopped");
    let args = pong_args(&stopped, "gymnasium");
    let (code, text) =
        ctrl_c_after_two_updates(&python, Game::Pong, &stopped, &args, &[Duration::ZERO]);
    let ckpt = check_clean_stop(&stopped, code, &text, 16);
    assert!(
        !ckpt.env_state.is_empty() && !ckpt.rollout_state.is_empty(),
        "the games' state was not saved:\n{text}"
    );

    resume_equals_straight(Game::Pong, dir.path(), &args, |d| pong_args(d, "gymnasium"));
}

/// Resumes the stopped run (its directory in `args`) here, trains the same run straight
/// through in another directory of `dir`, and checks both end with the same weights, games
/// and episodes.
fn resume_equals_straight(
    game: Game,
    dir: &Path,
    args: &[String],
    args_for: impl Fn(&Path) -> Vec<String>,
) {
    let parse = |args: Vec<String>| {
        Cli::try_parse_from(std::iter::once(game.name().to_string()).chain(args)).unwrap()
    };
    let stopped = parse(args.to_vec()).run.run_dir.unwrap();
    let options = parse(args.to_vec()).run.options().unwrap();
    let resumed = Experiment::load(&stopped).unwrap();
    resumed.train_with(&stopped, true, options).unwrap();
    let straight = dir.join("straight");
    let exp = parse(args_for(&straight)).run.experiment(game).unwrap();
    assert_eq!(exp, resumed);
    exp.train_with(&straight, false, options).unwrap();

    let a = Checkpoint::load(&stopped.join("latest.ckpt")).unwrap();
    let b = Checkpoint::load(&straight.join("latest.ckpt")).unwrap();
    assert_eq!(a.meta.update, exp.train.num_updates());
    assert_eq!(
        (a.meta.global_step, a.meta.episodes),
        (b.meta.global_step, b.meta.episodes)
    );
    assert_eq!(a.meta.recent_returns, b.meta.recent_returns);
    // The weights' values (the files also hold each parameter's random id).
    let (wa, wb) = (weights(&exp, a.model), weights(&exp, b.model));
    assert_eq!(wa.len(), wb.len());
    let differ = wa
        .iter()
        .zip(&wb)
        .filter(|(x, y)| x.to_bits() != y.to_bits())
        .count();
    assert_eq!(differ, 0, "{differ} of {} resumed weights differ", wa.len());
    assert!(a.env_state == b.env_state, "the resumed games differ");
    assert_eq!(
        std::fs::read_to_string(stopped.join("episodes.jsonl")).unwrap_or_default(),
        std::fs::read_to_string(straight.join("episodes.jsonl")).unwrap_or_default()
    );
}

/// CarRacing's games cannot clone their state; the worker replays them (the seed of the last
/// reset and the actions since), so a stopped CarRacing run resumes as exactly as Pong, on
/// gymnasium and on envpool.
#[test]
fn ctrl_c_on_car_racing_resumes_exactly_on_both_backends() {
    for backend in [Backend::Gymnasium, Backend::Envpool] {
        let Some(python) = python(backend) else {
            continue;
        };
        let name = match backend {
            Backend::Envpool => "envpool",
            _ => "gymnasium",
        };
        let dir = tempfile::tempdir().unwrap();
        let stopped = dir.path().join("stopped");
        // 6 updates.
        let args = game_args(&stopped, name, 384);
        let (code, text) =
            ctrl_c_after_two_updates(&python, Game::CarRacing, &stopped, &args, &[Duration::ZERO]);
        let ckpt = check_clean_stop(&stopped, code, &text, 6);
        assert!(
            !ckpt.env_state.is_empty(),
            "{name}: the games were not saved"
        );
        assert_eq!(
            ckpt.meta.env_statistics, None,
            "kept once, in the games' state"
        );
        resume_equals_straight(Game::CarRacing, dir.path(), &args, |d| {
            game_args(d, name, 384)
        });
    }
}

/// envpool's Atari games cannot clone their state either; the worker replays them from
/// their last seeded reset, so a stopped envpool Pong run resumes as exactly as gymnasium's.
#[test]
fn ctrl_c_on_envpool_pong_stops_cleanly_and_resumes_exactly() {
    let Some(python) = python(Backend::Envpool) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let stopped = dir.path().join("stopped");
    let args = pong_args(&stopped, "envpool");
    let (code, text) =
        ctrl_c_after_two_updates(&python, Game::Pong, &stopped, &args, &[Duration::ZERO]);
    let ckpt = check_clean_stop(&stopped, code, &text, 16);
    assert!(
        !ckpt.env_state.is_empty(),
        "the games' state was not saved:\n{text}"
    );
    assert_eq!(
        ckpt.meta.env_statistics, None,
        "kept once, in the games' state"
    );
    resume_equals_straight(Game::Pong, dir.path(), &args, |d| pong_args(d, "envpool"));
}

/// A second Ctrl-C stops at once, without waiting for the update; the last checkpoint
/// (here one per update; the one being written when the signal came is never half there)
/// stays readable, and no worker prints a traceback.
#[test]
fn a_second_ctrl_c_stops_at_once_with_the_last_checkpoint() {
    let Some(python) = python(Backend::Gymnasium) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let stopped = dir.path().join("stopped");
    // Both presses must come while an update runs: a press between two updates stops the
    // run before the next one, in a few milliseconds (a fast machine's stop can end before
    // a press 50 ms later). So updates of 2 envs x 1024 steps (about a second each on a
    // 2-core Zen 5), the first press 300 ms into the third update, the second 50 ms after.
    let mut args = run_args(&stopped, "gymnasium", 1024, 8 * 2048);
    args.extend(["--checkpoint-every".into(), "1".into()]);
    let presses = [Duration::from_millis(300), Duration::from_millis(50)];
    let (code, text) = ctrl_c_after_two_updates(&python, Game::Pong, &stopped, &args, &presses);
    assert_eq!(code, 130, "{text}");
    assert!(
        text.contains("SIGINT (Ctrl-C) again: stopping now"),
        "{text}"
    );
    assert!(
        !text.contains("stopped after"),
        "the update ran to its end before the second press:\n{text}"
    );
    for bad in ["Traceback", "KeyboardInterrupt", "died"] {
        assert!(!text.contains(bad), "{bad:?} in the output:\n{text}");
    }
    let ckpt = Checkpoint::load(&stopped.join("latest.ckpt")).unwrap();
    let logged = lines(&stopped.join("metrics.jsonl")) as u64;
    assert!(
        ckpt.meta.update >= 1 && ckpt.meta.update <= logged,
        "checkpoint of update {} with {logged} updates logged",
        ckpt.meta.update
    );
}

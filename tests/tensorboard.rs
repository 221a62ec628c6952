//! A short Catch run's TensorBoard event file, read back by TensorBoard's own reader (the
//! `tensorboard` Python package, installed into gbac's managed Python on first use).
#![cfg(feature = "runner")]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use clap::Parser;
use gbac::experiment::Game;
use gbac::experiment::cli::{Cli, run};
use gbac::gym::{GYMNASIUM, Provisioner, Requirements};
use gbac::ppo::tensorboard::event_files;
use gbac::ppo::{Metrics, read_json_lines};

/// TensorBoard, pinned, beside the gymnasium set (whose pins it keeps).
const TENSORBOARD: Requirements = Requirements {
    name: "tensorboard",
    text: include_str!("python/requirements-tensorboard.txt"),
    check: "from tensorboard.backend.event_processing import event_accumulator",
};

/// gbac's managed Python with TensorBoard, or `None` (after saying why) to skip; with
/// `GBAC_REQUIRE_PYTHON=1` (as CI sets it) a failure fails the test instead.
fn tensorboard_python() -> Option<PathBuf> {
    match Provisioner::new().and_then(|p| p.ensure(&[GYMNASIUM, TENSORBOARD])) {
        Ok(python) => Some(python.executable().to_path_buf()),
        Err(e) => {
            let why = format!("no Python with TensorBoard: {e}");
            if std::env::var_os("GBAC_REQUIRE_PYTHON").is_some_and(|v| v != "0") {
                panic!("{why} (GBAC_REQUIRE_PYTHON is set)");
            }
            eprintln!("skipped: {why}");
            None
        }
    }
}

fn catch(run_dir: &Path, extra: &[&str]) {
    let mut args = vec!["catch", "--run-dir", run_dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    run(Game::Catch, Cli::try_parse_from(args).unwrap()).unwrap();
}

/// Every scalar TensorBoard reads in `dir`: tag -> `(step, value)` in order.
fn read_with_tensorboard(python: &Path, dir: &Path) -> BTreeMap<String, Vec<(i64, f64)>> {
    let out = std::process::Command::new(python)
        .args(["-c", include_str!("python/read_tensorboard.py")])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "TensorBoard's reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn tensorboard_reads_every_metric_of_a_resumed_catch_run() {
    let Some(python) = tensorboard_python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    // 4 updates, then resumed to 6: the event file is written anew, no step twice.
    catch(&run_dir, &["--total-steps", "1024", "--eval-episodes", "1"]);
    catch(&run_dir, &["--resume", "--total-steps", "1536"]);
    let files = event_files(&run_dir).unwrap();
    assert_eq!(files.len(), 1, "one event file: {files:?}");

    let read = read_with_tensorboard(&python, &run_dir);
    let (lines, bad) = read_json_lines::<Metrics>(&run_dir.join("metrics.jsonl")).unwrap();
    assert_eq!((lines.len(), bad), (6, 0));
    let mut want: BTreeMap<String, Vec<(i64, f64)>> = BTreeMap::new();
    for m in &lines {
        for (tag, v) in m.scalars() {
            want.entry(tag).or_default().push((m.global_step as i64, v));
        }
    }
    assert_eq!(
        read.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>()
    );
    for (tag, want) in &want {
        let got = &read[tag];
        let steps = |v: &[(i64, f64)]| v.iter().map(|p| p.0).collect::<Vec<_>>();
        assert_eq!(steps(got), steps(want), "{tag}: steps");
        for (g, w) in got.iter().zip(want) {
            let tol = 1e-6 * w.1.abs().max(1e-30);
            assert!(
                (g.1 - w.1).abs() <= tol,
                "{tag} at {}: {} vs {}",
                w.0,
                g.1,
                w.1
            );
        }
    }
    // Every number of every metrics.jsonl line, read from the raw text, is there.
    let text = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap();
    for line in text.lines() {
        let line: serde_json::Value = serde_json::from_str(line).unwrap();
        for (key, value) in line.as_object().unwrap() {
            if value.is_number() && !matches!(key.as_str(), "update" | "global_step" | "wall_time")
            {
                assert!(read.contains_key(key), "{key} is not in TensorBoard");
            }
        }
    }
    for tag in [
        "charts/episodic_return",
        "charts/SPS",
        "losses/value_loss",
        "losses/loc_loss",
        "charts/glimpse_location/row_mean",
        "perf/update_s",
    ] {
        assert!(read.contains_key(tag), "{tag} missing: {:?}", read.keys());
    }
}

#[test]
fn no_tensorboard_writes_no_event_file() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    catch(
        &run_dir,
        &[
            "--total-steps",
            "256",
            "--eval-episodes",
            "1",
            "--no-tensorboard",
        ],
    );
    assert!(run_dir.join("metrics.jsonl").is_file());
    assert!(event_files(&run_dir).unwrap().is_empty());
}

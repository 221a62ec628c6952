//! Any ALE game through the atari example's command line: a second game (Breakout, 4
//! actions) trains, resumes and is tested; bad ids are clear errors. Needs gbac's Python
//! (skipped without it, failed with `GBAC_REQUIRE_PYTHON=1`, as CI sets it).
#![cfg(feature = "runner")]

use std::path::Path;

use clap::Parser;
use gbac::experiment::cli::{Cli, run};
use gbac::experiment::{Algo, Experiment, Game, Results};
use gbac::gym::{Backend, Python};

/// Whether gbac's Python with gymnasium is there; `GBAC_REQUIRE_PYTHON=1` makes its absence
/// a failure.
fn have_python() -> bool {
    if Python::find(Backend::Gymnasium).is_some() {
        return true;
    }
    let why = "no Python with gymnasium (cargo run --release -p gbac-gym --example gym_setup)";
    if std::env::var_os("GBAC_REQUIRE_PYTHON").is_some_and(|v| v != "0") {
        panic!("{why} (GBAC_REQUIRE_PYTHON is set)");
    }
    eprintln!("skipped: {why}");
    false
}

fn atari(args: &[&str]) -> Cli {
    Cli::try_parse_from(std::iter::once("atari").chain(args.iter().copied())).unwrap()
}

fn breakout(run_dir: &Path, extra: &[&str]) -> Cli {
    let mut args = vec![
        "--env-id",
        "BreakoutNoFrameskip-v4",
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--num-envs",
        "4",
        "--num-steps",
        "64",
    ];
    args.extend_from_slice(extra);
    atari(&args)
}

#[test]
fn a_second_ale_game_trains_resumes_and_is_tested() {
    if !have_python() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let exp = breakout(&run_dir, &[]).run.experiment(Game::Atari).unwrap();
    // The game's own action count, the run named after the id, Pong's settings.
    assert_eq!(exp.num_actions, Some(4));
    assert_eq!(exp.run_name(), "breakout-v4-gbac-3p40-s1");
    assert_eq!((exp.patches, exp.glimpse, exp.location_sigma), (3, 40, 0.1));
    assert!(exp.summary_line().contains("BreakoutNoFrameskip-v4"));

    run(
        Game::Atari,
        breakout(&run_dir, &["--total-steps", "512", "--eval-episodes", "1"]),
    )
    .unwrap();
    let saved = Experiment::load(&run_dir).unwrap();
    assert_eq!(
        (saved.env_id.as_deref(), saved.num_actions),
        (Some("BreakoutNoFrameskip-v4"), Some(4))
    );
    let results = Results::load(&run_dir).unwrap();
    assert_eq!(
        (results.game.as_str(), results.env_id.as_str()),
        ("breakout-v4", "BreakoutNoFrameskip-v4")
    );

    // Resume it longer, then test it again with the eval command.
    run(
        Game::Atari,
        breakout(
            &run_dir,
            &["--resume", "--total-steps", "768", "--eval-episodes", "1"],
        ),
    )
    .unwrap();
    assert_eq!(Results::load(&run_dir).unwrap().steps, 768);
    run(
        Game::Atari,
        atari(&[
            "eval",
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--eval-episodes",
            "1",
        ]),
    )
    .unwrap();
    // Another game on resume is refused, naming the flag.
    let err = run(
        Game::Atari,
        atari(&[
            "--env-id",
            "MsPacmanNoFrameskip-v4",
            "--run-dir",
            run_dir.to_str().unwrap(),
            "--resume",
        ]),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("--env-id"), "{err}");
}

#[test]
fn unknown_and_misplaced_ids_are_clear_errors() {
    // Without a game, and a game on another example, say what to do (no Python needed).
    let err = atari(&[])
        .run
        .experiment(Game::Atari)
        .unwrap_err()
        .to_string();
    assert!(err.contains("names its game: --env-id"), "{err}");
    let mut unnamed = Experiment::new(Game::Atari, Algo::Gbac);
    let err = unnamed.validate().unwrap_err().to_string();
    assert!(err.contains("needs --env-id"), "{err}");
    // A game without its action count builds no model (no silent default).
    unnamed.env_id = Some("BreakoutNoFrameskip-v4".into());
    let err = unnamed.summary().unwrap_err().to_string();
    assert!(err.contains("action count"), "{err}");
    let pong = Cli::try_parse_from(["pong", "--env-id", "BreakoutNoFrameskip-v4"])
        .unwrap()
        .run
        .experiment(Game::Pong)
        .unwrap();
    let err = pong.validate().unwrap_err().to_string();
    assert!(err.contains("is for the atari example"), "{err}");
    if !have_python() {
        return;
    }
    let err = Experiment::atari("NoSuchGameNoFrameskip-v4", Algo::Gbac)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("NoSuchGameNoFrameskip-v4") && err.contains("gym.registry"),
        "{err}"
    );
}

//! The experiment commands: defaults, flags, the sweep's Slurm script, and a short
//! multi-seed Catch run through training, testing and the report.
#![cfg(feature = "runner")]

use std::path::{Path, PathBuf};

use clap::Parser;
use gbac::experiment::cli::{Cli, Command, run};
use gbac::experiment::report::write_report;
use gbac::experiment::{Algo, Experiment, Game, Results, sweep};

fn parse(args: &[&str]) -> Cli {
    Cli::try_parse_from(std::iter::once("pong").chain(args.iter().copied())).unwrap()
}

#[test]
fn pong_with_no_flags_is_the_papers_gbac() {
    let exp = parse(&[]).run.experiment(Game::Pong).unwrap();
    assert_eq!(exp.algo, Algo::Gbac);
    assert_eq!((exp.patches, exp.glimpse), (3, 40));
    assert_eq!(exp.train.total_timesteps, 15_000_000);
    assert_eq!((exp.train.num_envs, exp.train.num_steps), (8, 128));
    assert_eq!(
        (exp.train.learning_rate, exp.train.loc_learning_rate),
        (2.5e-4, 3e-5)
    );
    assert_eq!(exp.location_sigma, 0.1);
    assert_eq!(exp.run_name(), "pong-gbac-3p40-s1");
    assert_eq!(exp.summary().unwrap().total(), 1_729_449);
    assert_eq!(exp.pixels_per_step(), 4_800);
    let car = parse(&[]).run.experiment(Game::CarRacing).unwrap();
    assert_eq!(
        (car.patches, car.train.num_envs, car.train.num_steps),
        (2, 1, 2048)
    );
    assert_eq!(car.summary().unwrap().total(), 2_244_393);
}

/// The rollout's parts are a setting of the run (1 by default, so old runs and the
/// examples' numbers are unchanged); the overlap is an option of how it runs.
#[test]
fn act_parts_are_a_setting_and_the_overlap_an_option() {
    let exp = parse(&[]).run.experiment(Game::Pong).unwrap();
    assert_eq!(exp.train.act_parts, 1);
    assert!(parse(&[]).run.options().unwrap().overlap);
    let cli = parse(&["--act-parts", "2", "--no-overlap"]);
    assert_eq!(cli.run.experiment(Game::Pong).unwrap().train.act_parts, 2);
    assert!(!cli.run.options().unwrap().overlap);
    // A run saved before the setting (no field) acts on its envs at once.
    let mut json = serde_json::to_value(&exp).unwrap();
    json["train"].as_object_mut().unwrap().remove("act_parts");
    let old: Experiment = serde_json::from_value(json).unwrap();
    assert_eq!(old.train.act_parts, 1);
    let err = parse(&["--act-parts", "9"])
        .run
        .experiment(Game::Pong)
        .unwrap()
        .validate()
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--act-parts (9) is more than --num-envs (8)"),
        "{err}"
    );
}

#[test]
fn ppo_random_has_the_paper_codes_glimpse_features() {
    // The paper's code ends PPO Random's glimpse network in an FC of 512 on every game.
    let pong = parse(&["--algo", "ppo-random"])
        .run
        .experiment(Game::Pong)
        .unwrap();
    assert_eq!(pong.random_h_g, Some(512));
    let (gbac, _, _) = pong.model_presets().unwrap();
    assert_eq!(pong.random_config(&gbac).h_g, 512);
    // 3,488 + 32,832 conv, 1600 x 512 + 512 FC, LSTM(512, 128) 328,704, heads 903.
    assert_eq!(pong.summary().unwrap().total(), 1_185_639);
    let other = parse(&["--algo", "ppo-random", "--random-h-g", "384"])
        .run
        .experiment(Game::Pong)
        .unwrap();
    assert_eq!(other.random_config(&gbac).h_g, 384);
    // The native task keeps GBAC's, and a run saved before the setting (no field) too.
    let catch = Experiment::new(Game::Catch, Algo::PpoRandom);
    assert_eq!(catch.random_h_g, None);
    let mut json = serde_json::to_value(&pong).unwrap();
    json.as_object_mut().unwrap().remove("random_h_g");
    let old: Experiment = serde_json::from_value(json).unwrap();
    assert_eq!(old.random_config(&gbac).h_g, gbac.h_g);
    let bad = parse(&["--algo", "ppo-random", "--random-h-g", "0"])
        .run
        .experiment(Game::Pong)
        .unwrap();
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("--random-h-g is 0")
    );
}

#[test]
fn flags_override_the_games_defaults() {
    let exp = parse(&[
        "--algo",
        "ppo-lstm",
        "--total-steps",
        "1000",
        "--num-envs",
        "2",
        "--learning-rate",
        "0.001",
        "--seed",
        "7",
        "--resize",
        "--env-backend",
        "envpool",
        "--eval-episodes",
        "5",
    ])
    .run
    .experiment(Game::SpaceInvaders)
    .unwrap();
    assert_eq!(exp.algo, Algo::PpoLstm);
    assert_eq!(exp.train.total_timesteps, 1000);
    assert_eq!(exp.train.num_envs, 2);
    assert_eq!(exp.train.learning_rate, 0.001);
    assert_eq!(exp.backend, gbac::gym::Backend::Envpool);
    assert_eq!(exp.eval_episodes, 5);
    assert_eq!(exp.run_name(), "space_invaders-ppo-lstm-84-s7");
    assert_eq!(exp.model_frame().to_string(), "1x84x84");
    assert!(Cli::try_parse_from(["pong", "--env-backend", "mujoco"]).is_err());
    let quirky = parse(&[
        "--no-anneal-lr",
        "--quirk-minibatch-location-ratio",
        "--quirk-location-reset",
        "--quirk-detach-locator",
        "--adam-eps",
        "1e-8",
        "--target-kl",
        "0.02",
    ])
    .run
    .experiment(Game::Pong)
    .unwrap();
    assert!(!quirky.train.anneal_lr && quirky.detach_locator_input);
    assert!(
        quirky.train.quirks.minibatch_mean_location_ratio
            && quirky.train.quirks.location_reset_each_rollout
    );
    assert_eq!(
        (quirky.train.adam_eps, quirky.train.target_kl),
        (1e-8, Some(0.02))
    );
    // CarRacing stops its epochs at an approximate KL of 0.03, as the paper's CarRacing code
    // does; the flags undo it or read the paper's last minibatch.
    let car = |args: &[&str]| {
        Cli::try_parse_from(std::iter::once("car_racing").chain(args.iter().copied()))
            .unwrap()
            .run
            .experiment(Game::CarRacing)
            .unwrap()
            .train
    };
    assert_eq!(car(&[]).target_kl, Some(0.03));
    assert!(!car(&[]).quirks.kl_stop_last_minibatch);
    assert_eq!(car(&["--no-target-kl"]).target_kl, None);
    assert!(
        car(&["--quirk-kl-last-minibatch"])
            .quirks
            .kl_stop_last_minibatch
    );
    assert!(!car(&[]).quirks.steps_as_sequence);
    assert!(car(&["--quirk-steps-as-sequence"]).quirks.steps_as_sequence);
    assert!(Cli::try_parse_from(["car_racing", "--no-target-kl", "--target-kl", "0.1"]).is_err());
    // Every setting survives the trip a parallel seed or a Slurm task takes: flags ->
    // experiment -> file -> the child's `--experiment`.
    let dir = tempfile::tempdir().unwrap();
    let through_a_file = |exp: &Experiment| -> Experiment {
        let path = dir.path().join("experiments").join("e.json");
        exp.save_file(&path).unwrap();
        let cli = Cli::try_parse_from([
            "pong",
            "--experiment",
            path.to_str().unwrap(),
            "--run-dir",
            "runs/q",
        ])
        .unwrap();
        cli.run.experiment(exp.game).unwrap()
    };
    assert_eq!(through_a_file(&quirky), quirky);
    // Flags given with --experiment override its fields; a file of another game is refused.
    let path = dir.path().join("q.json");
    quirky.save_file(&path).unwrap();
    let over = Cli::try_parse_from([
        "pong",
        "--experiment",
        path.to_str().unwrap(),
        "--seed",
        "9",
    ])
    .unwrap()
    .run
    .experiment(Game::Pong)
    .unwrap();
    assert_eq!(over.train.seed, 9);
    assert_eq!(over.train.quirks, quirky.train.quirks);
    let err = Cli::try_parse_from(["catch", "--experiment", path.to_str().unwrap()])
        .unwrap()
        .run
        .experiment(Game::Catch)
        .unwrap_err()
        .to_string();
    assert!(err.contains("is a pong experiment"), "{err}");
    // The location policy's settings: on Catch a sigma learned from 1.0 with location
    // entropy 0.01, 1M steps (the setting measured over seeds); on Pong the paper's fixed 0.1;
    // the other way on request; every way survives the trip through the flags.
    let catch = parse(&[]).run.experiment(Game::Catch).unwrap();
    assert!(catch.learn_location_sigma && catch.location_sigma == 1.0);
    assert_eq!(
        (catch.train.loc_ent_coef, catch.train.total_timesteps),
        (0.01, 1_000_000)
    );
    let pong = parse(&[]).run.experiment(Game::Pong).unwrap();
    assert!(!pong.learn_location_sigma && pong.train.loc_ent_coef == 0.0);
    let learned_catch = parse(&[
        "--fixed-location-sigma",
        "--location-sigma",
        "0.3",
        "--loc-ent-coef",
        "0",
    ])
    .run
    .experiment(Game::Catch)
    .unwrap();
    assert!(!learned_catch.learn_location_sigma && learned_catch.train.loc_ent_coef == 0.0);
    let off = parse(&["--fixed-location-sigma"])
        .run
        .experiment(Game::Catch)
        .unwrap();
    assert!(!off.learn_location_sigma);
    let learned = parse(&["--learn-location-sigma", "--location-sigma", "0.5"])
        .run
        .experiment(Game::Pong)
        .unwrap();
    assert!(learned.learn_location_sigma && learned.location_sigma == 0.5);
    for exp in [&catch, &learned_catch, &learned, &off] {
        assert_eq!(&through_a_file(exp), exp);
    }
    assert!(
        Cli::try_parse_from(["pong", "--learn-location-sigma", "--fixed-location-sigma"]).is_err()
    );
    assert!(matches!(
        parse(&["eval", "--run-dir", "x"]).command,
        Some(Command::Eval { .. })
    ));
}

#[test]
fn bad_settings_are_clear_errors() {
    let mut exp = Experiment::new(Game::Pong, Algo::Gbac);
    exp.patches = 4;
    exp.glimpse = 80;
    let err = exp.validate().unwrap_err().to_string();
    assert!(err.contains("glimpse 4p x 80"), "{err}");
    let mut exp = Experiment::new(Game::Catch, Algo::Gbac);
    exp.resize = true;
    assert!(
        exp.validate()
            .unwrap_err()
            .to_string()
            .contains("--resize is for Atari")
    );
    for kl in [-1.0, 0.0, f64::NAN] {
        let mut exp = Experiment::new(Game::Catch, Algo::Gbac);
        exp.train.target_kl = Some(kl);
        let err = exp.validate().unwrap_err().to_string();
        assert!(err.contains("--target-kl must be positive"), "{kl}: {err}");
    }
    // Errors name the flag to change and the offending value; negative values parse as
    // values (`--target-kl -1`), so the check, not the parser, answers.
    let exp = parse(&["--target-kl", "-1"])
        .run
        .experiment(Game::Pong)
        .unwrap();
    let err = exp.validate().unwrap_err().to_string();
    assert!(err.contains("--target-kl must be positive"), "{err}");
    assert!(err.contains("got -1"), "{err}");
    for (args, want) in [
        (
            vec!["--num-envs", "0"],
            "--num-envs must be positive, got 0",
        ),
        (
            vec!["--update-epochs", "0"],
            "--update-epochs must be positive, got 0",
        ),
        (
            vec!["--total-steps", "0"],
            "--total-steps must be positive, got 0",
        ),
        (
            vec!["--ent-coef", "nan"],
            "--ent-coef must be finite and not negative, got NaN",
        ),
        (
            vec!["--vf-coef", "-0.5"],
            "--vf-coef must be finite and not negative, got -0.5",
        ),
        (vec!["--gamma", "1.5"], "--gamma must be in [0, 1], got 1.5"),
        (
            vec!["--num-minibatches", "3"],
            "--num-envs (8) must be a multiple of --num-minibatches (3)",
        ),
    ] {
        let err = parse(&args)
            .run
            .experiment(Game::Pong)
            .unwrap()
            .validate()
            .unwrap_err()
            .to_string();
        assert!(err.contains(want), "{args:?}: {err}");
    }
    for bad in ["0", "0s", "-5m", "soon"] {
        let err = Cli::try_parse_from(["pong", "--checkpoint-every", bad])
            .unwrap_err()
            .to_string();
        assert!(err.contains("give updates"), "{bad}: {err}");
    }
    // A device this build has no backend for names the feature to build with.
    let cuda = parse(&["--device", "cuda"])
        .run
        .experiment(Game::Pong)
        .unwrap();
    assert_eq!(cuda.device, gbac::device::DeviceChoice::Cuda(0));
    if !cfg!(feature = "cuda") {
        let err = cuda.validate().unwrap_err().to_string();
        assert!(
            err.contains("--device cuda:0") && err.contains("--features cuda"),
            "{err}"
        );
    }
    let err = Cli::try_parse_from(["pong", "--device", "tpu"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("use cpu, cuda, cuda:N, wgpu or wgpu:N"),
        "{err}"
    );
    let err = parse(&["--env-timeout", "0"]).run.options().unwrap_err();
    assert!(err.to_string().contains("--env-timeout 0"), "{err}");
    let options = parse(&["--env-timeout", "2.5", "--checkpoint-every", "10m"])
        .run
        .options()
        .unwrap();
    assert_eq!(
        options.env_timeout,
        Some(std::time::Duration::from_millis(2500))
    );
    assert_eq!(
        options.checkpoint_every,
        gbac::ppo::CheckpointEvery::Seconds(600.0)
    );
    let dir = tempfile::tempdir().unwrap();
    let err = Experiment::new(Game::Catch, Algo::Gbac)
        .evaluate(dir.path())
        .unwrap_err()
        .to_string();
    assert!(err.contains("has no checkpoint to test"), "{err}");
    assert!(
        Experiment::load(dir.path())
            .unwrap_err()
            .to_string()
            .contains("not a gbac run directory")
    );
    assert!(write_report(&[dir.path().to_path_buf()], &dir.path().join("r")).is_err());
    // `report` and `diagnostics` on a folder without runs say so, naming the folder.
    for command in ["report", "diagnostics"] {
        let folder = dir.path().to_str().unwrap();
        let cli = Cli::try_parse_from(["catch", command, folder]).unwrap();
        let err = run(Game::Catch, cli).unwrap_err().to_string();
        assert!(
            err.contains("no run directory") && err.contains(folder),
            "{command}: {err}"
        );
    }
}

#[test]
fn the_sweep_skips_what_does_not_fit_and_writes_a_job_array() {
    let base = Experiment::new(Game::CarRacing, Algo::Gbac);
    let (runs, notes) = sweep::grid(&base, &[1, 2, 3], &[20, 40], &[1, 2], Path::new("runs/sw"));
    // 96x96: 3 patches of 40 need 160 pixels.
    assert_eq!(notes.len(), 1, "{notes:?}");
    assert!(notes[0].contains("3p x 40"));
    assert_eq!(runs.len(), 5 * 2);
    assert_eq!(
        runs[0].dir,
        PathBuf::from("runs/sw/car_racing-gbac-1p20-s1")
    );
    let script = sweep::slurm_script(
        &runs,
        "car_racing",
        Path::new("/home/a user/gbac"),
        Path::new("runs/sw"),
    );
    assert!(script.starts_with("#!/bin/bash\n"));
    assert!(script.contains("#SBATCH --array=0-9\n"));
    // Slurm signals the run before its time limit, so its checkpoint is fresh; a requeued
    // task runs the same command, which continues its own run.
    assert!(script.contains("#SBATCH --signal=B:TERM@300\n"), "{script}");
    assert!(script.contains("#SBATCH --requeue\n"), "{script}");
    assert!(script.contains("\nexec cargo run"), "{script}");
    assert!(
        script.contains("cd '/home/a user/gbac'\n"),
        "paths are quoted"
    );
    assert!(script.contains(
        "  9) ARGS=(--experiment runs/sw/experiments/car_racing-gbac-3p20-s2.json --run-dir runs/sw/car_racing-gbac-3p20-s2) ;;"
    ));
    assert!(script.contains("exec cargo run --release --example car_racing -- \"${ARGS[@]}\""));
    // Each task reads the experiment its file holds: the very value of the grid.
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("sw");
    let (runs, _) = sweep::grid(&base, &[1, 2, 3], &[20, 40], &[1, 2], &root);
    sweep::write_experiment_files(&runs, &root).unwrap();
    for run in &runs {
        let file = sweep::experiment_file(&root, &run.experiment);
        let cli =
            Cli::try_parse_from(["car_racing", "--experiment", file.to_str().unwrap()]).unwrap();
        assert_eq!(cli.run.experiment(Game::CarRacing).unwrap(), run.experiment);
    }
    // bash agrees that the script is well formed.
    let check = std::process::Command::new("bash")
        .args(["-n", "-c", &script])
        .status();
    if let Ok(status) = check {
        assert!(status.success());
    }
}

/// Two seeds of a short Catch run: trained, tested, reported with a table and pictures.
#[test]
fn a_short_multi_seed_catch_run_reports_a_table_and_pictures() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("seeds");
    let cli = Cli::try_parse_from([
        "catch",
        "seeds",
        "--seeds",
        "2",
        "--total-steps",
        "2048",
        "--eval-episodes",
        "4",
        "--run-dir",
        root.to_str().unwrap(),
    ])
    .unwrap();
    run(Game::Catch, cli).unwrap();
    for seed in [3, 4] {
        let run_dir = root.join(format!("catch-gbac-2p12-s{seed}"));
        let r = Results::load(&run_dir).unwrap();
        assert_eq!(
            (r.seed, r.test_episodes, r.algo.as_str()),
            (seed, 4, "gbac")
        );
        assert!(r.test_mean >= -5.0 && r.test_mean <= 5.0);
        assert_eq!(r.steps, 2048);
        for file in [
            "best.ckpt",
            "latest.ckpt",
            "metrics.jsonl",
            "episodes.jsonl",
            "results.json",
            "learning_curve.png",
            "update_diagnostics.png",
            "heatmap.png",
            "episode.gif",
        ] {
            let path = run_dir.join(file);
            assert!(
                path.metadata().map(|m| m.len() > 0).unwrap_or(false),
                "{} missing",
                path.display()
            );
        }
        assert_eq!(
            &std::fs::read(run_dir.join("heatmap.png")).unwrap()[1..4],
            b"PNG"
        );
        assert_eq!(
            &std::fs::read(run_dir.join("episode.gif")).unwrap()[..6],
            b"GIF89a"
        );
    }
    // Testing 0 episodes is refused, and the good results stay.
    let run_dir = root.join("catch-gbac-2p12-s3");
    let before = std::fs::read(run_dir.join("results.json")).unwrap();
    let eval0 = Cli::try_parse_from([
        "catch",
        "eval",
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--eval-episodes",
        "0",
    ])
    .unwrap();
    let err = run(Game::Catch, eval0).unwrap_err().to_string();
    assert!(err.contains("--eval-episodes is 0"), "{err}");
    assert_eq!(std::fs::read(run_dir.join("results.json")).unwrap(), before);
    eval_options_choose_the_checkpoint_and_the_output(&run_dir, &dir.path().join("eval"));
    an_exported_agent_is_checked_and_tested(&run_dir, &dir.path().join("export"));
    assert_eq!(std::fs::read(run_dir.join("results.json")).unwrap(), before);
    // A finished run is not overwritten by a new one; the same command continues it (here:
    // nothing left to train); resuming it uses its own settings.
    let exp = Experiment::load(&run_dir).unwrap();
    let again = exp.train(&run_dir, false).unwrap();
    assert_eq!(again.global_step, 2048);
    let mut other = exp.clone();
    other.glimpse = 8;
    let err = other.train(&run_dir, false).unwrap_err().to_string();
    assert!(
        err.contains("already holds a run with other settings"),
        "{err}"
    );
    let err = other.train(&run_dir, true).unwrap_err().to_string();
    assert!(err.contains("holds a run with other settings"), "{err}");
    assert!(err.contains("--glimpse (the run has 12, given 8)"), "{err}");
    let report = std::fs::read_to_string(root.join("report").join("report.md")).unwrap();
    assert!(
        report.contains("| GBAC (not in the paper) | 2p x 12 | - | - | 2 runs (seeds 3, 4), 2k |"),
        "both seeds in one row: {report}"
    );
    assert!(
        report.contains("![learning curve](catch-gbac-2px12-curve.png)"),
        "{report}"
    );
    assert!(
        root.join("report")
            .join("catch-gbac-2px12-curve.png")
            .is_file()
    );
    assert!(
        root.join("report")
            .join("catch-gbac-2px12-s3-heatmap.png")
            .is_file()
    );
    // The seeds' records, without checkpoints, report the same row and pictures.
    let records = dir.path().join("records");
    for seed in [3, 4] {
        let name = format!("catch-gbac-2p12-s{seed}");
        catch_cmd(&[
            "record",
            "--run-dir",
            root.join(&name).to_str().unwrap(),
            "--out",
            records.join(&name).to_str().unwrap(),
        ])
        .unwrap();
        let mut kept: Vec<String> = std::fs::read_dir(records.join(&name))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        kept.sort();
        assert_eq!(
            kept,
            [
                "episodes.jsonl",
                "experiment.json",
                "heatmap.png",
                "results.json",
                "starts.jsonl"
            ]
        );
    }
    let from_records = records.join("report");
    catch_cmd(&[
        "report",
        records.to_str().unwrap(),
        "--out",
        from_records.to_str().unwrap(),
    ])
    .unwrap();
    let again = std::fs::read_to_string(from_records.join("report.md")).unwrap();
    let row = |md: &str| {
        md.lines()
            .find(|l| l.starts_with("| GBAC (not in the paper) | 2p x 12 |"))
            .map(str::to_owned)
    };
    assert!(row(&again).is_some(), "{again}");
    assert_eq!(row(&again), row(&report));
    assert!(from_records.join("catch-gbac-2px12-curve.png").is_file());
    assert!(
        from_records
            .join("catch-gbac-2px12-s3-heatmap.png")
            .is_file()
    );
    let untested = dir.path().join("untested");
    std::fs::create_dir_all(&untested).unwrap();
    std::fs::copy(
        run_dir.join(gbac::experiment::EXPERIMENT_FILE),
        untested.join(gbac::experiment::EXPERIMENT_FILE),
    )
    .unwrap();
    let err = gbac::experiment::record::write(&untested, &records.join("x"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("only a tested run is recorded"), "{err}");
    // Recorded again over seed 3's record, a run without the optional files leaves none of
    // the old ones behind (an old starts.jsonl would say the wrong CPUs trained it).
    let bare = dir.path().join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    for file in gbac::experiment::record::RECORD_FILES {
        std::fs::copy(root.join("catch-gbac-2p12-s3").join(file), bare.join(file)).unwrap();
    }
    let old = records.join("catch-gbac-2p12-s3");
    gbac::experiment::record::write(&bare, &old).unwrap();
    for file in gbac::experiment::record::RECORD_FILES_IF_ANY {
        assert!(!old.join(file).exists(), "{file} left behind");
    }
    // Both seeds' updates in one diagnostics picture, found under their parent; a run
    // without an update yet is an error that says so (a folder without runs: above).
    let out = root.join("diag").join("both.png");
    let diagnostics = |dirs: &[&Path], out: &Path| {
        let mut args = vec!["catch".to_owned(), "diagnostics".to_owned()];
        args.extend(dirs.iter().map(|d| d.display().to_string()));
        args.extend(["--out".to_owned(), out.display().to_string()]);
        run(Game::Catch, Cli::try_parse_from(args).unwrap())
    };
    diagnostics(&[&root], &out).unwrap();
    assert!(is_png(&out));
    let fresh = dir.path().join("fresh-run");
    std::fs::create_dir_all(&fresh).unwrap();
    std::fs::copy(
        run_dir.join(gbac::experiment::EXPERIMENT_FILE),
        fresh.join(gbac::experiment::EXPERIMENT_FILE),
    )
    .unwrap();
    std::fs::write(fresh.join("metrics.jsonl"), "").unwrap();
    let err = diagnostics(&[&fresh], &out).unwrap_err().to_string();
    assert!(err.contains("no update in its metrics.jsonl"), "{err}");
    // The seeds' command again with --resume passes over the finished and tested seeds
    // (nothing trains, nothing is tested again) and reports them; a longer plan is trained
    // and tested.
    let seeds_again = |total: &str, seeds: &str| {
        catch_cmd(&[
            "seeds",
            "--seeds",
            seeds,
            "--total-steps",
            total,
            "--eval-episodes",
            "4",
            "--run-dir",
            root.to_str().unwrap(),
            "--resume",
        ])
        .unwrap();
    };
    let tested_at = |seed: u64| {
        let path = root
            .join(format!("catch-gbac-2p12-s{seed}"))
            .join("results.json");
        (
            std::fs::read(&path).unwrap(),
            path.metadata().unwrap().modified().unwrap(),
        )
    };
    let (s3, s4) = (tested_at(3), tested_at(4));
    std::fs::remove_file(root.join("report").join("report.md")).unwrap();
    seeds_again("2048", "2");
    assert_eq!((tested_at(3), tested_at(4)), (s3.clone(), s4.clone()));
    let report = std::fs::read_to_string(root.join("report").join("report.md")).unwrap();
    assert!(report.contains("2 runs (seeds 3, 4), 2k"), "{report}");
    seeds_again("3072", "1");
    assert_eq!(Results::load(&run_dir).unwrap().steps, 3072);
    // Each start says where it trained from, on which CPU; one kind is one span.
    let starts = gbac::experiment::starts::read(&run_dir).unwrap();
    let here = gbac::experiment::starts::Start::here(0);
    assert_eq!(
        starts
            .iter()
            .map(|s| (s.global_step, s.simd.as_str(), s.cpu.as_str()))
            .collect::<Vec<_>>(),
        [
            (0, here.simd.as_str(), here.cpu.as_str()),
            (2048, here.simd.as_str(), here.cpu.as_str())
        ]
    );
    let report = std::fs::read_to_string(root.join("report").join("report.md")).unwrap();
    assert!(
        report.contains(&format!("| {} ({}) 0-3k |", here.simd, here.cpu)),
        "{report}"
    );
    assert_ne!(tested_at(3).1, s3.1, "the longer plan is tested");
    assert_eq!(tested_at(4), s4, "seed 4 is not in the command");
}

/// The Catch example's command line with `args`, run.
fn catch_cmd(args: &[&str]) -> gbac::experiment::Result<()> {
    let cli = Cli::try_parse_from(["catch"].iter().chain(args)).unwrap();
    run(Game::Catch, cli)
}

fn catch_eval(args: &[&str]) -> gbac::experiment::Result<()> {
    let cli = Cli::try_parse_from(["catch", "eval"].iter().chain(args)).unwrap();
    run(Game::Catch, cli)
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.get(1..4) == Some(b"PNG"))
}

/// `eval --checkpoint latest|PATH --out DIR --frame T` on a finished Catch run (`run_dir`),
/// and on a directory without training logs (`scratch` is free to write).
fn eval_options_choose_the_checkpoint_and_the_output(run_dir: &Path, scratch: &Path) {
    let rd = run_dir.to_str().unwrap();
    // The latest checkpoint, into a folder of its own, with one frame drawn.
    catch_eval(&[
        "--run-dir",
        rd,
        "--checkpoint",
        "latest",
        "--eval-episodes",
        "2",
        "--frame",
        "3",
    ])
    .unwrap();
    let out = run_dir.join("eval-latest");
    let r = Results::load(&out).unwrap();
    assert_eq!(
        (r.checkpoint.as_str(), r.test_episodes, r.steps),
        ("latest.ckpt", 2, 2048)
    );
    for file in ["learning_curve.png", "heatmap.png", "frame-3.png"] {
        assert!(
            is_png(&out.join(file)),
            "{file} missing in {}",
            out.display()
        );
    }
    assert!(out.join("episode.gif").is_file());

    // A directory with the experiment and a checkpoint alone (as a pretrained agent is):
    // tested, with no learning curve to draw.
    let bare = scratch.join("bare");
    std::fs::create_dir_all(&bare).unwrap();
    for file in ["experiment.json", "best.ckpt"] {
        std::fs::copy(run_dir.join(file), bare.join(file)).unwrap();
    }
    let b = bare.to_str().unwrap();
    catch_eval(&["--run-dir", b, "--eval-episodes", "2"]).unwrap();
    let r = Results::load(&bare).unwrap();
    assert_eq!((r.checkpoint.as_str(), r.test_episodes), ("best.ckpt", 2));
    assert!(!bare.join("learning_curve.png").exists());
    assert!(is_png(&bare.join("heatmap.png")));

    // A checkpoint file by its path, results where --out says.
    let weights = scratch.join("weights.ckpt");
    std::fs::copy(run_dir.join("best.ckpt"), &weights).unwrap();
    let elsewhere = scratch.join("elsewhere");
    catch_eval(&[
        "--run-dir",
        rd,
        "--checkpoint",
        weights.to_str().unwrap(),
        "--out",
        elsewhere.to_str().unwrap(),
        "--eval-episodes",
        "2",
    ])
    .unwrap();
    let r = Results::load(&elsewhere).unwrap();
    assert_eq!(r.checkpoint, weights.display().to_string());
    assert!(is_png(&elsewhere.join("learning_curve.png")));

    // Clear errors: a missing file, a missing latest, a frame past the episode's end.
    let err = catch_eval(&["--run-dir", rd, "--checkpoint", "nope.ckpt"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--checkpoint nope.ckpt: no such file"),
        "{err}"
    );
    let err = catch_eval(&["--run-dir", b, "--checkpoint", "latest"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("has no latest.ckpt to test (it has only best.ckpt)"),
        "{err}"
    );
    let err = catch_eval(&["--run-dir", b, "--eval-episodes", "1", "--frame", "100000"])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--frame 100000: the recorded test episode has"),
        "{err}"
    );
}

/// `export` writes a run's agent (weights without optimiser or game state, the experiment,
/// SHA256SUMS); `eval` tests it from there; a damaged file is named; `eval --pretrained`
/// says where this checkout's agent would be when it ships none.
fn an_exported_agent_is_checked_and_tested(run_dir: &Path, scratch: &Path) {
    use gbac::experiment::pretrained;
    let agent = scratch.join("agent");
    let cli = Cli::try_parse_from([
        "catch",
        "export",
        "--run-dir",
        run_dir.to_str().unwrap(),
        "--out",
        agent.to_str().unwrap(),
    ])
    .unwrap();
    run(Game::Catch, cli).unwrap();
    let mut files: Vec<String> = std::fs::read_dir(&agent)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    assert_eq!(files, ["SHA256SUMS", "best.ckpt", "experiment.json"]);
    let ckpt = gbac::ppo::Checkpoint::load(&agent.join("best.ckpt")).unwrap();
    assert!(ckpt.optim_main.is_empty() && ckpt.env_state.is_empty());
    let original = gbac::ppo::Checkpoint::load(&run_dir.join("best.ckpt")).unwrap();
    assert!(ckpt.model == original.model);
    pretrained::verify(&agent).unwrap();
    let sums = std::fs::read_to_string(agent.join("SHA256SUMS")).unwrap();
    assert_eq!(sums.lines().count(), 2);
    assert!(
        sums.lines()
            .all(|l| l.len() > 66 && l.as_bytes()[64..66] == *b"  "),
        "{sums}"
    );
    // Tested from there, like a run (no training episodes: no learning curve).
    let out = scratch.join("tested");
    catch_eval(&[
        "--run-dir",
        agent.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--eval-episodes",
        "2",
    ])
    .unwrap();
    assert_eq!(Results::load(&out).unwrap().test_episodes, 2);
    assert!(!out.join("learning_curve.png").exists());
    // One flipped byte of the weights is named.
    let path = agent.join("best.ckpt");
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.len() / 2;
    bytes[at] ^= 1;
    std::fs::write(&path, &bytes).unwrap();
    let err = pretrained::verify(&agent).unwrap_err().to_string();
    assert!(
        err.contains("best.ckpt: its SHA-256 is") && err.contains("damaged"),
        "{err}"
    );
    // This checkout ships no Catch agent.
    assert!(!pretrained::shipped(Game::Catch).exists());
    let err = catch_eval(&["--pretrained"]).unwrap_err().to_string();
    assert!(
        err.contains("ships no pretrained catch agent") && err.contains("assets/pretrained/catch"),
        "{err}"
    );
}

/// The Pong agent this repository ships (`assets/pretrained/pong`, from GBAC 3p x 40's seed-1
/// run planned for 15M): its sums check out, its weights fit the model its experiment
/// describes, and it acts on Pong's frames. Its 100-episode test is `cargo run --release
/// --example pong -- eval --pretrained` (docs/results.md gives its figures).
#[test]
fn the_shipped_pong_agent_checks_out_and_acts() {
    use gbac::experiment::{TrainedAgent, pretrained};
    use gbac::spaces::Actions;
    let dir = pretrained::shipped(Game::Pong);
    pretrained::verify(&dir).unwrap();
    let exp = Experiment::load(&dir).unwrap();
    assert_eq!((exp.algo, exp.patches, exp.glimpse), (Algo::Gbac, 3, 40));
    assert_eq!((exp.train.seed, exp.train.total_timesteps), (1, 15_000_000));
    let mut agent = TrainedAgent::open(&dir).unwrap();
    let best = agent.checkpoint_meta().best_avg_return;
    assert!(best.is_some_and(|b| b > 19.0), "{best:?}");
    let shape = agent.frame_shape();
    assert_eq!((shape.height, shape.width), (210, 160));
    let frames = vec![0u8; 2 * shape.channels * shape.height * shape.width];
    let step = agent.act(&frames, &[true, true]).unwrap();
    match &step.actions {
        Actions::Discrete(a) => assert!(a.len() == 2 && a.iter().all(|&a| a < 6), "{a:?}"),
        other => panic!("Pong's actions are discrete, not {other:?}"),
    }
    let locations = step.glimpse_locations.unwrap();
    assert!(
        locations.iter().flatten().all(|c| (-1.0..=1.0).contains(c)),
        "{locations:?}"
    );
}

/// A run that stopped before its first checkpoint (killed in update 1, a missing Python, a
/// bad coefficient) is not a dead end: the same command starts it again, and so does
/// `--resume`; what the lost attempt logged is dropped; a different run is still refused.
#[test]
fn a_run_that_stopped_before_its_first_checkpoint_starts_again() {
    let dir = tempfile::tempdir().unwrap();
    let mut exp = Experiment::new(Game::Catch, Algo::Gbac);
    exp.train.total_timesteps = 2048;
    exp.eval_episodes = 2;
    for resume in [false, true] {
        let run_dir = dir.path().join(format!("run-{resume}"));
        // What a run leaves when it dies in its first update: its settings and a partial
        // metrics line, no checkpoint.
        exp.save(&run_dir).unwrap();
        std::fs::write(run_dir.join("metrics.jsonl"), "{\"update\":1,\"global_st").unwrap();
        let summary = exp.train(&run_dir, resume).unwrap();
        assert_eq!(summary.global_step, 2048, "resume {resume}");
        assert!(run_dir.join("latest.ckpt").is_file());
        let metrics = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap();
        assert_eq!(metrics.lines().count() as u64, summary.updates);
        for line in metrics.lines() {
            serde_json::from_str::<serde_json::Value>(line).unwrap();
        }
    }
    let run_dir = dir.path().join("other");
    exp.save(&run_dir).unwrap();
    let mut other = exp.clone();
    other.glimpse = 8;
    let err = other.train(&run_dir, false).unwrap_err().to_string();
    assert!(err.contains("stopped before its first checkpoint"), "{err}");
}

fn catch_cli(run_dir: &Path, extra: &[&str]) -> Cli {
    let mut args = vec!["catch", "--run-dir", run_dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    Cli::try_parse_from(args).unwrap()
}

/// Step counts round up to whole rollouts (and the summary says so); `--resume
/// --total-steps` extends a run; other flags given with `--resume` must match the run, or
/// the resume is refused naming them; a length below what was trained is refused.
#[test]
fn resume_extends_a_run_and_refuses_flags_that_would_change_it() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    // 2,000 steps is not a whole number of 8 x 32 rollouts: 8 updates, 2,048 steps, train.
    let first = ["--total-steps", "2000", "--eval-episodes", "2"];
    let exp = catch_cli(&run_dir, &first)
        .run
        .experiment(Game::Catch)
        .unwrap();
    assert!(
        exp.summary_line()
            .contains("2048 steps (8 updates of 8 envs x 32)")
    );
    run(Game::Catch, catch_cli(&run_dir, &first)).unwrap();
    assert_eq!(Results::load(&run_dir).unwrap().steps, 2048);

    // Extend it: the same parameters go on, experiment.json and config.json follow.
    run(
        Game::Catch,
        catch_cli(&run_dir, &["--resume", "--total-steps", "3072"]),
    )
    .unwrap();
    let meta = gbac::ppo::Checkpoint::load_meta(&run_dir.join("latest.ckpt")).unwrap();
    assert_eq!((meta.update, meta.global_step), (12, 3072));
    assert_eq!(Results::load(&run_dir).unwrap().steps, 3072);
    assert_eq!(
        Experiment::load(&run_dir).unwrap().train.total_timesteps,
        3072
    );
    let metrics = std::fs::read_to_string(run_dir.join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 12);

    // A flag that would change the run is refused, naming it and both values; one that
    // matches the run (the seed it was started with) is fine.
    let err = run(
        Game::Catch,
        catch_cli(
            &run_dir,
            &["--resume", "--learning-rate", "0.01", "--patches", "1"],
        ),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("--learning-rate (the run has 0.001, given 0.01)")
            && err.contains("--patches (the run has 2, given 1)"),
        "{err}"
    );
    let err = run(
        Game::Catch,
        catch_cli(&run_dir, &["--resume", "--total-steps", "1024"]),
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("has already trained 3072 steps"), "{err}");
    run(
        Game::Catch,
        catch_cli(
            &run_dir,
            &["--resume", "--seed", "3", "--eval-episodes", "1"],
        ),
    )
    .unwrap();
    assert_eq!(Results::load(&run_dir).unwrap().test_episodes, 1);
}

/// An error that stops a run after a checkpoint ends with where the checkpoint is and the
/// `--resume` line; a damaged checkpoint is named, with no advice to resume from it.
#[test]
fn a_failed_run_says_where_its_checkpoint_is() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    assert_eq!(gbac::experiment::cli::resume_hint(&run_dir), None);
    let args = ["--total-steps", "512", "--eval-episodes", "1"];
    run(Game::Catch, catch_cli(&run_dir, &args)).unwrap();
    assert_eq!(
        gbac::experiment::cli::resume_hint(&run_dir).unwrap(),
        format!(
            "the last checkpoint (update 2, 512 steps) is in {}; continue with --run-dir {} --resume",
            run_dir.display(),
            run_dir.display()
        )
    );
    let latest = run_dir.join("latest.ckpt");
    let mut bytes = std::fs::read(&latest).unwrap();
    let n = bytes.len();
    bytes[n - 20] ^= 1;
    std::fs::write(&latest, bytes).unwrap();
    let err = run(
        Game::Catch,
        catch_cli(&run_dir, &["--resume", "--total-steps", "1024"]),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("latest.ckpt") && err.contains("is damaged"),
        "{err}"
    );
    assert!(!err.contains("continue with"), "{err}");
}

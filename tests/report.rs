//! `report` writes the paper's tables from a folder of run directories: the grouping (game,
//! model, input: a glimpse, the full frame or the resized one), the paper's figure beside
//! each row, the mean +- std over the finished runs only, the unfinished runs marked in
//! rows of their own, runs without `results.json` (still training, or never tested) read
//! from their latest checkpoint and marked, the JSON beside the markdown, a curve per row.
//! The runs here are made up (an `experiment.json`, a `results.json` or a checkpoint's
//! counters, and a few episodes), so that every figure of the report can be computed by hand.
#![cfg(feature = "runner")]

use std::path::{Path, PathBuf};

use gbac::experiment::report::{build_report, paper_tables, write_report};
use gbac::experiment::{Algo, Experiment, Game, Results};
use gbac::ppo::{Checkpoint, CheckpointMeta, RunDir};

/// A made-up Pong run: `plan` steps planned, `steps` trained, tested at `test`, its best
/// training average `train`.
fn run(
    root: &Path,
    name: &str,
    exp: &Experiment,
    steps: u64,
    train: f64,
    test: (f64, f64),
) -> PathBuf {
    let dir = root.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    exp.save(&dir).unwrap();
    let results = Results {
        game: exp.game_name(),
        env_id: exp.env_id().into(),
        algo: exp.algo.name().into(),
        patches: exp.algo.has_glimpse().then_some(exp.patches),
        glimpse: exp.algo.has_glimpse().then_some(exp.glimpse),
        seed: exp.train.seed,
        train_max_avg: Some(train),
        test_mean: test.0,
        test_std: test.1,
        test_episodes: 100,
        checkpoint: "best.ckpt".into(),
        steps,
        wall_time_s: steps as f64 / 500.0,
        steps_per_s: 500.0,
        parameters: 1,
        pixels_per_step: exp.pixels_per_step(),
    };
    std::fs::write(
        dir.join("results.json"),
        serde_json::to_vec_pretty(&results).unwrap(),
    )
    .unwrap();
    // Episodes every quarter of the steps trained, rising to the training average.
    let episodes: String = (1..=4)
        .map(|k| {
            format!(
                "{{\"global_step\":{},\"episodic_return\":{},\"episodic_length\":800}}\n",
                steps * k / 4,
                train * k as f64 / 4.0
            )
        })
        .collect();
    std::fs::write(dir.join("episodes.jsonl"), episodes).unwrap();
    dir
}

/// A made-up run that has no `results.json`: still training (or never tested), only its
/// latest checkpoint's counters (`steps` trained, best training average `train`).
fn untested(root: &Path, name: &str, exp: &Experiment, steps: u64, train: f64) -> PathBuf {
    let dir = root.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    exp.save(&dir).unwrap();
    let meta = CheckpointMeta {
        update: steps / 1024,
        global_step: steps,
        episodes: 4,
        recent_returns: vec![train; 4],
        recent_lengths: vec![800; 4],
        best_avg_return: Some(train),
        elapsed_s: steps as f64 / 400.0,
        config: exp.train.clone(),
        obs_norm: None,
        env_statistics: None,
    };
    let checkpoint = Checkpoint {
        meta,
        model: Vec::new(),
        optim_main: Vec::new(),
        optim_location: Vec::new(),
        env_state: Vec::new(),
        rollout_state: Vec::new(),
    };
    checkpoint.save(&RunDir::new(&dir).latest()).unwrap();
    dir
}

fn pong(algo: Algo, seed: u64, resize: bool) -> Experiment {
    let mut exp = Experiment::new(Game::Pong, algo);
    exp.train.seed = seed;
    exp.train.total_timesteps = 8 * 128 * 10;
    exp.resize = resize;
    exp
}

#[test]
fn the_paper_tables_are_read_whole() {
    let games: Vec<&str> = paper_tables().iter().map(|g| g.game.as_str()).collect();
    assert_eq!(games, ["pong", "space_invaders", "car_racing"]);
    let rows: Vec<usize> = paper_tables().iter().map(|g| g.rows.len()).collect();
    assert_eq!(rows, [9, 9, 6]);
    let steps: Vec<u64> = paper_tables().iter().map(|g| g.steps).collect();
    assert_eq!(steps, [15_000_000, 20_000_000, 5_000_000]);
}

#[test]
fn report_writes_the_papers_table_over_finished_runs_and_marks_the_unfinished() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let plan = pong(Algo::Gbac, 1, false).train.steps_to_train();
    assert_eq!(plan, 10_240);
    let dirs = vec![
        run(
            root,
            "g1",
            &pong(Algo::Gbac, 1, false),
            plan,
            19.0,
            (18.0, 2.0),
        ),
        run(
            root,
            "g2",
            &pong(Algo::Gbac, 2, false),
            plan,
            21.0,
            (20.0, 1.0),
        ),
        // Stopped at 40% of its plan: marked, not averaged in.
        run(
            root,
            "g3",
            &pong(Algo::Gbac, 3, false),
            4_096,
            -13.0,
            (-12.0, 4.0),
        ),
        run(
            root,
            "r1",
            &pong(Algo::PpoRandom, 1, false),
            plan,
            -19.9,
            (-20.2, 0.8),
        ),
        // PPO on the full frame and on 84x84: two rows, each beside its paper figure.
        run(
            root,
            "p-full",
            &pong(Algo::Ppo, 1, false),
            plan,
            20.5,
            (20.0, 0.5),
        ),
        run(
            root,
            "p-84",
            &pong(Algo::Ppo, 1, true),
            plan,
            20.9,
            (20.7, 0.3),
        ),
        // Not in the paper.
        {
            let mut exp = pong(Algo::Gbac, 1, false);
            exp.patches = 2;
            exp.glimpse = 20;
            run(root, "g-2p20", &exp, plan, -19.0, (-20.0, 1.0))
        },
        // Still training (no results.json): its checkpoint's steps, marked, not averaged in.
        untested(root, "g4", &pong(Algo::Gbac, 4, false), 3_072, -15.5),
        // Trained its whole plan but not tested yet: marked, not averaged in either.
        untested(root, "g5", &pong(Algo::Gbac, 5, false), plan, 17.0),
        root.join("nothing-here"),
    ];
    std::fs::create_dir_all(root.join("nothing-here")).unwrap();
    // g4 started on one CPU kind, was resumed on another at 2,048 steps and again on the
    // first at 1,024 (from an older checkpoint): the second kind's steps are gone.
    let start = |step: u64, simd: &str| {
        format!(
            "{{\"global_step\":{step},\"unix_time\":0,\"cpu\":\"EPYC\",\"simd\":\"{simd}\",\"binary\":\"pong\",\"version\":\"0\"}}\n"
        )
    };
    std::fs::write(
        root.join("g4").join("starts.jsonl"),
        start(0, "AVX2") + &start(2048, "AVX-512") + &start(1024, "AVX2") + &start(2048, "AVX-512"),
    )
    .unwrap();

    let report = build_report(&dirs).unwrap();
    assert_eq!(report.games.len(), 1);
    let t = &report.games[0];
    assert_eq!((t.game.as_str(), t.paper_steps), ("pong", Some(15_000_000)));
    let names: Vec<(String, String)> = t
        .rows
        .iter()
        .map(|r| (r.algo.clone(), r.input.clone()))
        .collect();
    let expected = [
        ("ppo", "resized 84x84"),
        ("ppo", "full 210x160 frame"),
        ("ppo-lstm", "resized 84x84"),
        ("ppo-lstm", "full 210x160 frame"),
        ("gbac", "1p x 160"),
        ("gbac", "2p x 80"),
        ("gbac", "3p x 40"),
        ("gbac", "4p x 20"),
        ("ppo-random", "3p x 40"),
        ("gbac", "2p x 20"),
    ];
    let expected: Vec<(String, String)> = expected
        .iter()
        .map(|(a, i)| (a.to_string(), i.to_string()))
        .collect();
    assert_eq!(names, expected);

    let row = |algo: &str, input: &str| {
        t.rows
            .iter()
            .find(|r| r.algo == algo && r.input == input)
            .unwrap()
    };
    // GBAC 3p x 40: seeds 1 and 2 averaged (population std over runs), seed 3 apart.
    let g = row("gbac", "3p x 40");
    assert_eq!(g.paper.as_ref().unwrap().test, [19.82, 0.88]);
    let over = g.gbac.as_ref().unwrap();
    assert_eq!((over.runs, over.seeds.as_slice()), (2, &[1, 2][..]));
    assert_eq!(over.test, [19.0, 1.0]);
    assert_eq!(over.max_train_avg, Some([20.0, 1.0]));
    assert_eq!(g.runs.len(), 5);
    let unfinished: Vec<_> = g.runs.iter().filter(|r| !r.finished).collect();
    assert_eq!(unfinished.len(), 2);
    let apart: Vec<(u64, &str)> = g
        .runs
        .iter()
        .filter(|r| !r.averaged())
        .map(|r| (r.seed, r.status()))
        .collect();
    assert_eq!(
        apart,
        [
            (3, "unfinished"),
            (4, "unfinished, not tested"),
            (5, "not tested")
        ]
    );
    let g4 = &g.runs[3];
    assert_eq!(
        (g4.steps, g4.max_train_avg, g4.test, g4.parameters),
        (3_072, Some(-15.5), None, None)
    );
    assert!((g4.steps_per_s - 400.0).abs() < 1e-9, "{}", g4.steps_per_s);
    let spans: Vec<(u64, u64, &str)> = g4
        .trained_on
        .iter()
        .map(|s| (s.from, s.to, s.simd.as_str()))
        .collect();
    assert_eq!(spans, [(0, 2048, "AVX2"), (2048, 3072, "AVX-512")]);
    assert!(
        g.runs[0].trained_on.is_empty(),
        "no starts.jsonl: nothing said"
    );
    assert_eq!(
        (
            unfinished[0].seed,
            unfinished[0].steps,
            unfinished[0].planned_steps
        ),
        (3, 4_096, 10_240)
    );
    // The inputs are told apart and matched to the paper's rows.
    let p84 = row("ppo", "resized 84x84");
    assert_eq!(p84.paper.as_ref().unwrap().test, [20.98, 0.02]);
    assert_eq!(p84.runs[0].pixels_per_step, 84 * 84);
    assert_eq!(p84.gbac.as_ref().unwrap().test, [20.7, 0.0]);
    let full = row("ppo", "full 210x160 frame");
    assert_eq!(full.paper.as_ref().unwrap().test, [20.83, 0.13]);
    assert_eq!(full.runs[0].pixels_per_step, 210 * 160);
    assert!(row("gbac", "2p x 20").paper.is_none());
    assert!(row("ppo-lstm", "full 210x160 frame").runs.is_empty());
    assert_eq!(report.skipped.len(), 1);
    assert!(
        report.skipped[0].contains("nothing-here"),
        "{:?}",
        report.skipped
    );

    // The files: markdown, JSON with the same figures, one curve per row with runs.
    let out = root.join("report");
    let md = std::fs::read_to_string(write_report(&dirs, &out).unwrap()).unwrap();
    assert!(
        md.contains("| GBAC | 3p x 40 | 20.06 +- 0.44 | 19.82 +- 0.88 | 2 runs (seeds 1, 2), 10k | +20.00 +- 1.00 | +19.00 +- 1.00 |"),
        "{md}"
    );
    assert!(
        md.contains("| GBAC, seed 3 **(unfinished)** | 3p x 40 | - | - | 1 run, 4k of its 10k plan | -13.00 | -12.00 +- 4.00 (over episodes) |"),
        "{md}"
    );
    assert!(
        md.contains("| PPO | resized 84x84 | 21.00 +- 0.01 | 20.98 +- 0.02 | 1 run (seed 1), 10k | +20.90 | +20.70 +- 0.30 (over episodes) |"),
        "{md}"
    );
    assert!(
        md.contains(
            "| PPO+LSTM | full 210x160 frame | 20.03 +- 0.23 | 19.85 +- 0.39 | none | - | - |"
        ),
        "{md}"
    );
    assert!(md.contains("| GBAC (not in the paper) | 2p x 20 |"), "{md}");
    assert!(
        md.contains("| `g3` | GBAC, 3p x 40 | 3 | 4k / 10k (unfinished) |"),
        "{md}"
    );
    assert!(
        md.contains("| GBAC, seed 4 **(unfinished, not tested)** | 3p x 40 | - | - | 1 run, 3k of its 10k plan | -15.50 | not tested |"),
        "{md}"
    );
    assert!(
        md.contains(
            "| GBAC, seed 5 **(not tested)** | 3p x 40 | - | - | 1 run, 10k | +17.00 | not tested |"
        ),
        "{md}"
    );
    let pixels = pong(Algo::Gbac, 4, false).pixels_per_step();
    assert!(
        md.contains(&format!(
            "| `g4` | GBAC, 3p x 40 | 4 | 3k / 10k (unfinished) | -15.50 | not tested | - | 400 | {pixels} | - | AVX2 (EPYC) 0-2k; AVX-512 (EPYC) 2k-3k |"
        )),
        "{md}"
    );
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let rows = json["games"][0]["rows"].as_array().unwrap();
    let g3 = rows
        .iter()
        .find(|r| r["algo"] == "gbac" && r["input"] == "3p x 40")
        .unwrap();
    assert_eq!(g3["gbac"]["test"], serde_json::json!([19.0, 1.0]));
    assert_eq!(g3["runs"][2]["finished"], false);
    assert_eq!(g3["runs"][3]["test"], serde_json::Value::Null);
    for r in rows {
        let has_runs = !r["runs"].as_array().unwrap().is_empty();
        assert_eq!(r["curve"].is_string(), has_runs, "{r}");
        if let Some(curve) = r["curve"].as_str() {
            let png = std::fs::read(out.join(curve)).unwrap();
            assert_eq!(&png[1..4], b"PNG", "{curve}");
            assert!(
                md.contains(&format!("![learning curve]({curve})")),
                "{curve}"
            );
        }
    }
}

#[test]
fn runs_of_other_settings_are_rows_of_their_own_named_by_what_differs() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    let plan = pong(Algo::Gbac, 1, false).train.steps_to_train();
    // Two seeds of the defaults, one of them on other update shards (that parts no rows),
    // and two seeds with a KL stop: two rows, each its own mean, never one mean over four.
    let sharded = {
        let mut exp = pong(Algo::Gbac, 2, false);
        exp.train.update_shards = 2;
        exp.eval_episodes = 10;
        exp
    };
    let kl = |seed| {
        let mut exp = pong(Algo::Gbac, seed, false);
        exp.train.target_kl = Some(0.03);
        exp
    };
    let dirs = vec![
        run(
            root,
            "d1",
            &pong(Algo::Gbac, 1, false),
            plan,
            19.0,
            (18.0, 2.0),
        ),
        run(root, "d2", &sharded, plan, 21.0, (20.0, 1.0)),
        run(root, "k1", &kl(1), plan, 10.0, (9.0, 1.0)),
        run(root, "k2", &kl(2), plan, 12.0, (11.0, 1.0)),
    ];
    let report = build_report(&dirs).unwrap();
    let rows: Vec<_> = report.games[0]
        .rows
        .iter()
        .filter(|r| r.algo == "gbac" && r.input == "3p x 40")
        .collect();
    let named: Vec<(Option<&str>, Vec<u64>, [f64; 2])> = rows
        .iter()
        .map(|r| {
            let over = r.gbac.as_ref().unwrap();
            (r.settings.as_deref(), over.seeds.clone(), over.test)
        })
        .collect();
    assert_eq!(
        named,
        [
            (Some("target_kl 0.03"), vec![1, 2], [10.0, 1.0]),
            (Some("target_kl none"), vec![1, 2], [19.0, 1.0]),
        ]
    );
    // Both stand beside the paper's figure, named in the table, each with its own curve.
    assert!(rows.iter().all(|r| r.paper.is_some()));
    let out = root.join("report");
    let md = std::fs::read_to_string(write_report(&dirs, &out).unwrap()).unwrap();
    assert!(
        md.contains("| GBAC, target_kl 0.03 | 3p x 40 | 20.06 +- 0.44 | 19.82 +- 0.88 | 2 runs (seeds 1, 2), 10k | +11.00 +- 1.00 | +10.00 +- 1.00 |"),
        "{md}"
    );
    assert!(md.contains("| GBAC, target_kl none | 3p x 40 |"), "{md}");
    for curve in [
        "pong-gbac-3px40-target_kl-0.03-curve.png",
        "pong-gbac-3px40-target_kl-none-curve.png",
    ] {
        assert!(out.join(curve).is_file(), "{curve}: {md}");
        assert!(md.contains(&format!("![learning curve]({curve})")), "{md}");
    }
    assert!(md.contains("### GBAC, 3p x 40 (target_kl 0.03)"), "{md}");
    // The runs' table names each run's row, settings included.
    for (run, row) in [
        ("d2", "GBAC, 3p x 40 (target_kl none)"),
        ("k1", "GBAC, 3p x 40 (target_kl 0.03)"),
    ] {
        assert!(md.contains(&format!("| `{run}` | {row} |")), "{md}");
    }
}

//! The location-credit diagnostics. On the Cue task: the action learner reads the cue when
//! the glimpse sits on it, random glimpses stay near chance, GBAC finds the cue on the suite's
//! two seeds, and the per-update diagnostics say how often the glimpses saw it. On the
//! glimpse-matters Catch: GBAC beats random glimpses. `cargo run --release --example
//! location_credit -- --task cue` (and `--task catch`) run the 5-seed tables of docs/ppo.md
//! ("Learning where to look"). The tests run side by side.
#![cfg(feature = "runner")]

use gbac::envs::native::CueConfig;
use gbac::experiment::credit::{CreditRun, Model, Settings, Task};

/// The seeds the suite runs (the documented command runs 1 to 5).
const SEEDS: [u64; 2] = [1, 2];

/// How far above chance random glimpses may score on Cue's training return, and so the line
/// GBAC's must clear: the two tests cannot both pass with the same return.
const RANDOM_MARGIN: f64 = 1.2;

fn runs(settings: &Settings, model: Model) -> Vec<CreditRun> {
    SEEDS
        .iter()
        .map(|&seed| settings.run(model, seed).unwrap())
        .collect()
}

/// The action learner's own ceiling: with the glimpse fixed on the cue it reads it, on every
/// seed, and the diagnostics see the cue on every step.
#[test]
fn a_glimpse_on_the_cue_reads_it() {
    let cue = CueConfig::default();
    let settings = Settings {
        total_steps: 39_936, // 156 updates
        test_episodes: 50,
        ..Settings::new(Task::Cue)
    };
    for run in runs(&settings, Model::Fixed) {
        println!(
            "Cue, glimpse fixed on the cue, seed {}: train {:.2}, test {:.2} (all-seeing optimum {})",
            run.seed, run.train_return, run.test_greedy, cue.steps
        );
        assert!(
            run.test_greedy > cue.steps as f64 - 0.8,
            "seed {}: the action learner did not read a cue in plain view: {:.2}",
            run.seed,
            run.test_greedy
        );
        assert_eq!((run.sees_fine, run.sees_any), (1.0, 1.0));
        let last = run.trace.last().unwrap();
        assert_eq!(last.mean_location, [1.0, 1.0]);
        assert!(last.sigma[0].is_nan(), "no location policy, no sigma");
    }
}

/// Random glimpses see the cue by luck only: near chance on every seed at the budget GBAC
/// gets, and the diagnostics say how rarely they saw all of it.
#[test]
fn random_glimpses_stay_near_chance() {
    let cue = CueConfig::default();
    let settings = Settings {
        test_episodes: 50,
        ..Settings::new(Task::Cue)
    };
    for run in runs(&settings, Model::Random) {
        println!(
            "Cue, PPO Random seed {}: train {:.2} (chance {:.2}), whole cue seen by {:.1}% of glimpses",
            run.seed,
            run.train_return,
            cue.chance_return(),
            100.0 * run.sees_any
        );
        assert!(
            run.train_return < cue.chance_return() + RANDOM_MARGIN,
            "seed {}: random glimpses scored {:.2}; the cue is too easy to see by chance",
            run.seed,
            run.train_return
        );
        assert!((0.02..0.12).contains(&run.sees_any), "{}", run.sees_any);
        assert_eq!(
            run.trace.len() as u64,
            settings.train_config(1).num_updates()
        );
    }
}

/// GBAC finds the cue on the suite's seeds (the first two, not picked): its greedy glimpses
/// read it nearly every step, and its glimpses have moved towards the corner.
#[test]
fn gbac_finds_the_cue() {
    let cue = CueConfig::default();
    let settings = Settings {
        test_episodes: 50,
        ..Settings::new(Task::Cue)
    };
    for run in runs(&settings, Model::Gbac) {
        let last = run.trace.last().unwrap();
        println!(
            "Cue, GBAC seed {}: train {:.2}, test greedy {:.2} (optimum {:.2}), glimpses at {:?}, sigma {:?}",
            run.seed,
            run.train_return,
            run.test_greedy,
            cue.optimal_return(),
            last.mean_location,
            last.sigma
        );
        assert!(
            run.test_greedy > cue.optimal_return() - 0.5,
            "seed {}: GBAC's greedy test {:.2} is not near the optimum {:.2}",
            run.seed,
            run.test_greedy,
            cue.optimal_return()
        );
        // The training return (sampled glimpses, sigma still wide) lags the greedy test: the
        // same seed read 5.72 on an AVX-512 machine and 4.53 on an AVX2 one, whose kernels
        // round differently, with its greedy test at the optimum on both.
        assert!(
            run.train_return > cue.chance_return() + RANDOM_MARGIN,
            "seed {}: GBAC's training return {:.2} is no better than random glimpses may score",
            run.seed,
            run.train_return
        );
        assert!(
            last.mean_location[0] > 0.3 && last.mean_location[1] > 0.3,
            "seed {}: glimpses centred at {:?}",
            run.seed,
            last.mean_location
        );
        // The learned sigma narrowed from its start of 1 as the glimpse settled.
        assert!(
            last.sigma[0] < 0.9 && last.sigma[1] < 0.9,
            "{:?}",
            last.sigma
        );
    }
}

/// On the glimpse-matters Catch (48x32, 2 patches of 12: from the centre the paddle is out of
/// view), at the harness's budget (1M steps, where the action learner has converged), GBAC
/// with a learned sigma beats random glimpses on the suite's seed (the first, not picked) by
/// a clear margin. The documented command `cargo run --release --example location_credit --
/// --task catch` runs seeds 1-5 (the table in docs/ppo.md: ahead on every one). The two
/// runs train side by side.
#[test]
fn gbac_beats_random_glimpses_on_the_glimpse_matters_catch() {
    let settings = Settings {
        test_episodes: 0,
        ..Settings::new(Task::Catch)
    };
    let (gbac, random) = std::thread::scope(|s| {
        let gbac = s.spawn(|| settings.run(Model::Gbac, 1).unwrap());
        let random = s.spawn(|| settings.run(Model::Random, 1).unwrap());
        (gbac.join().unwrap(), random.join().unwrap())
    });
    let random_play = -2.8;
    println!(
        "Catch 48x32, glimpse 2 x 12, seed 1, {} steps: GBAC {:.2} (sees the paddle on {:.0}% of glimpses), PPO Random {:.2} ({:.0}%); random play {random_play}, optimum 5",
        settings.train_config(1).steps_to_train(),
        gbac.train_return,
        100.0 * gbac.sees_any,
        random.train_return,
        100.0 * random.sees_any
    );
    assert!(
        random.train_return > random_play + 2.0,
        "PPO Random's action learner did not learn at this budget: {:.2}",
        random.train_return
    );
    assert!(
        gbac.train_return > random.train_return + 0.5,
        "GBAC {:.2} does not beat random glimpses {:.2} by 0.5",
        gbac.train_return,
        random.train_return
    );
    assert!(
        gbac.sees_any > random.sees_any + 0.1,
        "GBAC's glimpses see the paddle no more often than random ones: {:.2} vs {:.2}",
        gbac.sees_any,
        random.sees_any
    );
}

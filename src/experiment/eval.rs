//! The paper's test protocol: the best checkpoint, 100 episodes, `results.json`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::report::{self, Recording};
use super::results::{RESULTS_FILE, Results, mean_std};
use super::{Experiment, ModelTask, Result};
use gbac_envs::VecEnv;
use gbac_envs::wrappers::{ObservationNormalizer, RunningMeanStd};
use gbac_networks::{Act, ActMode, Agent};
use gbac_ppo::{Checkpoint, PlayEvent, RunDir, load_model_bytes, play_episodes};

/// The checkpoint a test of `dir` reads: `best.ckpt`, or `latest.ckpt` while there is no
/// best yet; its path and file name.
///
/// # Errors
/// When `dir` holds neither.
pub(super) fn checkpoint_to_test(dir: &Path) -> Result<(PathBuf, &'static str)> {
    let run = RunDir::new(dir);
    if run.best().is_file() {
        Ok((run.best(), "best.ckpt"))
    } else if run.latest().is_file() {
        Ok((run.latest(), "latest.ckpt"))
    } else {
        Err(format!(
            "{} has no checkpoint to test: train it first",
            dir.display()
        )
        .into())
    }
}

pub(super) fn evaluate(exp: &Experiment, dir: &Path) -> Result<Results> {
    evaluate_watched(exp, dir, &mut |_| {})
}

/// [`evaluate`], with `watch` shown every step's [`Act`] of every test env (the tests
/// compare them with a [`super::TrainedAgent`]'s).
pub(super) fn evaluate_watched(
    exp: &Experiment,
    dir: &Path,
    watch: &mut dyn FnMut(&Act),
) -> Result<Results> {
    if exp.eval_episodes == 0 {
        return Err(format!(
            "--eval-episodes is 0: test at least one episode (the results in {} are left as they are)",
            dir.display()
        )
        .into());
    }
    let (path, name) = checkpoint_to_test(dir)?;
    // It writes results.json and the pictures: one writer at a time (readers never lock).
    let _lock = gbac_ppo::RunLock::acquire(dir)?;
    let run = RunDir::new(dir);
    let checkpoint = Checkpoint::load(&path)?;
    let meta = checkpoint.meta;
    struct Eval<'a> {
        model: Vec<u8>,
        obs_norm: Option<RunningMeanStd>,
        dir: &'a Path,
        watch: &'a mut dyn FnMut(&Act),
    }
    impl ModelTask for Eval<'_> {
        type Output = (Vec<f64>, Recording, usize);
        fn run<A: Agent + Clone + Send + 'static>(
            self,
            model: A,
            exp: &Experiment,
        ) -> Result<Self::Output> {
            let parameters = model.summary().total();
            let model = load_model_bytes(model, self.model)
                .map_err(|e| {
                    format!(
                        "{}: the checkpoint does not fit this model: {e}",
                        self.dir.display()
                    )
                })?
                .valid();
            let norm = match (self.obs_norm, exp.train.normalize_observations) {
                (Some(stats), true) => Some(ObservationNormalizer::from_stats(stats)),
                (None, true) => {
                    return Err(format!(
                        "{}: the run normalises observations but its checkpoint has no statistics",
                        self.dir.display()
                    )
                    .into());
                }
                _ => None,
            };
            let (returns, recording) = play(&model, exp, norm, self.watch)?;
            Ok((returns, recording, parameters))
        }
    }
    let (returns, recording, parameters) = exp.with_model(Eval {
        model: checkpoint.model,
        obs_norm: meta.obs_norm.clone(),
        dir,
        watch,
    })?;
    let (test_mean, test_std) = mean_std(&returns);
    // The run's totals are the latest checkpoint's (the best one may be older).
    let (steps, wall_time_s) = match name {
        "latest.ckpt" => (meta.global_step, meta.elapsed_s),
        _ => Checkpoint::load_meta(&run.latest()).map_or((meta.global_step, meta.elapsed_s), |m| {
            (m.global_step, m.elapsed_s)
        }),
    };
    let results = Results {
        game: exp.game_name(),
        env_id: exp.env_id().into(),
        algo: exp.algo.name().into(),
        patches: exp.algo.has_glimpse().then_some(exp.patches),
        glimpse: exp.algo.has_glimpse().then_some(exp.glimpse),
        seed: exp.train.seed,
        train_max_avg: meta.best_avg_return,
        test_mean,
        test_std,
        test_episodes: returns.len(),
        checkpoint: name.into(),
        steps,
        wall_time_s,
        steps_per_s: steps as f64 / wall_time_s.max(1e-9),
        parameters,
        pixels_per_step: exp.pixels_per_step(),
    };
    std::fs::write(dir.join(RESULTS_FILE), serde_json::to_vec_pretty(&results)?)?;
    report::run_images(exp, dir, &recording)?;
    Ok(results)
}

/// Longest test episode recorded for the heatmap and the GIF.
const RECORD_STEPS: usize = 4000;

/// How many envs the test episodes of `exp` run on at once.
pub(super) fn test_envs(exp: &Experiment) -> usize {
    exp.train.num_envs.min(exp.eval_episodes).max(1)
}

/// Plays test episodes until `exp.eval_episodes` are done; records env 0's first one;
/// `watch` sees every step's choice.
/// With `norm`, frames are normalised with the training run's frozen statistics.
fn play<A: Agent>(
    model: &A,
    exp: &Experiment,
    norm: Option<ObservationNormalizer>,
    watch: &mut dyn FnMut(&Act),
) -> Result<(Vec<f64>, Recording)> {
    let mut envs = exp.make_envs(test_envs(exp))?;
    let channels = envs.observation_spec().channels;
    let mut recording = Recording::new(exp.game.frame(exp.resize), channels);
    let mut recording_done = false;
    let started = Instant::now();
    let mut last_print = Instant::now();
    let seed = super::TrainedAgent::test_seed(exp);
    let returns = play_episodes(
        model,
        &mut envs,
        exp.eval_episodes,
        seed,
        ActMode::Sample,
        norm,
        |event| match event {
            PlayEvent::Acted {
                frame,
                act,
                episodes_done,
            } => {
                watch(act);
                if !recording_done {
                    let location = act.glimpse_locations.as_ref().map(|l| l[0]);
                    recording.push(frame, location);
                    recording_done = recording.len() >= RECORD_STEPS;
                }
                if last_print.elapsed().as_secs() >= 10 {
                    last_print = Instant::now();
                    println!(
                        "test: {episodes_done}/{} episodes, {:.0} s",
                        exp.eval_episodes,
                        started.elapsed().as_secs_f64()
                    );
                }
            }
            PlayEvent::Finished { env } => recording_done |= env == 0,
        },
    )?;
    Ok((returns, recording))
}

impl Experiment {
    /// Tests the run's best checkpoint for `eval_episodes` episodes and writes
    /// `results.json`, `learning_curve.png`, `heatmap.png` and `episode.gif` into `dir`.
    ///
    /// # Errors
    /// A run directory without a checkpoint, environment failures.
    pub fn evaluate(&self, dir: &Path) -> Result<Results> {
        evaluate(self, dir)
    }
}

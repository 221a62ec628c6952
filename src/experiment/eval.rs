//! The paper's test protocol: the best checkpoint, 100 episodes, `results.json`; and tests
//! of any other checkpoint of a run ([`EvalOptions`]).

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::report::{self, Recording};
use super::results::{RESULTS_FILE, Results, mean_std};
use super::{Experiment, ModelTask, Result};
use gbac_envs::VecEnv;
use gbac_envs::wrappers::{ObservationNormalizer, RunningMeanStd};
use gbac_networks::{Act, ActMode, Agent};
use gbac_ppo::{Checkpoint, PlayEvent, RunDir, load_model_bytes, play_episodes};

/// Which checkpoint a test reads (`eval --checkpoint best|latest|PATH`).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum TestCheckpoint {
    /// `best.ckpt`, the weights at the best 100-episode training average (the paper's
    /// protocol), or `latest.ckpt` while the run has no best yet.
    #[default]
    Best,
    /// `latest.ckpt`: the weights of the run's last checkpointed update.
    Latest,
    /// A checkpoint file of this run's model (a copy, a pretrained agent's weights).
    File(PathBuf),
}

impl std::str::FromStr for TestCheckpoint {
    type Err = std::convert::Infallible;

    /// `best`, `latest`, or else a path.
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s {
            "best" => Self::Best,
            "latest" => Self::Latest,
            path => Self::File(PathBuf::from(path)),
        })
    }
}

impl TestCheckpoint {
    /// The file a test of run directory `dir` reads, and the name `results.json` records.
    ///
    /// # Errors
    /// The file is missing (the message says which checkpoints `dir` has).
    pub fn resolve(&self, dir: &Path) -> Result<(PathBuf, String)> {
        let run = RunDir::new(dir);
        let missing = |what: &str| {
            let has: Vec<&str> = [(run.best(), "best.ckpt"), (run.latest(), "latest.ckpt")]
                .into_iter()
                .filter(|(p, _)| p.is_file())
                .map(|(_, n)| n)
                .collect();
            let has = if has.is_empty() {
                "no checkpoint: train it first".to_string()
            } else {
                format!("only {}", has.join(" and "))
            };
            format!("{} has no {what} to test (it has {has})", dir.display())
        };
        match self {
            Self::Best if run.best().is_file() => Ok((run.best(), "best.ckpt".into())),
            Self::Best if run.latest().is_file() => Ok((run.latest(), "latest.ckpt".into())),
            Self::Best => Err(format!(
                "{} has no checkpoint to test: train it first",
                dir.display()
            )
            .into()),
            Self::Latest if run.latest().is_file() => Ok((run.latest(), "latest.ckpt".into())),
            Self::Latest => Err(missing("latest.ckpt").into()),
            Self::File(path) if path.is_file() => Ok((path.clone(), path.display().to_string())),
            Self::File(path) => Err(format!(
                "--checkpoint {}: no such file (use best, latest or the path of a checkpoint)",
                path.display()
            )
            .into()),
        }
    }

    /// Where a test of this checkpoint writes by default: the run directory for the best
    /// checkpoint (the paper's protocol, what `report` reads), `<dir>/eval-latest` or
    /// `<dir>/eval-<file stem>` for another, so that the run's own `results.json` stays
    /// the best checkpoint's.
    pub fn default_out(&self, dir: &Path) -> PathBuf {
        match self {
            Self::Best => dir.to_path_buf(),
            Self::Latest => dir.join("eval-latest"),
            Self::File(path) => dir.join(format!(
                "eval-{}",
                path.file_stem()
                    .map_or("checkpoint".into(), |s| s.to_string_lossy())
            )),
        }
    }
}

/// How a test runs: which checkpoint, where its results go, which frame to draw.
///
/// ```
/// use gbac::experiment::{EvalOptions, TestCheckpoint};
///
/// let options = EvalOptions {
///     checkpoint: "latest".parse().unwrap(),
///     frame: Some(120),
///     ..EvalOptions::default()
/// };
/// assert_eq!(options.checkpoint, TestCheckpoint::Latest);
/// assert_eq!(
///     options.out_dir("runs/pong".as_ref()),
///     std::path::Path::new("runs/pong/eval-latest")
/// );
/// ```
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct EvalOptions {
    /// The checkpoint tested.
    pub checkpoint: TestCheckpoint,
    /// Where `results.json` and the pictures go (default:
    /// [`TestCheckpoint::default_out`]).
    pub out: Option<PathBuf>,
    /// Also draws step `t` of the recorded test episode (env 0's first episode, from 0),
    /// with its patch boxes, as `frame-<t>.png`.
    pub frame: Option<usize>,
}

impl EvalOptions {
    /// The directory the test of run `dir` writes into.
    pub fn out_dir(&self, dir: &Path) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| self.checkpoint.default_out(dir))
    }
}

pub(super) fn evaluate(exp: &Experiment, dir: &Path, options: &EvalOptions) -> Result<Results> {
    evaluate_watched(exp, dir, options, &mut |_| {})
}

/// [`evaluate`], with `watch` shown every step's [`Act`] of every test env (the tests
/// compare them with a [`super::TrainedAgent`]'s).
pub(super) fn evaluate_watched(
    exp: &Experiment,
    dir: &Path,
    options: &EvalOptions,
    watch: &mut dyn FnMut(&Act),
) -> Result<Results> {
    if exp.eval_episodes == 0 {
        return Err(format!(
            "--eval-episodes is 0: test at least one episode (the results in {} are left as they are)",
            dir.display()
        )
        .into());
    }
    let (path, name) = options.checkpoint.resolve(dir)?;
    let out = options.out_dir(dir);
    std::fs::create_dir_all(&out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    // It writes results.json and the pictures: one writer at a time (readers never lock).
    let _lock = gbac_ppo::RunLock::acquire(&out)?;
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
    let (steps, wall_time_s) = match name.as_str() {
        "best.ckpt" => Checkpoint::load_meta(&run.latest())
            .map_or((meta.global_step, meta.elapsed_s), |m| {
                (m.global_step, m.elapsed_s)
            }),
        _ => (meta.global_step, meta.elapsed_s),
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
        checkpoint: name,
        steps,
        wall_time_s,
        steps_per_s: steps as f64 / wall_time_s.max(1e-9),
        parameters,
        pixels_per_step: exp.pixels_per_step(),
    };
    std::fs::write(out.join(RESULTS_FILE), serde_json::to_vec_pretty(&results)?)?;
    report::run_images(exp, dir, &out, &recording)?;
    if let Some(t) = options.frame {
        report::episode_frame(&recording, exp, t, &out.join(format!("frame-{t}.png")))?;
    }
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
    /// `results.json`, `learning_curve.png`, `update_diagnostics.png`, `heatmap.png` and
    /// `episode.gif` into `dir`.
    ///
    /// # Errors
    /// A run directory without a checkpoint, environment failures.
    pub fn evaluate(&self, dir: &Path) -> Result<Results> {
        evaluate(self, dir, &EvalOptions::default())
    }

    /// Tests the checkpoint `options` names for `eval_episodes` episodes and writes
    /// `results.json` and the pictures into [`EvalOptions::out_dir`]; the learning curve
    /// only where `dir` has training episodes (`episodes.jsonl`), with a line that says so
    /// where it has none.
    ///
    /// # Errors
    /// A missing checkpoint, one that does not fit the experiment's model, a `frame` past
    /// the recorded episode's end (after the results are written), environment failures.
    pub fn evaluate_with(&self, dir: &Path, options: &EvalOptions) -> Result<Results> {
        evaluate(self, dir, options)
    }
}

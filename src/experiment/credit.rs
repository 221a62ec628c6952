//! Does GBAC learn where to look? Multi-seed runs of GBAC, PPO Random and a fixed-glimpse
//! control on the two glimpse tasks, with the location policy's diagnostics per update.
//!
//! - [`Task::Cue`]: the diagnostic task ([`Cue`]): a symbol in the bottom-right corner says
//!   which action pays; only a glimpse there beats chance.
//! - [`Task::Catch`]: the Catch where the glimpse matters ([`CatchConfig::small`]): from the
//!   centre the paddle is out of view.
//!
//! Each update's `metrics.jsonl` line (and [`Trace`]) carries the glimpse rows' and columns'
//! means, the fraction of glimpses whose fine and coarse patches see the target (the cue;
//! the paddle), the learned sigma and both parameter groups' gradient norms. The
//! `location_credit` example runs the per-seed tables of docs/ppo.md.
//!
//! ```no_run
//! use gbac::experiment::credit::{Model, Settings, Task};
//!
//! let settings = Settings::new(Task::Cue);
//! let run = settings.run(Model::Gbac, 1).unwrap();
//! println!("GBAC on Cue, seed 1: {:.2} (the cue seen on {:.0}% of steps)", run.train_return, 100.0 * run.sees_fine);
//! ```

use gbac_envs::native::{Catch, CatchConfig, Cue, CueConfig};
use gbac_envs::wrappers::EpisodeStatistics;
use gbac_envs::{Env, ThreadedVecEnv};
use gbac_glimpse::{FrameShape, PatchBox, Retina, RetinaConfig};
use gbac_networks::{ActMode, ActionSpec, Agent, Gbac, GbacConfig, PpoRandomConfig};
use gbac_ppo::{ProgressMode, Rollout, TrainConfig, Trainer};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use serde::Serialize;

use super::Result;
use gbac_ppo::play_episodes;

/// The task of a credit run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Task {
    /// The diagnostic Cue (32x32, 2 patches of 8, 8-step episodes, 3 actions).
    Cue,
    /// The glimpse-matters Catch (48x32, 2 patches of 12, 5 balls).
    Catch,
}

/// The model of a credit run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Model {
    /// GBAC: it learns where to look.
    Gbac,
    /// PPO Random: glimpses at uniformly random locations.
    Random,
    /// The control: PPO Random's network with its glimpse fixed on the target (the cue's
    /// corner; the bottom of Catch, where the paddle is), the action learner's own ceiling.
    Fixed,
}

impl Task {
    /// `(frame height, frame width, glimpse size, patches, actions)`.
    fn shape(self) -> (usize, usize, usize, usize, usize) {
        match self {
            Self::Cue => {
                let c = CueConfig::default();
                (c.height, c.width, 8, 2, c.num_actions)
            }
            Self::Catch => {
                let c = CatchConfig::small();
                (c.height, c.width, 12, 2, 3)
            }
        }
    }

    /// Where the fixed control looks.
    pub fn target_location(self) -> [f32; 2] {
        match self {
            Self::Cue => [1.0, 1.0],
            Self::Catch => [1.0, 0.0],
        }
    }

    /// Default budget in env steps.
    pub fn default_steps(self) -> u64 {
        match self {
            // Cue: 585 whole rollouts of 8 x 32. Catch: 3,907 updates (1,000,192 steps), where
            // the action learner has converged on every seed (at 250,000 steps it is still
            // learning on some, and that decided the comparison; docs/ppo.md).
            Self::Cue => 149_760,
            Self::Catch => 1_000_000,
        }
    }

    /// Returns of reference policies `(name, return)`: chance and the optimum.
    pub fn references(self) -> Vec<(&'static str, f64)> {
        match self {
            Self::Cue => {
                let c = CueConfig::default();
                vec![
                    ("chance", c.chance_return()),
                    ("optimum (blind first step)", c.optimal_return()),
                ]
            }
            Self::Catch => vec![("random play", -2.8), ("optimum", 5.0)],
        }
    }

    /// Whether a glimpse box shows the target in `frame` (`[H, W]`, one channel): the whole
    /// cue; any pixel of the paddle.
    fn sees(self, frame: &[u8], width: usize, b: PatchBox) -> bool {
        let [r0, c0, r1, c1] = b;
        match self {
            Self::Cue => {
                let [cr, cc, h, w] = CueConfig::default().cue_box();
                r0 <= cr && c0 <= cc && r1 >= cr + h && c1 >= cc + w
            }
            Self::Catch => {
                let c = CatchConfig::small();
                let rows = (c.height - c.paddle_height).max(r0)..r1.min(c.height);
                rows.into_iter()
                    .any(|r| frame[r * width + c0..r * width + c1].contains(&255))
            }
        }
    }

    fn envs(self, n: usize) -> Result<ThreadedVecEnv<Box<dyn Env>>> {
        let mut envs: Vec<Box<dyn Env>> = Vec::with_capacity(n);
        for _ in 0..n {
            envs.push(match self {
                Self::Cue => Box::new(EpisodeStatistics::new(Cue::new(CueConfig::default())?)),
                Self::Catch => Box::new(EpisodeStatistics::new(Catch::new(CatchConfig::small())?)),
            });
        }
        Ok(ThreadedVecEnv::new(envs)?)
    }
}

/// The settings of a credit run: the task, the budget, the PPO and location-policy
/// settings. [`Settings::new`] gives gbac's defaults for glimpse tasks.
#[derive(Debug, Clone, Serialize)]
pub struct Settings {
    /// The task.
    pub task: Task,
    /// Env steps per run.
    pub total_steps: u64,
    /// GBAC's location sigma (the starting value when learned).
    pub sigma: f64,
    /// Learn GBAC's location sigma.
    pub learn_sigma: bool,
    /// The locator output layer's gain.
    pub locator_gain: f64,
    /// Learning rate of the action, critic and glimpse parameters.
    pub lr: f64,
    /// Learning rate of the location parameters.
    pub loc_lr: f64,
    /// Entropy bonus of the location policy.
    pub loc_ent_coef: f64,
    /// Test episodes after training, greedy and sampled each (0: none).
    pub test_episodes: usize,
    /// Print one diagnostics line every this many updates (0: none).
    pub trace_every: u64,
    /// Where [`Model::Fixed`] looks (default: the task's target).
    pub fixed_at: Option<[f32; 2]>,
}

impl Settings {
    /// The defaults on `task`, both learning rates 1e-3, the location sigma learned from 1.0
    /// (close to uniform glimpses) with a location entropy bonus of 0.01: the best setting
    /// measured on both tasks (docs/ppo.md).
    pub fn new(task: Task) -> Self {
        Self {
            task,
            total_steps: task.default_steps(),
            sigma: 1.0,
            learn_sigma: true,
            locator_gain: 0.01,
            lr: 1e-3,
            loc_lr: 1e-3,
            loc_ent_coef: 0.01,
            test_episodes: 100,
            trace_every: 0,
            fixed_at: None,
        }
    }

    /// The PPO settings: 8 envs x 32 steps, 2 minibatches x 4 epochs, the Atari rest.
    pub fn train_config(&self, seed: u64) -> TrainConfig {
        TrainConfig {
            num_envs: 8,
            num_steps: 32,
            num_minibatches: 2,
            update_epochs: 4,
            total_timesteps: self.total_steps,
            learning_rate: self.lr,
            loc_learning_rate: self.loc_lr,
            loc_ent_coef: self.loc_ent_coef,
            clip_coef: 0.2,
            seed,
            ..TrainConfig::atari()
        }
    }

    fn gbac_config(&self) -> GbacConfig {
        let (h, w, g, p, a) = self.task.shape();
        GbacConfig::small(
            FrameShape::new(1, h, w),
            RetinaConfig::new(g, p),
            ActionSpec::Discrete(a),
        )
        .with_location_sigma(self.sigma)
        .with_learn_location_sigma(self.learn_sigma)
        .with_locator_gain(self.locator_gain)
    }

    fn random_config(&self, fixed: bool) -> PpoRandomConfig {
        PpoRandomConfig::matching(&self.gbac_config()).with_fixed_location(
            fixed.then(|| self.fixed_at.unwrap_or(self.task.target_location())),
        )
    }

    /// Train `model` with `seed` (weights, envs and sampling), then test it.
    ///
    /// # Errors
    /// A configuration that does not build, or a failing training run.
    pub fn run(&self, model: Model, seed: u64) -> Result<CreditRun> {
        let device = crate::device::default_device().autodiff();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        match model {
            Model::Gbac => {
                let m = self.gbac_config().init_with_rng(&mut rng, &device)?;
                self.train(model, m, seed, |m: &Gbac| Some(m.location_sigma()))
            }
            Model::Random | Model::Fixed => {
                let m = self
                    .random_config(model == Model::Fixed)
                    .init_with_rng(&mut rng, &device)?;
                self.train(model, m, seed, |_| None)
            }
        }
    }

    fn train<A: Agent + Clone + 'static>(
        &self,
        model: Model,
        agent: A,
        seed: u64,
        sigma: fn(&A) -> Option<[f64; 2]>,
    ) -> Result<CreditRun> {
        let config = self.train_config(seed);
        let task = self.task;
        let (h, width, g, p, _) = task.shape();
        let probe_retina = Retina::new(&RetinaConfig::new(g, p), FrameShape::new(1, h, width))?;
        let mut trainer = Trainer::new(agent, task.envs(config.num_envs)?, config)?
            .with_progress(ProgressMode::Silent)
            .with_probe(move |m: &A, r: &Rollout| {
                let (fine, any) = seen_fraction(task, &probe_retina, width, r);
                let mut out = vec![("sees_fine".into(), fine), ("sees_any".into(), any)];
                if let Some(s) = sigma(m) {
                    out.push(("sigma_row".into(), s[0]));
                    out.push(("sigma_col".into(), s[1]));
                }
                out
            });
        let mut trace = Vec::new();
        let updates = trainer.config().num_updates();
        let mut seen = (0.0, 0.0, 0usize);
        while trainer.updates_done() < updates {
            let next = trainer.updates_done() + 1;
            trainer.train_until(next)?;
            let m = trainer.last_metrics().expect("an update ran");
            let point = Trace::from_metrics(m);
            // The last tenth of training: how often the target is seen.
            if next * 10 > updates * 9 {
                seen = (
                    seen.0 + point.sees_fine,
                    seen.1 + point.sees_any,
                    seen.2 + 1,
                );
            }
            if self.trace_every > 0 && next % self.trace_every == 0 {
                println!("{model:?} s{seed} {point}");
            }
            trace.push(point);
        }
        let train_return = trainer.avg_return_last_100().unwrap_or(f64::NAN);
        let model_now = trainer.model().valid();
        let (greedy, sampled) = if self.test_episodes > 0 {
            (
                test(task, &model_now, self.test_episodes, ActMode::Greedy, seed)?,
                test(task, &model_now, self.test_episodes, ActMode::Sample, seed)?,
            )
        } else {
            (f64::NAN, f64::NAN)
        };
        let k = seen.2.max(1) as f64;
        Ok(CreditRun {
            model,
            seed,
            train_return,
            test_greedy: greedy,
            test_sampled: sampled,
            sees_fine: seen.0 / k,
            sees_any: seen.1 / k,
            trace,
        })
    }
}

/// Fractions of the rollout's glimpses whose finest and whose coarsest patch see the target.
fn seen_fraction(task: Task, retina: &Retina, width: usize, r: &Rollout) -> (f64, f64) {
    if r.glimpse_locations.is_empty() {
        return (0.0, 0.0);
    }
    let (mut fine, mut any) = (0usize, 0usize);
    for (i, &l) in r.glimpse_locations.iter().enumerate() {
        let frame = &r.frames[i * r.frame_len..(i + 1) * r.frame_len];
        let boxes = retina.boxes(l);
        fine += usize::from(task.sees(frame, width, boxes[0]));
        any += usize::from(boxes.iter().any(|&b| task.sees(frame, width, b)));
    }
    let n = r.glimpse_locations.len() as f64;
    (fine as f64 / n, any as f64 / n)
}

/// Mean return of `episodes` test episodes of `model` on `task` (8 envs, seeds apart from
/// training's), with actions and locations chosen by `mode`.
fn test<A: Agent>(task: Task, model: &A, episodes: usize, mode: ActMode, seed: u64) -> Result<f64> {
    let mut envs = task.envs(8)?;
    let test_seed = seed.wrapping_add(1_000_003);
    let returns = play_episodes(model, &mut envs, episodes, test_seed, mode, None, |_| {})?;
    Ok(returns.iter().sum::<f64>() / returns.len() as f64)
}

/// One update's diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Trace {
    /// Env steps so far.
    pub step: u64,
    /// Mean return of the last 100 episodes.
    pub avg100: f64,
    /// Mean glimpse row and column of the rollout.
    pub mean_location: [f64; 2],
    /// Fraction of glimpses whose finest patch sees the target.
    pub sees_fine: f64,
    /// Fraction of glimpses whose some patch sees the target.
    pub sees_any: f64,
    /// GBAC's location sigma (row, col); NaN for the others.
    pub sigma: [f64; 2],
    /// Pre-clip gradient norms of the main and the location parameters.
    pub grad_norms: [f64; 2],
    /// The location policy's approximate KL.
    pub loc_kl: f64,
}

impl Trace {
    fn from_metrics(m: &gbac_ppo::Metrics) -> Self {
        let probe = |k: &str| m.probe.get(k).copied().unwrap_or(f64::NAN);
        let g = m.glimpse_location.unwrap_or([f64::NAN; 4]);
        Self {
            step: m.global_step,
            avg100: m.avg_return_last_100.unwrap_or(f64::NAN),
            mean_location: [g[0], g[2]],
            sees_fine: probe("sees_fine"),
            sees_any: probe("sees_any"),
            sigma: [probe("sigma_row"), probe("sigma_col")],
            grad_norms: [m.grad_norm_main, m.grad_norm_location],
            loc_kl: m.loc_approx_kl,
        }
    }
}

impl std::fmt::Display for Trace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "step {:>7} | avg100 {:>6.2} | glimpse row {:>5.2} col {:>5.2} | sees fine {:>4.2} any {:>4.2} | sigma {:.3},{:.3} | grad main {:.2e} loc {:.2e} | loc kl {:.1e}",
            self.step,
            self.avg100,
            self.mean_location[0],
            self.mean_location[1],
            self.sees_fine,
            self.sees_any,
            self.sigma[0],
            self.sigma[1],
            self.grad_norms[0],
            self.grad_norms[1],
            self.loc_kl
        )
    }
}

/// What one credit run measured.
#[derive(Debug, Clone, Serialize)]
pub struct CreditRun {
    /// The model.
    pub model: Model,
    /// The seed.
    pub seed: u64,
    /// Mean return of the last 100 training episodes.
    pub train_return: f64,
    /// Mean test return, greedy actions and locations.
    pub test_greedy: f64,
    /// Mean test return, sampled actions and locations.
    pub test_sampled: f64,
    /// Fraction of glimpses whose finest patch saw the target over the last tenth of
    /// training.
    pub sees_fine: f64,
    /// Fraction of glimpses where some patch saw it.
    pub sees_any: f64,
    /// Per-update diagnostics.
    pub trace: Vec<Trace>,
}

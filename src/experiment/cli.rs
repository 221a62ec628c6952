//! The command line the game examples share (`cargo run --release --example pong -- --help`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use gbac_gym::Backend;

use super::report::write_report;
use super::sweep::{SweepRun, experiment_file, grid, slurm_script, write_experiment_files};
use super::{
    Algo, EvalOptions, Experiment, Game, Result, RunOptions, TestCheckpoint, default_run_dir,
};
use crate::device::DeviceChoice;
use gbac_ppo::CheckpointEvery;

/// Train and test one run (the default), or evaluate, run seeds, sweep glimpses, report.
#[derive(Debug, Parser)]
#[command(args_conflicts_with_subcommands = true, disable_help_subcommand = true)]
pub struct Cli {
    /// What to do besides training one run.
    #[command(subcommand)]
    pub command: Option<Command>,
    /// The run's settings.
    #[command(flatten)]
    pub run: RunArgs,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Test a trained run's best checkpoint (or another) and write results.json and its
    /// pictures.
    Eval {
        /// The run directory.
        #[arg(long, required_unless_present = "pretrained")]
        run_dir: Option<PathBuf>,
        /// Test the trained agent this checkout ships for the game
        /// (`assets/pretrained/<game>`, its SHA256SUMS checked first); results go to
        /// `runs/pretrained-<game>` unless `--out` says otherwise.
        #[arg(long, conflicts_with_all = ["run_dir", "checkpoint"])]
        pretrained: bool,
        /// Which checkpoint: `best` (the paper's protocol; `latest.ckpt` while there is no
        /// best), `latest`, or the path of a checkpoint file of this run's model.
        #[arg(long, default_value = "best")]
        checkpoint: TestCheckpoint,
        /// Where results.json and the pictures go (default: the run directory for `best`,
        /// `<run-dir>/eval-latest` or `<run-dir>/eval-<file stem>` for another, so that the
        /// run's own results stay the best checkpoint's).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write step T of the recorded test episode (from 0) with its patch boxes as
        /// `frame-T.png`.
        #[arg(long, value_name = "T")]
        frame: Option<usize>,
        /// Test episodes (default: the run's own setting, 100).
        #[arg(long)]
        eval_episodes: Option<usize>,
        /// Where to compute (default: the run's own device).
        #[arg(long, value_parser = parse_device)]
        device: Option<DeviceChoice>,
    },
    /// Write a run's trained agent (best.ckpt without optimiser or game state,
    /// experiment.json, SHA256SUMS) into a folder of its own, to ship or share.
    Export {
        /// The run directory.
        #[arg(long)]
        run_dir: PathBuf,
        /// The folder to write (e.g. `assets/pretrained/<game>`).
        #[arg(long)]
        out: PathBuf,
    },
    /// Keep a tested run's record (experiment.json, results.json, episodes.jsonl, heatmap.png,
    /// starts.jsonl; no checkpoints) in a folder of its own, e.g. under docs/results/runs/:
    /// `report` reads it as it reads the run.
    Record {
        /// The run directory.
        #[arg(long)]
        run_dir: PathBuf,
        /// The folder to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Train and test N seeds (seed, seed+1, ...) and report mean +- std over them.
    Seeds {
        /// How many seeds.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        /// Run the seeds as parallel processes instead of one after another.
        #[arg(long)]
        parallel: bool,
        /// The runs' settings (`--run-dir` is the parent of the seeds' directories).
        #[command(flatten)]
        run: RunArgs,
    },
    /// Train and test a grid of glimpses (patches x sizes), or write it as a Slurm job array.
    Sweep {
        /// Patch counts, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "1,2,3,4")]
        patch_counts: Vec<usize>,
        /// Glimpse sizes, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "20,40,60,80")]
        sizes: Vec<usize>,
        /// Seeds per glimpse.
        #[arg(long, default_value_t = 3)]
        seeds: u64,
        /// Write a Slurm job-array script here instead of running locally.
        #[arg(long)]
        slurm: Option<PathBuf>,
        /// The runs' settings (`--run-dir` is the parent of the runs' directories).
        #[command(flatten)]
        run: RunArgs,
    },
    /// Write the paper's tables from run directories: report.md, report.json and a curve
    /// per row (the paper's figures beside gbac's; runs unfinished or not yet tested, e.g.
    /// still training, marked, never averaged).
    Report {
        /// Run directories, or directories holding them.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where report.md and its images go.
        #[arg(long, default_value = "runs/report")]
        out: PathBuf,
    },
    /// Draw the PPO update's health over training for one or more runs, one colour per run:
    /// action entropy, approximate KL, fraction of clipped ratios and explained variance
    /// against steps, from each run's metrics.jsonl (e.g. to set runs of two settings side
    /// by side).
    Diagnostics {
        /// Run directories, or directories holding them.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// The PNG to write.
        #[arg(long, default_value = "runs/update_diagnostics.png")]
        out: PathBuf,
    },
}

/// One run's settings; unset ones take the game's defaults (the paper's, spec §5), or the
/// values of `--experiment`.
#[derive(Debug, Clone, Default, Args)]
pub struct RunArgs {
    /// Start from this experiment file (a run's `experiment.json`, or one written by `seeds
    /// --parallel` and `sweep --slurm`) instead of the game's defaults; other flags override
    /// its fields.
    #[arg(long)]
    pub experiment: Option<PathBuf>,
    /// The ALE game, for the atari example (e.g. `BreakoutNoFrameskip-v4`,
    /// `MsPacmanNoFrameskip-v4`, `ALE/Breakout-v5`): the Atari wrappers and Pong's settings,
    /// the game's action count.
    #[arg(long)]
    pub env_id: Option<String>,
    /// The model.
    #[arg(long, value_enum)]
    pub algo: Option<Algo>,
    /// Glimpse patches (default: the paper's best, 3 Atari, 2 CarRacing).
    #[arg(long)]
    pub patches: Option<usize>,
    /// Glimpse size in pixels (default 40).
    #[arg(long)]
    pub glimpse: Option<usize>,
    /// Atari: 84x84 frames instead of the full 210x160.
    #[arg(long)]
    pub resize: bool,
    /// Environment steps to train (default: Pong 15M, SpaceInvaders 20M, CarRacing 5M).
    #[arg(long)]
    pub total_steps: Option<u64>,
    /// Parallel environments (default: Atari 8, CarRacing 1).
    #[arg(long)]
    pub num_envs: Option<usize>,
    /// Seed of weights, environments and sampling.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The run directory (default: `runs/<game>-<algo>-<glimpse>-s<seed>`).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in --run-dir with the settings it was started with; only
    /// --total-steps (to extend or shorten it), --eval-episodes, --checkpoint-every,
    /// --env-timeout, --no-tensorboard and --no-overlap may change, other flags must match
    /// the run.
    #[arg(long)]
    pub resume: bool,
    /// How often to write latest.ckpt: updates (`10`) or a duration (`90s`, `5m`, `1h`);
    /// always at the end, on Ctrl-C/SIGTERM, and best.ckpt on a new best (default 5m).
    #[arg(long, value_parser = parse_checkpoint_every, allow_hyphen_values = true)]
    pub checkpoint_every: Option<CheckpointEvery>,
    /// Seconds a Python worker may take to answer before it counts as hung (default 60).
    #[arg(long)]
    pub env_timeout: Option<f64>,
    /// Write no TensorBoard event file into the run directory (by default one is kept
    /// beside metrics.jsonl: `tensorboard --logdir runs`).
    #[arg(long)]
    pub no_tensorboard: bool,
    /// Step the envs and run the model one after the other instead of overlapped (the
    /// numbers are the same; only the time differs).
    #[arg(long)]
    pub no_overlap: bool,
    /// Test episodes of the best checkpoint after training.
    #[arg(long)]
    pub eval_episodes: Option<usize>,
    /// Where the Python games run.
    #[arg(long, value_parser = parse_backend)]
    pub env_backend: Option<Backend>,
    /// Where the networks compute: cpu (default), cuda, cuda:N, wgpu, wgpu:N (cuda and wgpu
    /// need gbac built with that feature: `--features cuda`).
    #[arg(long, value_parser = parse_device)]
    pub device: Option<DeviceChoice>,
    /// Print the model's layer table and parameter total, then exit (no environment).
    #[arg(long)]
    pub summary: bool,
    /// Steps per env per rollout.
    #[arg(long)]
    pub num_steps: Option<usize>,
    /// Minibatches per epoch.
    #[arg(long)]
    pub num_minibatches: Option<usize>,
    /// Epochs per update.
    #[arg(long)]
    pub update_epochs: Option<usize>,
    /// Parts each minibatch is split into for the update, each on a thread of its own
    /// (default 2, both cores; at most one per env sequence). Fixed per run, so results do
    /// not depend on the machine; 1 is the one-thread update.
    #[arg(long)]
    pub update_shards: Option<usize>,
    /// Parts the envs are acted on in during a rollout (default 1: all at once). With 2 and
    /// a worker per part, one part steps while the model acts on the other; that pays only
    /// where the workers and the learner have cores of their own (on 2 cores it cost
    /// 4-15%). Fixed per run: the numbers do not depend on the overlap.
    #[arg(long)]
    pub act_parts: Option<usize>,
    /// Learning rate of the action, critic and glimpse parameters.
    #[arg(long, allow_negative_numbers = true)]
    pub learning_rate: Option<f64>,
    /// Learning rate of the location network.
    #[arg(long, allow_negative_numbers = true)]
    pub loc_learning_rate: Option<f64>,
    /// Clip range of the action policy's ratio.
    #[arg(long, allow_negative_numbers = true)]
    pub clip_coef: Option<f64>,
    /// Clip range of the location policy's ratio.
    #[arg(long, allow_negative_numbers = true)]
    pub loc_clip_coef: Option<f64>,
    /// Entropy bonus (action policy).
    #[arg(long, allow_negative_numbers = true)]
    pub ent_coef: Option<f64>,
    /// Value loss weight.
    #[arg(long, allow_negative_numbers = true)]
    pub vf_coef: Option<f64>,
    /// Global gradient-norm clip.
    #[arg(long, allow_negative_numbers = true)]
    pub max_grad_norm: Option<f64>,
    /// Discount.
    #[arg(long, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    /// GAE lambda.
    #[arg(long, allow_negative_numbers = true)]
    pub gae_lambda: Option<f64>,
    /// Stop an update's epochs early above this approximate KL.
    #[arg(long, allow_negative_numbers = true)]
    pub target_kl: Option<f64>,
    /// No early stop on the approximate KL (CarRacing's default stops at 0.03, as the
    /// paper's CarRacing code).
    #[arg(long, conflicts_with = "target_kl")]
    pub no_target_kl: bool,
    /// Sigma of GBAC's truncated-normal location policy (the starting value when learned).
    #[arg(long, allow_negative_numbers = true)]
    pub location_sigma: Option<f64>,
    /// PPO Random's glimpse features, the FC after its glimpse CNN (default: 512, the paper
    /// code's, on Pong, SpaceInvaders and CarRacing; GBAC's `h_g` on Catch).
    #[arg(long)]
    pub random_h_g: Option<usize>,
    /// Learn GBAC's location sigma (a log-sigma per coordinate, trained by the location loss).
    #[arg(long, conflicts_with = "fixed_location_sigma")]
    pub learn_location_sigma: bool,
    /// Keep GBAC's location sigma fixed (the paper's setting).
    #[arg(long)]
    pub fixed_location_sigma: bool,
    /// Entropy bonus of the location policy.
    #[arg(long, allow_negative_numbers = true)]
    pub loc_ent_coef: Option<f64>,
    /// Adam's epsilon.
    #[arg(long, allow_negative_numbers = true)]
    pub adam_eps: Option<f64>,
    /// Keep both learning rates constant instead of annealing them to 0.
    #[arg(long)]
    pub no_anneal_lr: bool,
    /// Do not normalise advantages per minibatch.
    #[arg(long)]
    pub no_norm_adv: bool,
    /// Do not clip the value loss.
    #[arg(long)]
    pub no_clip_vloss: bool,
    /// The paper code's quirk: one location ratio per minibatch, exp(mean(log-ratio)).
    #[arg(long)]
    pub quirk_minibatch_location_ratio: bool,
    /// The paper code's quirk: restart every rollout's first glimpse at the centre.
    #[arg(long)]
    pub quirk_location_reset: bool,
    /// The paper code's quirk: detach the location LSTM's output before the locator.
    #[arg(long)]
    pub quirk_detach_locator: bool,
    /// The paper's CarRacing code's early stop: --target-kl read from each epoch's last
    /// minibatch alone, as its mean(old - new log-prob), not the epoch's mean.
    #[arg(long)]
    pub quirk_kl_last_minibatch: bool,
    /// The paper's CarRacing code's minibatches (one env): shuffled steps fed through the
    /// recurrences as one sequence from the rollout's initial state.
    #[arg(long)]
    pub quirk_steps_as_sequence: bool,
}

fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    s.parse().map_err(|e: gbac_envs::EnvError| e.to_string())
}

/// Refuses an experiment of another game than the example's: "`what` a pong experiment:
/// run it with the pong example".
fn same_game(exp: &Experiment, game: Game, what: &str) -> Result<()> {
    if exp.game == game {
        return Ok(());
    }
    let name = exp.game.name();
    Err(format!("{what} a {name} experiment: run it with the {name} example").into())
}

fn parse_device(s: &str) -> std::result::Result<DeviceChoice, String> {
    s.parse()
}

fn parse_checkpoint_every(s: &str) -> std::result::Result<CheckpointEvery, String> {
    s.parse()
}

impl RunArgs {
    /// The experiment these flags describe for `game`: the game's defaults (or the
    /// `--experiment` file) with the flags given applied.
    ///
    /// # Errors
    /// An unreadable `--experiment` file, or one for another game.
    pub fn experiment(&self, game: Game) -> Result<Experiment> {
        let mut exp = match &self.experiment {
            Some(path) => {
                let exp = Experiment::load_file(path)?;
                same_game(&exp, game, &format!("{} is", path.display()))?;
                exp
            }
            None => Experiment::new(game, self.algo.unwrap_or(Algo::Gbac)),
        };
        self.apply(&mut exp);
        exp.ask_num_actions()?;
        Ok(exp)
    }

    /// How the run is carried out: the flags that may change on resume.
    ///
    /// # Errors
    /// A bad --env-timeout.
    pub fn options(&self) -> Result<RunOptions> {
        let env_timeout = match self.env_timeout {
            Some(s) if s > 0.0 && s.is_finite() => Some(std::time::Duration::from_secs_f64(s)),
            Some(s) => {
                return Err(format!("--env-timeout {s}: give a positive number of seconds").into());
            }
            None => None,
        };
        Ok(RunOptions {
            checkpoint_every: self.checkpoint_every.unwrap_or_default(),
            env_timeout,
            tensorboard: !self.no_tensorboard,
            overlap: !self.no_overlap,
        })
    }

    /// The saved experiment `saved` with the flags that may change on resume applied
    /// ([`super::RESUMABLE`]); any other flag given must match the run.
    ///
    /// # Errors
    /// A flag that would change the resumed run, named with both values.
    pub fn resumed(&self, saved: &Experiment) -> Result<Experiment> {
        let mut wanted = saved.clone();
        self.apply(&mut wanted);
        let changed = saved.resume_conflicts(&wanted);
        if !changed.is_empty() {
            return Err(format!(
                "--resume continues the run with its saved settings, and these flags would \
                 change it: {}. Remove them (only --total-steps, --eval-episodes, --device, \
                 --checkpoint-every and --env-timeout may change on resume), or start a new run \
                 in another --run-dir",
                changed.join("; ")
            )
            .into());
        }
        Ok(wanted)
    }

    /// Sets the fields of `exp` that these flags give, and no others.
    fn apply(&self, exp: &mut Experiment) {
        if let Some(algo) = self.algo {
            exp.algo = algo;
        }
        if let Some(id) = &self.env_id
            && exp.env_id.as_ref() != Some(id)
        {
            exp.env_id = Some(id.clone());
            exp.num_actions = None;
        }
        let t = &mut exp.train;
        macro_rules! set {
            ($($flag:ident => $field:expr),* $(,)?) => {
                $(if let Some(v) = self.$flag { $field = v; })*
            };
        }
        set!(
            patches => exp.patches,
            glimpse => exp.glimpse,
            total_steps => t.total_timesteps,
            num_envs => t.num_envs,
            seed => t.seed,
            num_steps => t.num_steps,
            num_minibatches => t.num_minibatches,
            update_epochs => t.update_epochs,
            update_shards => t.update_shards,
            act_parts => t.act_parts,
            learning_rate => t.learning_rate,
            loc_learning_rate => t.loc_learning_rate,
            clip_coef => t.clip_coef,
            loc_clip_coef => t.loc_clip_coef,
            ent_coef => t.ent_coef,
            loc_ent_coef => t.loc_ent_coef,
            vf_coef => t.vf_coef,
            max_grad_norm => t.max_grad_norm,
            gamma => t.gamma,
            gae_lambda => t.gae_lambda,
            eval_episodes => exp.eval_episodes,
            env_backend => exp.backend,
            device => exp.device,
            location_sigma => exp.location_sigma,
        );
        if self.no_target_kl {
            t.target_kl = None;
        }
        if self.target_kl.is_some() {
            t.target_kl = self.target_kl;
        }
        if let Some(eps) = self.adam_eps {
            t.adam_eps = eps;
        }
        t.anneal_lr &= !self.no_anneal_lr;
        t.norm_adv &= !self.no_norm_adv;
        t.clip_vloss &= !self.no_clip_vloss;
        t.quirks.minibatch_mean_location_ratio |= self.quirk_minibatch_location_ratio;
        t.quirks.location_reset_each_rollout |= self.quirk_location_reset;
        t.quirks.kl_stop_last_minibatch |= self.quirk_kl_last_minibatch;
        t.quirks.steps_as_sequence |= self.quirk_steps_as_sequence;
        exp.detach_locator_input |= self.quirk_detach_locator;
        exp.learn_location_sigma =
            (exp.learn_location_sigma || self.learn_location_sigma) && !self.fixed_location_sigma;
        exp.resize |= self.resize;
        if let Some(h_g) = self.random_h_g {
            exp.random_h_g = Some(h_g);
        }
    }
}

/// Runs the command line for `game`: what the examples' `main` is.
pub fn main(game: Game) -> ExitCode {
    let cli = Cli::parse();
    match run(game, cli) {
        // A run a signal stopped (with its checkpoint) is not a success: 130 / 143.
        Ok(()) => match super::stopped_by_signal() {
            Some(sig) => ExitCode::from((128 + sig) as u8),
            None => ExitCode::SUCCESS,
        },
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Runs a parsed command line for `game`.
///
/// # Errors
/// Whatever the command fails with, as a message.
pub fn run(game: Game, cli: Cli) -> Result<()> {
    match cli.command {
        None => train_one(game, &cli.run),
        Some(Command::Eval {
            run_dir,
            pretrained,
            checkpoint,
            out,
            frame,
            eval_episodes,
            device,
        }) => {
            let (dir, out) = match (run_dir, pretrained) {
                (Some(dir), false) => (dir, out),
                _ => {
                    let dir = super::pretrained::shipped(game);
                    if !dir.is_dir() {
                        return Err(format!(
                            "this checkout ships no pretrained {} agent ({} does not exist): \
                             train one, then `export --run-dir RUN --out {}`",
                            game.name(),
                            dir.display(),
                            dir.display()
                        )
                        .into());
                    }
                    super::pretrained::verify(&dir)?;
                    let out = out.or_else(|| {
                        Some(PathBuf::from("runs").join(format!("pretrained-{}", game.name())))
                    });
                    (dir, out)
                }
            };
            eval(
                &dir,
                &EvalOptions {
                    checkpoint,
                    out,
                    frame,
                },
                eval_episodes,
                device,
            )
        }
        Some(Command::Export { run_dir, out }) => {
            let bytes = super::pretrained::export(&run_dir, &out)?;
            println!(
                "exported {} to {} ({:.1} MB of weights; check with `sha256sum -c SHA256SUMS` \
                 there, test with `eval --run-dir {}`)",
                run_dir.display(),
                out.display(),
                bytes as f64 / 1e6,
                out.display()
            );
            Ok(())
        }
        Some(Command::Record { run_dir, out }) => {
            let bytes = super::record::write(&run_dir, &out)?;
            println!(
                "recorded {} in {} ({:.2} MB; `report {}` reads it)",
                run_dir.display(),
                out.display(),
                bytes as f64 / 1e6,
                out.display()
            );
            Ok(())
        }
        Some(Command::Seeds {
            seeds,
            parallel,
            run,
        }) => seeds_of(game, seeds, parallel, &run),
        Some(Command::Sweep {
            patch_counts,
            sizes,
            seeds,
            slurm,
            run,
        }) => sweep(game, &patch_counts, &sizes, seeds, slurm.as_deref(), &run),
        Some(Command::Report { dirs, out }) => report(&expand(&dirs)?, &out),
        Some(Command::Diagnostics { dirs, out }) => diagnostics(&expand(&dirs)?, &out),
    }
}

/// Train and test one run (or print its summary, or resume it).
fn train_one(game: Game, args: &RunArgs) -> Result<()> {
    let exp = args.experiment(game)?;
    if args.summary {
        return summary(&exp);
    }
    let dir = args
        .run_dir
        .clone()
        .unwrap_or_else(|| default_run_dir(&exp));
    let options = args.options()?;
    if args.resume {
        let saved = Experiment::load(&dir)?;
        same_game(&saved, game, &format!("{} holds", dir.display()))?;
        let exp = args.resumed(&saved)?;
        println!("resuming {} with its saved settings", saved.run_name());
        return train_and_test(&exp, &dir, true, options);
    }
    train_and_test(&exp, &dir, false, options)
}

/// Test a trained run's best checkpoint again, with other episodes or device if given.
fn eval(
    run_dir: &Path,
    options: &EvalOptions,
    eval_episodes: Option<usize>,
    device: Option<DeviceChoice>,
) -> Result<()> {
    let mut exp = Experiment::load(run_dir)?;
    if let Some(n) = eval_episodes {
        exp.eval_episodes = n;
    }
    if let Some(d) = device {
        exp.device = d;
    }
    test(&exp, run_dir, options)
}

/// Train and test `seeds` seeds from the run's own, then report over them.
fn seeds_of(game: Game, seeds: u64, parallel: bool, run: &RunArgs) -> Result<()> {
    let base = run.experiment(game)?;
    let root = run
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}-seeds", base.run_name())));
    let seed_list: Vec<u64> = (0..seeds).map(|k| base.train.seed + k).collect();
    let (runs, notes) = grid(&base, &[base.patches], &[base.glimpse], &seed_list, &root);
    if let Some(note) = notes.first() {
        return Err(note.clone().into());
    }
    run_and_report(&runs, parallel, run.resume, run.options()?, &root)
}

/// Train and test a grid of glimpses (or write it as a Slurm job array), then report.
fn sweep(
    game: Game,
    patch_counts: &[usize],
    sizes: &[usize],
    seeds: u64,
    slurm: Option<&Path>,
    run: &RunArgs,
) -> Result<()> {
    let base = run.experiment(game)?;
    let root = run
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}-sweep", base.game_name())));
    let seed_list: Vec<u64> = (0..seeds).map(|k| base.train.seed + k).collect();
    let (runs, notes) = grid(&base, patch_counts, sizes, &seed_list, &root);
    for note in &notes {
        println!("{note}");
    }
    if runs.is_empty() {
        return Err("no glimpse of the grid fits the frame".into());
    }
    if let Some(path) = slurm {
        let repo = std::env::current_dir()?;
        write_experiment_files(&runs, &root)?;
        let script = slurm_script(&runs, game.name(), &repo, &root);
        std::fs::write(path, script)
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        println!(
            "wrote {} ({} array tasks); build with `cargo build --release --example {}`, submit with `sbatch {}`, then report with `cargo run --release --example {} -- report {}`",
            path.display(),
            runs.len(),
            game.name(),
            path.display(),
            game.name(),
            root.display()
        );
        return Ok(());
    }
    run_and_report(&runs, false, run.resume, run.options()?, &root)
}

fn summary(exp: &Experiment) -> Result<()> {
    exp.validate()?;
    let summary = exp.summary()?;
    println!("{}", exp.summary_line());
    println!("{summary}");
    println!("parameters: {}", summary.total());
    Ok(())
}

/// Trains and tests (a resumed `exp` is the run's own, from [`RunArgs::resumed`]).
fn train_and_test(exp: &Experiment, dir: &Path, resume: bool, options: RunOptions) -> Result<()> {
    // One lock for training and the test after it: no other process slips in between.
    let _lock = gbac_ppo::RunLock::acquire(dir)?;
    let summary = exp.train_with(dir, resume, options).map_err(|e| {
        // Whatever stopped the run, say where its work is kept and how to go on; not where
        // a checkpoint could not be read (the hint reads it too), or where the message
        // says it already.
        let ppo = e.downcast_ref::<gbac_ppo::PpoError>();
        let unreadable = match ppo {
            Some(gbac_ppo::PpoError::Checkpoint { .. }) => true,
            Some(gbac_ppo::PpoError::Io { path, .. }) => {
                path.extension().is_some_and(|x| x == "ckpt")
            }
            _ => false,
        };
        let write_failed = matches!(ppo, Some(gbac_ppo::PpoError::CheckpointWrite { .. }));
        let text = e.to_string();
        match resume_hint(dir) {
            Some(hint) if !text.contains("--resume") && !unreadable => {
                format!("{text}\n{hint}").into()
            }
            None if write_failed => format!(
                "{text}\nnothing to resume yet: free space (or fix the permissions), then run \
                 the same command again to start over"
            )
            .into(),
            _ => e,
        }
    })?;
    println!("\n{summary}");
    if !summary.interrupted {
        println!(
            "checkpoints, metrics.jsonl and episodes.jsonl{} are in {}; train it longer \
             with --run-dir {} --resume --total-steps N",
            if options.tensorboard {
                " (and TensorBoard's event file)"
            } else {
                ""
            },
            dir.display(),
            dir.display()
        );
    }
    if summary.interrupted {
        let why = super::stopped_by_signal().map_or("interrupted".to_string(), |sig| {
            format!("stopped by {}", super::signal_name(sig))
        });
        println!(
            "{why}: the last checkpoint is in {}; continue with --run-dir {} --resume",
            dir.display(),
            dir.display()
        );
        return Ok(());
    }
    test(exp, dir, &EvalOptions::default())
}

/// What a message about a stopped run ends with: where its last checkpoint is and the
/// command that continues it; `None` when `dir` holds no readable checkpoint.
///
/// ```no_run
/// # let dir = std::path::Path::new("runs/catch-gbac-2p12-s3");
/// if let Some(hint) = gbac::experiment::cli::resume_hint(dir) {
///     eprintln!("{hint}");
/// }
/// ```
pub fn resume_hint(dir: &Path) -> Option<String> {
    let meta = gbac_ppo::Checkpoint::load_meta(&gbac_ppo::RunDir::new(dir).latest()).ok()?;
    Some(format!(
        "the last checkpoint (update {}, {} steps) is in {}; continue with --run-dir {} --resume",
        meta.update,
        meta.global_step,
        dir.display(),
        dir.display()
    ))
}

fn test(exp: &Experiment, dir: &Path, options: &EvalOptions) -> Result<()> {
    let (_, name) = options.checkpoint.resolve(dir)?;
    let which = match (&options.checkpoint, name.as_str()) {
        (TestCheckpoint::Best, "best.ckpt") => "the best checkpoint (best.ckpt)".to_string(),
        (TestCheckpoint::Best, _) => "the latest checkpoint (latest.ckpt: no best yet)".into(),
        (TestCheckpoint::Latest, _) => "the latest checkpoint (latest.ckpt)".into(),
        (TestCheckpoint::File(_), _) => format!("the checkpoint {name}"),
    };
    println!("testing {which} for {} episodes...", exp.eval_episodes);
    let out = options.out_dir(dir);
    let r = exp.evaluate_with(dir, options)?;
    println!(
        "test: {:.2} +- {:.2} over {} episodes (best training average {}); results in {}",
        r.test_mean,
        r.test_std,
        r.test_episodes,
        r.train_max_avg.map_or("-".into(), |v| format!("{v:.2}")),
        out.join("results.json").display()
    );
    if let Some(t) = options.frame {
        println!(
            "frame {t} of the test episode: {}",
            out.join(format!("frame-{t}.png")).display()
        );
    }
    Ok(())
}

/// Runs experiments one after another, or as child processes of this program at once,
/// then reports them into `root/report`.
fn run_and_report(
    runs: &[SweepRun],
    parallel: bool,
    resume: bool,
    options: RunOptions,
    root: &Path,
) -> Result<()> {
    run_all(runs, parallel, resume, options, root)?;
    if super::stopped_by_signal().is_some() {
        // Stopped: the runs so far keep their checkpoints; no report is drawn.
        return Ok(());
    }
    let dirs: Vec<PathBuf> = runs.iter().map(|r| r.dir.clone()).collect();
    report(&dirs, &root.join("report"))
}

/// Whether `dir` holds `exp`'s run trained to its plan and tested for its episodes: a
/// `results.json` of at least the planned steps and of `exp.eval_episodes` episodes. With
/// `--resume`, `seeds` and `sweep` pass over such a run instead of testing it again; a run
/// given a longer `--total-steps`, or other test episodes, is not passed over.
fn finished_and_tested(exp: &Experiment, dir: &Path) -> bool {
    super::Results::load(dir).is_ok_and(|r| {
        r.steps >= exp.train.steps_to_train() && r.test_episodes == exp.eval_episodes
    })
}

fn run_all(
    runs: &[SweepRun],
    parallel: bool,
    resume: bool,
    options: RunOptions,
    root: &Path,
) -> Result<()> {
    let (done, runs): (Vec<SweepRun>, Vec<SweepRun>) = runs
        .iter()
        .cloned()
        .partition(|run| resume && finished_and_tested(&run.experiment, &run.dir));
    for run in &done {
        println!(
            "{}: finished and tested ({} in {}), passed over",
            run.experiment.run_name(),
            super::results::RESULTS_FILE,
            run.dir.display()
        );
    }
    if !parallel {
        for SweepRun {
            experiment: exp,
            dir,
        } in &runs
        {
            train_and_test(
                exp,
                dir,
                resume && dir.join(super::EXPERIMENT_FILE).is_file(),
                options,
            )?;
            if super::stopped_by_signal().is_some() {
                // A signal stopped this run: the next one does not start.
                return Ok(());
            }
        }
        return Ok(());
    }
    let exe = std::env::current_exe()?;
    // Each child reads the very experiment this process built, from a file.
    write_experiment_files(&runs, root)?;
    let mut children = Vec::new();
    for SweepRun {
        experiment: exp,
        dir,
    } in &runs
    {
        std::fs::create_dir_all(dir)?;
        let log = std::fs::File::create(dir.join("stdout.log"))?;
        let mut args: Vec<String> = vec![
            "--experiment".into(),
            experiment_file(root, exp).display().to_string(),
            "--run-dir".into(),
            dir.display().to_string(),
        ];
        if resume && dir.join(super::EXPERIMENT_FILE).is_file() {
            args.push("--resume".into());
        }
        args.extend([
            "--checkpoint-every".into(),
            options.checkpoint_every.to_string(),
        ]);
        if let Some(t) = options.env_timeout {
            args.extend(["--env-timeout".into(), t.as_secs_f64().to_string()]);
        }
        if !options.tensorboard {
            args.push("--no-tensorboard".into());
        }
        if !options.overlap {
            args.push("--no-overlap".into());
        }
        println!(
            "started {} (log: {})",
            exp.run_name(),
            dir.join("stdout.log").display()
        );
        children.push((
            exp.run_name(),
            std::process::Command::new(&exe)
                .args(&args)
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()?,
        ));
    }
    let mut failed = Vec::new();
    for (name, mut child) in children {
        if !child.wait()?.success() {
            failed.push(name);
        }
    }
    if failed.is_empty() {
        Ok(())
    } else {
        Err(format!("runs failed (see their stdout.log): {}", failed.join(", ")).into())
    }
}

/// Run directories among `dirs`: each one with `experiment.json`, or those below it (up to
/// three levels down, in name order); an error that names `dirs` where there is none.
fn expand(dirs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    fn walk(dir: &Path, depth: usize, out: &mut Vec<PathBuf>) {
        if dir.join(super::EXPERIMENT_FILE).is_file() {
            out.push(dir.to_path_buf());
            return;
        }
        if depth == 0 {
            return;
        }
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        let mut children: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        children.sort();
        for child in children {
            walk(&child, depth - 1, out);
        }
    }
    let mut out = Vec::new();
    for dir in dirs {
        walk(dir, 3, &mut out);
    }
    if out.is_empty() {
        return Err(format!(
            "no run directory (one holding {}) in or under {}",
            super::EXPERIMENT_FILE,
            dirs.iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
        .into());
    }
    Ok(out)
}

/// `diagnostics`: the runs `runs` in one update-diagnostics PNG, each named by its
/// directory.
fn diagnostics(runs: &[PathBuf], out: &Path) -> Result<()> {
    let mut series = Vec::with_capacity(runs.len());
    for dir in runs {
        let metrics = super::report::read_metrics(dir)?;
        if metrics.is_empty() {
            return Err(format!(
                "{}: no update in its metrics.jsonl yet: nothing to draw",
                dir.display()
            )
            .into());
        }
        let name = dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        series.push((name, metrics));
    }
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .map_err(|e| format!("cannot create {}: {e}", parent.display()))?;
    }
    let about = match series.len() {
        1 => series[0].0.clone(),
        n => format!("{n} runs"),
    };
    super::report::update_diagnostics(&series, &about, out)?;
    println!("diagnostics: {}", out.display());
    Ok(())
}

fn report(dirs: &[PathBuf], out: &Path) -> Result<()> {
    let path = write_report(dirs, out)?;
    println!("report: {}", path.display());
    Ok(())
}

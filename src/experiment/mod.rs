//! The paper's experiments as commands: train, evaluate with the paper's protocol, run
//! seeds and glimpse sweeps, and report (spec §5-§7).
//!
//! An [`Experiment`] is everything a run needs: the game, the model, its glimpse, the PPO
//! settings. [`Experiment::train`] trains it into a run directory, keeping the best
//! 100-episode-average checkpoint, and [`TrainedAgent`] opens a run directory and acts:
//! these are the library's, with or without the `runner` feature.
//!
//! With `runner` (the default): `Experiment::evaluate` tests the best checkpoint for
//! `eval_episodes` episodes and writes `results.json` with a learning curve, a heatmap of
//! glimpse centres and a GIF of a test episode; the command line (`cli`), the seeds and
//! sweeps (`sweep`), the reports (`report`) and the handling of SIGINT / SIGTERM (a signal
//! stops training after the current update, with a checkpoint) come with it. The `pong`,
//! `space_invaders`, `car_racing` and `catch` examples are `cli::main` with their game.
//!
//! ```no_run
//! use gbac::experiment::{Algo, Experiment, Game, TrainedAgent};
//!
//! # fn main() -> gbac::experiment::Result<()> {
//! let mut exp = Experiment::new(Game::Catch, Algo::Gbac);
//! exp.train.total_timesteps = 20_000;
//! let dir = std::path::Path::new("runs/catch-gbac");
//! exp.train(dir, false)?;
//! let agent = TrainedAgent::open(dir)?;
//! println!("{}", agent.experiment().summary_line());
//! # Ok(())
//! # }
//! ```

pub mod agent;
#[cfg(feature = "runner")]
pub mod cli;
#[cfg(feature = "runner")]
pub mod credit;
#[cfg(feature = "runner")]
mod eval;
mod game;
#[cfg(feature = "runner")]
pub mod pretrained;
#[cfg(feature = "runner")]
pub mod record;
#[cfg(feature = "runner")]
pub mod report;
mod results;
mod settings;
#[cfg(feature = "runner")]
mod signals;
pub mod starts;
#[cfg(feature = "runner")]
pub mod sweep;
#[cfg(feature = "runner")]
mod table;
mod training;

pub use agent::{AgentStep, CheckpointKind, TrainedAgent};
#[cfg(feature = "runner")]
pub use eval::{EvalOptions, TestCheckpoint};
pub use game::{Algo, Game, atari_name};
pub use results::Results;
pub use settings::{
    EXPERIMENT_FILE, Experiment, ModelTask, RESUMABLE, RunOptions, default_run_dir, flag_of,
};
#[cfg(feature = "runner")]
pub(crate) use signals::signal_name;
#[cfg(feature = "runner")]
pub use signals::stopped_by_signal;

/// Errors of the experiment commands: each says what failed and what to do.
pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// The commands' result.
pub type Result<T> = std::result::Result<T, Error>;

//! The games and models an experiment names, with the paper's settings for each game.

#[cfg(feature = "runner")]
use clap::ValueEnum;
use gbac_glimpse::FrameShape;
use gbac_networks::ActionSpec;
use gbac_ppo::TrainConfig;
use serde::{Deserialize, Serialize};

/// The game of an experiment, with the paper's settings for it (spec §5 table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "runner", derive(ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Game {
    /// Atari Pong (`PongNoFrameskip-v4`), 15M steps.
    Pong,
    /// Atari SpaceInvaders (`SpaceInvadersNoFrameskip-v4`), 20M steps.
    SpaceInvaders,
    /// Box2D `CarRacing-v3`, continuous actions, 5M steps.
    CarRacing,
    /// gbac's native Catch on a 48x32 frame (no Python), 1M steps.
    Catch,
    /// Any ALE game, named by `--env-id` ([`Experiment::env_id`](super::Experiment::env_id),
    /// e.g. `BreakoutNoFrameskip-v4`, `ALE/MsPacman-v5`), with the Atari wrappers and Pong's
    /// settings, 10M steps; its action count is the game's.
    Atari,
}

impl Game {
    /// Its name in file and directory names.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pong => "pong",
            Self::SpaceInvaders => "space_invaders",
            Self::CarRacing => "car_racing",
            Self::Catch => "catch",
            Self::Atari => "atari",
        }
    }

    /// The environment id (for [`Game::Atari`], a placeholder: the experiment names the game).
    pub fn env_id(self) -> &'static str {
        match self {
            Self::Atari => "an ALE game (--env-id)",
            Self::Pong => "PongNoFrameskip-v4",
            Self::SpaceInvaders => "SpaceInvadersNoFrameskip-v4",
            Self::CarRacing => "CarRacing-v3",
            Self::Catch => "gbac native Catch 48x32",
        }
    }

    /// The paper's PPO settings for the game (Catch: the test suite's).
    pub fn train_config(self) -> TrainConfig {
        match self {
            // The update on both cores (`update_shards`); the native tasks' small runs keep
            // the one-thread update, so their results equal earlier versions'. The envs are
            // acted on at once (`act_parts` 1): overlapping two halves with the model did
            // not pay on a 2-core machine (docs/networks.md).
            Self::Pong => TrainConfig {
                total_timesteps: 15_000_000,
                update_shards: 2,
                ..TrainConfig::atari()
            },
            Self::SpaceInvaders => TrainConfig {
                total_timesteps: 20_000_000,
                update_shards: 2,
                ..TrainConfig::atari()
            },
            Self::Atari => TrainConfig {
                update_shards: 2,
                ..TrainConfig::atari()
            },
            Self::CarRacing => TrainConfig {
                update_shards: 2,
                ..TrainConfig::car_racing()
            },
            Self::Catch => TrainConfig {
                num_envs: 8,
                num_steps: 32,
                num_minibatches: 2,
                update_epochs: 4,
                // 3,907 rollouts of 8 x 32: where the action learner has converged on every
                // seed measured (docs/ppo.md, "Catch: the budget decided the comparison").
                total_timesteps: 1_000_000,
                learning_rate: 1e-3,
                loc_learning_rate: 1e-3,
                loc_ent_coef: 0.01,
                clip_coef: 0.2,
                seed: 3,
                ..TrainConfig::atari()
            },
        }
    }

    /// The paper's best glimpse for the game: `(patches, size)`.
    pub fn default_glimpse(self) -> (usize, usize) {
        match self {
            Self::Pong | Self::SpaceInvaders | Self::Atari => (3, 40),
            Self::CarRacing => (2, 40),
            Self::Catch => (2, 12),
        }
    }

    /// The location policy's sigma: the paper's fixed 0.1 on the paper's games; on Catch the
    /// starting value 1.0 of a learned sigma (close to uniform glimpses), the setting that
    /// beat random glimpses on every seed measured, where 0.1 does not find the paddle
    /// (docs/ppo.md, "Learning where to look").
    pub fn default_location_sigma(self) -> f64 {
        if self == Self::Catch { 1.0 } else { 0.1 }
    }

    /// Whether GBAC learns its location sigma by default: on Catch (with a location entropy
    /// bonus of 0.01); never on the paper's games, where the paper fixes it
    /// (`--learn-location-sigma` makes it an option there).
    pub fn default_learn_location_sigma(self) -> bool {
        self == Self::Catch
    }

    /// PPO Random's glimpse features on this game: 512 on the paper's games (its code's
    /// glimpse network ends in an FC of 512 on every game, not in GBAC's `h_g`), GBAC's
    /// `h_g` (`None`) on the native tasks.
    pub fn default_random_h_g(self) -> Option<usize> {
        match self {
            Self::Pong | Self::SpaceInvaders | Self::CarRacing | Self::Atari => {
                Some(gbac_networks::PAPER_RANDOM_H_G)
            }
            Self::Catch => None,
        }
    }

    /// The model's frame `[C, H, W]` (before frame stacking).
    pub fn frame(self, resize: bool) -> FrameShape {
        match self {
            Self::Pong | Self::SpaceInvaders | Self::Atari if resize => FrameShape::new(1, 84, 84),
            Self::Pong | Self::SpaceInvaders | Self::Atari => FrameShape::new(1, 210, 160),
            Self::CarRacing => FrameShape::new(1, 96, 96),
            Self::Catch => FrameShape::new(1, 48, 32),
        }
    }

    /// Whether it is an ALE game (the Atari wrappers, `--resize`).
    pub fn is_atari(self) -> bool {
        matches!(self, Self::Pong | Self::SpaceInvaders | Self::Atari)
    }

    /// The action space ([`Game::Atari`]'s is the game's, which the experiment holds: this
    /// gives `None` for it).
    pub fn actions(self) -> Option<ActionSpec> {
        Some(match self {
            Self::Atari => return None,
            Self::Pong | Self::SpaceInvaders => ActionSpec::Discrete(6),
            Self::CarRacing => ActionSpec::Continuous(3),
            Self::Catch => ActionSpec::Discrete(3),
        })
    }
}

/// A file and directory name for an ALE id: `BreakoutNoFrameskip-v4` -> `breakout-v4`,
/// `ALE/MsPacman-v5` -> `ms_pacman-v5`.
///
/// ```
/// use gbac::experiment::atari_name;
///
/// assert_eq!(atari_name("BreakoutNoFrameskip-v4"), "breakout-v4");
/// assert_eq!(atari_name("ALE/MsPacman-v5"), "ms_pacman-v5");
/// assert_eq!(atari_name("SpaceInvadersNoFrameskip-v4"), "space_invaders-v4");
/// ```
pub fn atari_name(env_id: &str) -> String {
    let id = env_id.strip_prefix("ALE/").unwrap_or(env_id);
    let id = id
        .replacen("NoFrameskip", "", 1)
        .replacen("Deterministic", "", 1);
    let mut out = String::with_capacity(id.len() + 4);
    let mut prev_lower = false;
    for ch in id.chars() {
        if ch.is_ascii_uppercase() {
            if prev_lower {
                out.push('_');
            }
            out.push(ch.to_ascii_lowercase());
            prev_lower = false;
        } else if ch.is_ascii_alphanumeric() || ch == '-' {
            out.push(ch);
            prev_lower = ch.is_ascii_lowercase() || ch.is_ascii_digit();
        } else {
            out.push('_');
            prev_lower = false;
        }
    }
    out
}

/// The model of an experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "runner", derive(ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Algo {
    /// GBAC: learns where to look and what to do.
    Gbac,
    /// PPO on 4 stacked full frames.
    Ppo,
    /// PPO+LSTM on one full frame.
    PpoLstm,
    /// PPO with GBAC's glimpse network at uniformly random locations.
    PpoRandom,
}

impl Algo {
    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gbac => "gbac",
            Self::Ppo => "ppo",
            Self::PpoLstm => "ppo-lstm",
            Self::PpoRandom => "ppo-random",
        }
    }

    /// Whether it reads glimpses.
    pub fn has_glimpse(self) -> bool {
        matches!(self, Self::Gbac | Self::PpoRandom)
    }
}

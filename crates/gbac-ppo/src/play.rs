//! Test episodes: a model plays whole episodes on a batch of envs, without learning.

use gbac_envs::VecEnv;
use gbac_envs::wrappers::ObservationNormalizer;
use gbac_networks::{Act, ActMode, Agent};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;

use crate::PpoError;
use crate::stepping::{EnvStep, Observer, act_and_step};

/// What [`play_episodes`] tells its caller as it plays.
#[derive(Debug)]
pub enum PlayEvent<'a> {
    /// The model acted on the current frames: env 0's frame (`[C, H, W]`), what the model
    /// chose for every env, and how many episodes are done so far.
    Acted {
        /// Env 0's frame, as the env gave it.
        frame: &'a [u8],
        /// The model's choice for every env (actions, glimpse locations, values).
        act: &'a Act,
        /// Episodes finished before this step.
        episodes_done: usize,
    },
    /// An episode of env `env` finished.
    Finished {
        /// The env whose episode finished.
        env: usize,
    },
}

/// Plays `episodes` test episodes of `model` on `envs` and returns their returns, in the
/// order they finished.
///
/// The envs are reset with `seed` (env `i` with `seed + i`) and the model's sampling draws
/// from an RNG seeded with `seed`, so a test is repeatable. `mode` chooses actions and
/// glimpse locations ([`ActMode::Greedy`]: the modes; [`ActMode::Sample`]: draws); with
/// `norm`, frames are normalised with those statistics, frozen (CarRacing's observation
/// normalisation). The returns are the episode statistics' (`info.episode`), so `envs`
/// must record them: wrap each env in
/// [`EpisodeStatistics`](gbac_envs::wrappers::EpisodeStatistics), innermost, to see the
/// unclipped return. `on` hears of every step and finished episode (recording a video,
/// a heatmap, progress).
///
/// ```
/// use gbac_envs::ThreadedVecEnv;
/// use gbac_envs::native::{Catch, CatchConfig};
/// use gbac_envs::wrappers::EpisodeStatistics;
/// use gbac_networks::{ActMode, ActionSpec, FrameShape, GbacConfig, RetinaConfig};
/// use gbac_ppo::play_episodes;
///
/// let envs = (0..4)
///     .map(|_| EpisodeStatistics::new(Catch::new(CatchConfig::small()).unwrap()))
///     .collect();
/// let mut envs = ThreadedVecEnv::new(envs).unwrap();
/// let frame = FrameShape::new(1, 48, 32);
/// let model = GbacConfig::small(frame, RetinaConfig::new(12, 2), ActionSpec::Discrete(3))
///     .init(&burn::tensor::Device::flex())
///     .unwrap();
/// let returns = play_episodes(&model, &mut envs, 6, 7, ActMode::Greedy, None, |_| {}).unwrap();
/// assert_eq!(returns.len(), 6);
/// ```
///
/// # Errors
/// The model's and the envs' errors; [`PpoError::Config`] for `episodes` 0.
pub fn play_episodes<A: Agent, V: VecEnv + ?Sized>(
    model: &A,
    envs: &mut V,
    episodes: usize,
    seed: u64,
    mode: ActMode,
    norm: Option<ObservationNormalizer>,
    mut on: impl FnMut(PlayEvent<'_>),
) -> Result<Vec<f64>, PpoError> {
    if episodes == 0 {
        return Err(PpoError::Config(
            "play_episodes needs at least one episode to play".into(),
        ));
    }
    let n = envs.num_envs();
    let frame_len = envs.observation_spec().len();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    envs.reset(seed)?;
    let mut starts = vec![true; n];
    let mut state = model.initial_state(n);
    let mut returns = Vec::with_capacity(episodes);
    let mut observer = Observer::new(norm);
    observer.observe(envs.observations(), n, false);
    let mut step = EnvStep::default();
    while returns.len() < episodes {
        let episodes_done = returns.len();
        let act = act_and_step(
            model,
            envs,
            &mut observer,
            false,
            &mut starts,
            &state,
            mode,
            &mut rng,
            |o| {
                on(PlayEvent::Acted {
                    frame: &o.raw[..frame_len],
                    act: o.act,
                    episodes_done,
                })
            },
            &mut step,
        )?;
        for (i, e) in &step.episodes {
            if returns.len() < episodes {
                returns.push(e.episode_return);
            }
            on(PlayEvent::Finished { env: *i });
        }
        state = act.state;
    }
    Ok(returns)
}

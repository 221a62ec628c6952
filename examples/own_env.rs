//! Your own environment: a small pixel task written here, checked, trained with GBAC and with
//! PPO Random through the library API, and tested.
//!
//! The task, "Lamps": a dark 32x32 frame with four dim lamps in its top-left corner; each
//! step one of them is lit, and the agent scores 1 by naming it (actions 0-3). An episode
//! is 16 steps: random play scores 4, an agent that sees every lamp 16. The glimpse is two
//! patches, 8x8 and 16x16: from the centre, where GBAC's locations start, it sees one lamp;
//! from the top-left corner, all four. So GBAC has to learn where to look, and PPO Random
//! sees every lamp only when its draw happens to land there.
//!
//! ```text
//! cargo run --release --example own_env                  # 150,000 steps each, ~2 minutes
//! cargo run --release --example own_env -- 20000         # a shorter run (what CI runs)
//! cargo run --release --example own_env -- 150000 2      # seed 2
//! ```
//!
//! It needs only the library: `default-features = false, features = ["flex"]` builds it.

use gbac::envs::ThreadedVecEnv;
use gbac::envs::testing::check_env;
use gbac::envs::wrappers::EpisodeStatistics;
use gbac::envs::{Action, ActionSpace, Env, EnvError, FrameShape, Info, Reset, Step};
use gbac::networks::{ActMode, ActionSpec, Agent, GbacConfig, PpoRandomConfig, RetinaConfig};
use gbac::ppo::{ProgressMode, TrainConfig, Trainer, play_episodes};

const SIZE: usize = 32;
const EPISODE_STEPS: u32 = 16;
/// The lamps' top-left corners: a 2x2 block of 4x4 lamps inside the frame's top-left 16x16.
const LAMPS: [(usize, usize); 4] = [(3, 3), (3, 9), (9, 3), (9, 9)];

/// The task. Everything it needs to continue exactly is in `rng`, `lit`, `t` and
/// `started` (the frame is drawn from them), which is what `save_state` writes.
struct Lamps {
    space: ActionSpace,
    rng: u64,
    lit: usize,
    t: u32,
    started: bool,
    frame: Vec<u8>,
}

impl Lamps {
    fn new() -> Self {
        Self {
            space: ActionSpace::Discrete(LAMPS.len()),
            rng: 0,
            lit: 0,
            t: 0,
            started: false,
            frame: vec![0; SIZE * SIZE],
        }
    }

    /// SplitMix64: a whole random stream in one `u64`, so the state is a few bytes.
    fn next_random(&mut self) -> u64 {
        self.rng = self.rng.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.rng;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Lights a random lamp and draws the frame.
    fn light_one(&mut self) {
        self.lit = (self.next_random() % LAMPS.len() as u64) as usize;
        self.draw();
    }

    fn draw(&mut self) {
        self.frame.fill(0);
        for (i, &(row, col)) in LAMPS.iter().enumerate() {
            let value = if i == self.lit { 255 } else { 60 };
            for r in row..row + 4 {
                self.frame[r * SIZE + col..r * SIZE + col + 4].fill(value);
            }
        }
    }
}

impl Env for Lamps {
    fn observation_spec(&self) -> FrameShape {
        FrameShape::new(1, SIZE, SIZE)
    }

    fn action_space(&self) -> &ActionSpace {
        &self.space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Reset<'_>, EnvError> {
        if let Some(seed) = seed {
            self.rng = seed;
        }
        self.t = 0;
        self.started = true;
        self.light_one();
        Ok(Reset {
            observation: &self.frame,
            info: Info::default(),
        })
    }

    fn step(&mut self, action: Action<'_>) -> Result<Step<'_>, EnvError> {
        if !self.started {
            return Err(EnvError::NotReset);
        }
        self.space.check(action)?;
        let reward = f32::from(u8::from(action == Action::Discrete(self.lit)));
        self.t += 1;
        self.light_one();
        Ok(Step {
            observation: &self.frame,
            reward,
            terminated: self.t == EPISODE_STEPS,
            truncated: false,
            info: Info::default(),
        })
    }

    fn save_state(&self) -> Option<Vec<u8>> {
        let mut bytes = self.rng.to_le_bytes().to_vec();
        bytes.extend_from_slice(&self.t.to_le_bytes());
        bytes.extend_from_slice(&[self.lit as u8, u8::from(self.started)]);
        Some(bytes)
    }

    fn load_state(&mut self, state: &[u8]) -> Result<(), EnvError> {
        let [r @ .., t0, t1, t2, t3, lit, started] = state else {
            return Err(EnvError::State("a Lamps state is 14 bytes".into()));
        };
        let rng: [u8; 8] = r
            .try_into()
            .map_err(|_| EnvError::State("a Lamps state is 14 bytes".into()))?;
        if usize::from(*lit) >= LAMPS.len() {
            return Err(EnvError::State(format!("lamp {lit} does not exist")));
        }
        (self.rng, self.t) = (
            u64::from_le_bytes(rng),
            u32::from_le_bytes([*t0, *t1, *t2, *t3]),
        );
        (self.lit, self.started) = (usize::from(*lit), *started == 1);
        self.draw();
        Ok(())
    }
}

/// Eight envs, each recording its episodes' returns (what the trainer and the test read).
fn lamps(n: usize) -> Result<ThreadedVecEnv<EpisodeStatistics<Lamps>>, EnvError> {
    ThreadedVecEnv::new(
        (0..n)
            .map(|_| EpisodeStatistics::new(Lamps::new()))
            .collect(),
    )
}

/// Trains `model` for `steps` env-steps on Lamps, then tests it greedily over 64 episodes.
fn train_and_test<A: Agent + Clone>(
    name: &str,
    model: A,
    steps: u64,
    seed: u64,
) -> Result<(), Box<dyn std::error::Error>> {
    let config = TrainConfig {
        num_envs: 8,
        num_steps: 32,
        num_minibatches: 2,
        total_timesteps: steps,
        learning_rate: 1e-3,
        loc_learning_rate: 1e-3,
        loc_ent_coef: 0.01,
        clip_coef: 0.2,
        seed,
        ..TrainConfig::atari()
    };
    let mut trainer =
        Trainer::new(model, lamps(config.num_envs)?, config)?.with_progress(ProgressMode::Silent);
    let summary = trainer.train()?;
    let trained = trainer.model().valid();
    let mut test_envs = lamps(8)?;
    let returns = play_episodes(
        &trained,
        &mut test_envs,
        64,
        1_000_003,
        ActMode::Greedy,
        None,
        |_| {},
    )?;
    let mean = returns.iter().sum::<f64>() / returns.len() as f64;
    println!(
        "{name:<10} trained {} steps: last-100 average {:.2}, test (64 greedy episodes) {mean:.2} \
         (random play 4, every lamp seen 16)",
        summary.global_step,
        trainer.avg_return_last_100().unwrap_or(f64::NAN),
    );
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let arg = |i: usize, default: u64| -> Result<u64, String> {
        std::env::args().nth(i).map_or(Ok(default), |s| {
            s.parse()
                .map_err(|_| format!("usage: own_env [STEPS] [SEED], got {s}"))
        })
    };
    let (steps, seed) = (arg(1, 150_000)?, arg(2, 1)?);
    // The contract the trainers rely on: seeded determinism, NotReset, bad actions refused,
    // saved states that continue exactly.
    check_env(Lamps::new, 200)?;

    let device = gbac::device::default_device().autodiff();
    // The weights come from the seed too.
    let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(seed);
    let frame = FrameShape::new(1, SIZE, SIZE);
    let gbac = GbacConfig::small(frame, RetinaConfig::new(8, 2), ActionSpec::Discrete(4))
        .with_location_sigma(1.0)
        .with_learn_location_sigma(true);
    let random = PpoRandomConfig::matching(&gbac);
    train_and_test("GBAC", gbac.init_with_rng(&mut rng, &device)?, steps, seed)?;
    train_and_test(
        "PPO Random",
        random.init_with_rng(&mut rng, &device)?,
        steps,
        seed,
    )?;
    Ok(())
}

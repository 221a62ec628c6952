//! GBAC against PPO Random on a Catch where the glimpse matters: each glimpse is 2 patches of
//! 12 (12x12 and 24x24 pixels) on a 48x32 frame, so the coarse patch covers half the frame's
//! height and the paddle is out of view from the centre; an agent must learn where to look.

use burn::tensor::Device;
use gbac_envs::ThreadedVecEnv;
use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::wrappers::EpisodeStatistics;
use gbac_networks::{ActionSpec, Agent, GbacConfig, PpoRandomConfig};
use gbac_ppo::{ProgressMode, TrainConfig, Trainer};

/// 48x32 frames, 2x2 ball falling 2 rows a step, 6-wide paddle moving 2 columns, 5 balls:
/// random play scores about -2.8, perfect play +5.
fn envs() -> ThreadedVecEnv<EpisodeStatistics<Catch>> {
    let envs = (0..8)
        .map(|_| EpisodeStatistics::new(Catch::new(CatchConfig::small()).unwrap()))
        .collect();
    ThreadedVecEnv::new(envs).unwrap()
}

const BUDGET: u64 = 250_000;

fn train<A: Agent + Clone>(model: A) -> f64 {
    let config = TrainConfig {
        num_envs: 8,
        num_steps: 32,
        num_minibatches: 2,
        update_epochs: 4,
        total_timesteps: BUDGET,
        learning_rate: 1e-3,
        loc_learning_rate: 1e-3,
        clip_coef: 0.2,
        seed: 3,
        ..TrainConfig::atari()
    };
    let mut trainer = Trainer::new(model, envs(), config)
        .unwrap()
        .with_progress(ProgressMode::Silent);
    trainer.train().unwrap().avg_return_last_100.unwrap()
}

/// Budget: 250,000 env steps each (976 updates of 8 x 32, 2 x 4 epochs, LR 1e-3 for both
/// policies). The location policy's sigma is 0.3 (the paper's Atari setting is 0.1): from a
/// centred start the paddle is out of view, and a wider exploration finds it.
#[test]
fn gbac_beats_random_glimpses() {
    let device = Device::flex().autodiff();
    let gbac = GbacConfig::new(1, 48, 32, 12, 2, ActionSpec::Discrete(3))
        .with_h_g(64)
        .with_h_l(32)
        .with_lstm_hidden(32)
        .with_locator_hidden(16)
        .with_location_sigma(0.3)
        .init(&device)
        .unwrap();
    let random = PpoRandomConfig::new(1, 48, 32, 12, 2, ActionSpec::Discrete(3))
        .with_h_g(64)
        .with_lstm_hidden(32)
        .init(&device)
        .unwrap();
    let g = train(gbac);
    let r = train(random);
    println!(
        "Catch 48x32, glimpse 2 x 12, {BUDGET} steps: GBAC {g:.2}, PPO Random {r:.2} (avg return, last 100 episodes)"
    );
    assert!(
        g > 1.5 && g > r + 1.0,
        "GBAC {g:.2} does not clearly beat PPO Random {r:.2}"
    );
}

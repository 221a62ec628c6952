//! The trainer end to end on native Catch: PPO+LSTM learns, checkpoints resume, bad
//! configurations are refused, the global grad-norm clip is PyTorch's.

use burn::module::Module;
use burn::tensor::Device;
use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::wrappers::EpisodeStatistics;
use gbac_envs::{ActionSpace, Actions, EnvError, FrameShape, ThreadedVecEnv, VecEnv, VecStep};
use gbac_networks::cnn::ConvLayer;
use gbac_networks::{ActionSpec, PpoLstm, PpoLstmConfig};
use gbac_ppo::{ProgressMode, TrainConfig, Trainer};

/// A small Catch: 40x32 frames, 2x2 ball falling 2 rows a step, 8-wide paddle, 5 balls.
fn small_catch() -> CatchConfig {
    CatchConfig {
        height: 40,
        width: 32,
        ball_size: 2,
        ball_speed: 2,
        paddle_width: 8,
        paddle_height: 2,
        paddle_speed: 2,
        num_balls: 5,
        distractors: 0,
    }
}

fn envs(n: usize) -> ThreadedVecEnv<EpisodeStatistics<Catch>> {
    let envs = (0..n)
        .map(|_| EpisodeStatistics::new(Catch::new(small_catch()).unwrap()))
        .collect();
    ThreadedVecEnv::new(envs).unwrap()
}

/// A PPO+LSTM of one small conv on gray `[height, width]` frames, `actions` discrete actions.
fn tiny_ppo_lstm([height, width]: [usize; 2], actions: usize, device: &Device) -> PpoLstm {
    PpoLstmConfig::new(
        gbac_networks::FrameShape::new(1, height, width),
        ActionSpec::Discrete(actions),
    )
    .with_layers(Some(vec![ConvLayer::square(8, 4, 2)]))
    .with_hidden(16)
    .with_lstm_hidden(8)
    .init(device)
    .unwrap()
}

fn small_ppo_lstm(device: &Device) -> PpoLstm {
    PpoLstmConfig::new(
        gbac_networks::FrameShape::new(1, 40, 32),
        ActionSpec::Discrete(3),
    )
    .with_layers(Some(vec![
        ConvLayer::square(16, 4, 2),
        ConvLayer::square(32, 3, 2),
    ]))
    .with_hidden(64)
    .with_lstm_hidden(32)
    .init(device)
    .unwrap()
}

/// A tiny GBAC for the small Catch: 2 patches of 8, `h_g` 32, LSTMs of 16.
fn tiny_gbac() -> gbac_networks::GbacConfig {
    gbac_networks::GbacConfig::new(
        gbac_networks::FrameShape::new(1, 40, 32),
        gbac_networks::RetinaConfig::new(8, 2),
        ActionSpec::Discrete(3),
    )
    .with_h_g(32)
    .with_h_l(16)
    .with_lstm_hidden(16)
    .with_locator_hidden(8)
}

/// A silent trainer of `model` on 8 small Catches writing `dir`, without an event file.
fn silent_run<A: gbac_networks::Agent + Clone>(
    model: A,
    cfg: TrainConfig,
    dir: &std::path::Path,
) -> Trainer<A, ThreadedVecEnv<EpisodeStatistics<Catch>>> {
    Trainer::new(model, envs(8), cfg)
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_tensorboard(false)
        .with_run_dir(dir)
        .unwrap()
}

fn config(total: u64) -> TrainConfig {
    TrainConfig {
        num_envs: 8,
        num_steps: 32,
        num_minibatches: 2,
        update_epochs: 4,
        total_timesteps: total,
        learning_rate: 1e-3,
        clip_coef: 0.2,
        seed: 7,
        ..TrainConfig::atari()
    }
}

/// Budget: 61,440 env steps (240 updates of 8 x 32). Random play scores about -2.5 per
/// 5-ball episode, the oracle +5.
#[test]
fn ppo_lstm_learns_catch() {
    let device = Device::flex().autodiff();
    let mut trainer = Trainer::new(small_ppo_lstm(&device), envs(8), config(61_440))
        .unwrap()
        .with_progress(ProgressMode::Silent);
    let summary = trainer.train().unwrap();
    let avg = summary.avg_return_last_100.unwrap();
    println!(
        "PPO+LSTM on small Catch after {} steps: avg return (last 100 episodes) {avg:.2}",
        summary.global_step
    );
    assert!(avg > 2.0, "PPO+LSTM did not learn Catch: {summary:?}");
}

#[test]
fn a_run_directory_records_metrics_and_resumes() {
    let device = Device::flex().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(8 * 32 * 6);
    let mut trainer = Trainer::new(small_ppo_lstm(&device), envs(8), cfg.clone())
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_tensorboard(false)
        .with_run_dir(dir.path())
        .unwrap();
    let first = trainer.train_until(3).unwrap();
    assert_eq!(first.updates, 3);
    let saved = trainer.model().clone();
    drop(trainer);
    assert!(
        gbac_ppo::tensorboard::event_files(dir.path())
            .unwrap()
            .is_empty(),
        "with_tensorboard(false) writes no event file"
    );

    let metrics = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    assert_eq!(metrics.lines().count(), 3);
    let line: serde_json::Value = serde_json::from_str(metrics.lines().last().unwrap()).unwrap();
    for key in [
        "charts/SPS",
        "losses/value_loss",
        "losses/policy_loss",
        "losses/explained_variance",
        "charts/learning_rate",
    ] {
        assert!(line.get(key).is_some(), "{key} missing in {line}");
    }
    assert!(dir.path().join("config.json").exists() && dir.path().join("latest.ckpt").exists());

    // Resume: the same parameters, counters and config come back, and training goes on.
    let fresh = small_ppo_lstm(&device);
    let mut resumed = Trainer::resume(dir.path(), fresh, envs(8))
        .unwrap()
        .with_progress(ProgressMode::Silent);
    assert_eq!(resumed.updates_done(), 3);
    assert_eq!(resumed.config(), &cfg);
    let a = saved.clone().into_record().into_bytes().unwrap().to_vec();
    let b = resumed
        .model()
        .clone()
        .into_record()
        .into_bytes()
        .unwrap()
        .to_vec();
    assert_eq!(a, b, "the resumed model equals the saved one");
    let done = resumed.train().unwrap();
    assert_eq!(done.updates, 6);
    assert_eq!(
        std::fs::read_to_string(dir.path().join("metrics.jsonl"))
            .unwrap()
            .lines()
            .count(),
        6
    );
    // The resumed trainer keeps an event file (the default): all six updates, the three
    // trained without one included.
    let events = gbac_ppo::tensorboard::event_files(dir.path()).unwrap();
    assert_eq!(events.len(), 1, "{events:?}");
    let steps: std::collections::BTreeSet<i64> = gbac_ppo::tensorboard::read_scalars(&events[0])
        .unwrap()
        .iter()
        .map(|s| s.step)
        .collect();
    assert_eq!(
        steps.into_iter().collect::<Vec<_>>(),
        [256, 512, 768, 1024, 1280, 1536]
    );
}

/// GBAC's lines carry the location sigma after each update (the learned one moves from its
/// start, and its last value is the trained model's); a model without a location policy
/// writes no such key.
#[test]
fn the_location_sigma_is_logged_each_update() {
    let device = Device::flex().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let gbac = tiny_gbac()
        .with_location_sigma(1.0)
        .with_learn_location_sigma(true)
        .init(&device)
        .unwrap();
    let mut trainer = silent_run(gbac, config(8 * 32 * 3), dir.path());
    trainer.train().unwrap();
    let (lines, bad) =
        gbac_ppo::read_json_lines::<gbac_ppo::Metrics>(&dir.path().join("metrics.jsonl")).unwrap();
    assert_eq!((lines.len(), bad), (3, 0));
    let sigmas: Vec<[f64; 2]> = lines.iter().map(|m| m.location_sigma.unwrap()).collect();
    assert_eq!(sigmas[2], trainer.model().location_sigma());
    assert!(
        sigmas
            .iter()
            .all(|s| s.iter().all(|v| (*v - 1.0).abs() > 1e-7)),
        "the learned sigma moved from 1.0: {sigmas:?}"
    );
    let scalars = lines[2].scalars();
    for (i, tag) in ["charts/location_sigma/row", "charts/location_sigma/col"]
        .iter()
        .enumerate()
    {
        assert!(scalars.contains(&((*tag).into(), sigmas[2][i])), "{tag}");
    }

    let dir = tempfile::tempdir().unwrap();
    let mut trainer = silent_run(small_ppo_lstm(&device), config(8 * 32), dir.path());
    trainer.train().unwrap();
    let text = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    assert!(!text.contains("location_sigma"), "{text}");
}

/// Each update's scalars in the event file, once, at its step: what `metrics.jsonl` holds.
fn assert_events_match_metrics(dir: &std::path::Path) {
    let events = gbac_ppo::tensorboard::event_files(dir).unwrap();
    assert_eq!(events.len(), 1, "one event file: {events:?}");
    let (lines, _) =
        gbac_ppo::read_json_lines::<gbac_ppo::Metrics>(&dir.join("metrics.jsonl")).unwrap();
    let want: Vec<(i64, String, f32)> = lines
        .iter()
        .flat_map(|m| {
            m.scalars()
                .into_iter()
                .map(|(tag, v)| (m.global_step as i64, tag, v as f32))
        })
        .collect();
    let got: Vec<(i64, String, f32)> = gbac_ppo::tensorboard::read_scalars(&events[0])
        .unwrap()
        .into_iter()
        .map(|s| (s.step, s.tag, s.value))
        .collect();
    assert!(want.len() >= 15 * lines.len(), "{} scalars", want.len());
    assert_eq!(got, want);
}

/// A crash after an update wrote its log lines but before its checkpoint was renamed into
/// place (or in the middle of a line): the resume cuts both logs back to the checkpoint, so
/// the redone update's lines are not written twice and no record fuses with a partial one.
#[test]
fn a_resume_cuts_the_logs_back_to_its_checkpoint() {
    let device = Device::flex().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let mut trainer = Trainer::new(small_ppo_lstm(&device), envs(8), config(8 * 32 * 4))
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_run_dir(dir.path())
        .unwrap();
    trainer.train_until(2).unwrap();
    let latest = dir.path().join("latest.ckpt");
    let at_two = std::fs::read(&latest).unwrap();
    trainer.train_until(3).unwrap();
    drop(trainer);
    // The crash: update 3's lines are written, its checkpoint is not; a line is cut short.
    std::fs::write(&latest, at_two).unwrap();
    let metrics = dir.path().join("metrics.jsonl");
    let episodes = dir.path().join("episodes.jsonl");
    let (before, _) = gbac_ppo::read_json_lines::<gbac_ppo::EpisodeRecord>(&episodes).unwrap();
    assert!(
        before.iter().any(|e| e.global_step > 2 * 256),
        "episodes in update 3"
    );
    for path in [&metrics, &episodes] {
        let mut f = std::fs::OpenOptions::new().append(true).open(path).unwrap();
        std::io::Write::write_all(&mut f, b"{\"update\":3,\"glo").unwrap();
    }

    let mut resumed = Trainer::resume(dir.path(), small_ppo_lstm(&device), envs(8))
        .unwrap()
        .with_progress(ProgressMode::Silent);
    assert_eq!(resumed.updates_done(), 2);
    let (lines, bad) = gbac_ppo::read_json_lines::<gbac_ppo::Metrics>(&metrics).unwrap();
    assert_eq!(bad, 0);
    assert_eq!(lines.iter().map(|m| m.update).collect::<Vec<_>>(), [1, 2]);
    let (kept, bad) = gbac_ppo::read_json_lines::<gbac_ppo::EpisodeRecord>(&episodes).unwrap();
    assert_eq!(bad, 0);
    assert_eq!(
        kept,
        before
            .iter()
            .copied()
            .filter(|e| e.global_step <= 2 * 256)
            .collect::<Vec<_>>()
    );

    resumed.train().unwrap();
    let (lines, bad) = gbac_ppo::read_json_lines::<gbac_ppo::Metrics>(&metrics).unwrap();
    assert_eq!(bad, 0);
    assert_eq!(
        lines.iter().map(|m| m.update).collect::<Vec<_>>(),
        [1, 2, 3, 4]
    );
    // The event file, which held update 3 before the crash, holds it once.
    assert_events_match_metrics(dir.path());
    let (after, bad) = gbac_ppo::read_json_lines::<gbac_ppo::EpisodeRecord>(&episodes).unwrap();
    assert_eq!(bad, 0);
    assert!(
        after
            .windows(2)
            .all(|w| w[0].global_step <= w[1].global_step)
    );
}

/// `latest.ckpt` is written every N updates when asked, only at the end (and on a stop)
/// inside a long time interval, and `best.ckpt` follows a new best at most once per interval.
#[test]
fn checkpoints_follow_their_interval() {
    use gbac_ppo::CheckpointEvery;
    use std::sync::{Arc, Mutex};
    let device = Device::flex().autodiff();
    for (every, want) in [
        // What each update's probe (before its optimisation) sees in latest.ckpt.
        (
            CheckpointEvery::Updates(2),
            vec![None, None, Some(2), Some(2), Some(4)],
        ),
        (CheckpointEvery::Seconds(3600.0), vec![None; 5]),
        (
            CheckpointEvery::Updates(1),
            vec![None, Some(1), Some(2), Some(3), Some(4)],
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let latest = dir.path().join("latest.ckpt");
        let seen = Arc::new(Mutex::new(Vec::new()));
        let log = Arc::clone(&seen);
        let probe_path = latest.clone();
        let mut trainer = Trainer::new(small_ppo_lstm(&device), envs(8), config(8 * 32 * 5))
            .unwrap()
            .with_progress(ProgressMode::Silent)
            .with_checkpoint_every(every)
            .with_probe(move |_, _| {
                let update = gbac_ppo::Checkpoint::load_meta(&probe_path)
                    .ok()
                    .map(|m| m.update);
                log.lock().unwrap().push(update);
                vec![]
            })
            .with_run_dir(dir.path())
            .unwrap();
        assert_eq!(trainer.checkpoint_every(), every);
        trainer.train().unwrap();
        assert_eq!(*seen.lock().unwrap(), want, "{every}");
        // Always at the end.
        let meta = gbac_ppo::Checkpoint::load_meta(&latest).unwrap();
        assert_eq!(meta.update, 5, "{every}");
        // best.ckpt holds the best average seen, written at the latest at the end.
        let best = gbac_ppo::Checkpoint::load(&dir.path().join("best.ckpt")).unwrap();
        assert_eq!(best.meta.best_avg_return, meta.best_avg_return, "{every}");
        // What a test reads, the model and counters; a resume reads latest.ckpt.
        assert!(!best.model.is_empty());
        assert!(best.optim_main.is_empty() && best.env_state.is_empty());
    }
}

/// A batch whose games cannot be saved (as envpool's and Box2D CarRacing's), around `V`: it
/// forwards the wrappers' statistics, and records the statistics it was given on a resume.
struct Forgetful<V>(V, std::sync::Arc<std::sync::Mutex<Option<Vec<u8>>>>);

impl<V: VecEnv> Forgetful<V> {
    fn new(inner: V) -> Self {
        Self(inner, Default::default())
    }
}

impl<V: VecEnv> VecEnv for Forgetful<V> {
    fn num_envs(&self) -> usize {
        self.0.num_envs()
    }
    fn observation_spec(&self) -> FrameShape {
        self.0.observation_spec()
    }
    fn action_space(&self) -> &ActionSpace {
        self.0.action_space()
    }
    fn reset(&mut self, seed: u64) -> Result<&[u8], EnvError> {
        self.0.reset(seed)
    }
    fn step(&mut self, actions: &Actions) -> Result<VecStep<'_>, EnvError> {
        self.0.step(actions)
    }
    fn observations(&self) -> &[u8] {
        self.0.observations()
    }
    fn save_statistics(&self) -> Option<Vec<u8>> {
        self.0.save_statistics()
    }
    fn load_statistics(&mut self, statistics: &[u8]) -> Result<(), EnvError> {
        self.0.load_statistics(statistics)?;
        // What the batch holds now, read back from the envs themselves.
        *self.1.lock().unwrap() = self.0.save_statistics();
        Ok(())
    }
}

/// Envs that cannot save their state: the checkpoint holds none, and the resume restarts
/// them and says so (`resumed_exactly`); envs that can are restored.
#[test]
fn a_resume_says_whether_the_envs_were_restored() {
    let device = Device::flex().autodiff();
    for savable in [true, false] {
        let dir = tempfile::tempdir().unwrap();
        let make = || -> Box<dyn VecEnv> {
            if savable {
                Box::new(envs(8))
            } else {
                Box::new(Forgetful::new(envs(8)))
            }
        };
        let mut trainer = Trainer::new(small_ppo_lstm(&device), make(), config(8 * 32 * 2))
            .unwrap()
            .with_progress(ProgressMode::Silent)
            .with_run_dir(dir.path())
            .unwrap();
        assert_eq!(trainer.resumed_exactly(), None);
        trainer.train_until(1).unwrap();
        drop(trainer);
        let ckpt = gbac_ppo::Checkpoint::load(&dir.path().join("latest.ckpt")).unwrap();
        assert_eq!(ckpt.env_state.is_empty(), !savable);
        let resumed = Trainer::resume(dir.path(), small_ppo_lstm(&device), make()).unwrap();
        assert_eq!(resumed.resumed_exactly(), Some(savable));
    }
}

/// Games that cannot be saved restart on a resume, but their return normaliser goes on
/// with the statistics it had: the checkpoint keeps them apart from the games, and the
/// resumed envs hold exactly those.
#[test]
fn a_resume_that_restarts_the_games_keeps_the_return_normaliser() {
    use gbac_envs::wrappers::NormalizeReward;
    let make = || {
        let envs = (0..8)
            .map(|_| {
                NormalizeReward::new(
                    EpisodeStatistics::new(Catch::new(small_catch()).unwrap()),
                    0.99,
                )
                .unwrap()
            })
            .collect();
        Forgetful::new(ThreadedVecEnv::new(envs).unwrap())
    };
    let device = Device::flex().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let mut trainer = Trainer::new(small_ppo_lstm(&device), make(), config(8 * 32 * 2))
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_run_dir(dir.path())
        .unwrap();
    trainer.train_until(1).unwrap();
    drop(trainer);
    let ckpt = gbac_ppo::Checkpoint::load(&dir.path().join("latest.ckpt")).unwrap();
    assert!(ckpt.env_state.is_empty(), "the games were not saved");
    let saved = ckpt.meta.env_statistics.expect("the statistics were");
    // They are the trained envs' (256 steps seen), not a fresh batch's.
    assert_ne!(Some(&saved), make().save_statistics().as_ref());

    let envs = make();
    let given = std::sync::Arc::clone(&envs.1);
    let resumed = Trainer::resume(dir.path(), small_ppo_lstm(&device), envs).unwrap();
    assert_eq!(resumed.resumed_exactly(), Some(false));
    assert_eq!(given.lock().unwrap().as_ref(), Some(&saved));
}

/// The wrappers' statistics are kept once: where the games are saved their state holds
/// them (the checkpoint's own statistics part stays empty), and they equal what the same run
/// keeps apart where its games cannot be saved.
#[test]
fn a_saved_state_holds_the_wrappers_statistics_once() {
    use gbac_envs::wrappers::NormalizeReward;
    let batch = || {
        let envs = (0..8)
            .map(|_| {
                NormalizeReward::new(
                    EpisodeStatistics::new(Catch::new(small_catch()).unwrap()),
                    0.99,
                )
                .unwrap()
            })
            .collect();
        ThreadedVecEnv::new(envs).unwrap()
    };
    let device = Device::flex().autodiff();
    let checkpoint_of = |envs: Box<dyn VecEnv>| {
        let dir = tempfile::tempdir().unwrap();
        let mut trainer = Trainer::new(small_ppo_lstm(&device), envs, config(8 * 32 * 2))
            .unwrap()
            .with_progress(ProgressMode::Silent)
            .with_run_dir(dir.path())
            .unwrap();
        trainer.train_until(1).unwrap();
        drop(trainer);
        gbac_ppo::Checkpoint::load(&dir.path().join("latest.ckpt")).unwrap()
    };
    let saved = checkpoint_of(Box::new(batch()));
    assert!(!saved.env_state.is_empty());
    assert_eq!(saved.meta.env_statistics, None, "not twice");
    let apart = checkpoint_of(Box::new(Forgetful::new(batch())));
    assert!(apart.env_state.is_empty());
    let apart = apart
        .meta
        .env_statistics
        .expect("kept apart from the games");
    let mut restored = batch();
    restored.load_state(&saved.env_state).unwrap();
    assert_eq!(restored.save_statistics(), Some(apart.clone()));
    assert_ne!(batch().save_statistics(), Some(apart), "trained, not fresh");
}

/// A log whose last line a crash cut short gets no record glued onto it, resumed or not.
#[test]
fn a_partial_last_line_is_removed_before_appending() {
    let device = Device::flex().autodiff();
    let dir = tempfile::tempdir().unwrap();
    let metrics = dir.path().join("metrics.jsonl");
    std::fs::write(&metrics, "{\"update\":1,\"glo").unwrap();
    let mut trainer = Trainer::new(small_ppo_lstm(&device), envs(8), config(8 * 32))
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_run_dir(dir.path())
        .unwrap();
    trainer.train().unwrap();
    let (lines, bad) = gbac_ppo::read_json_lines::<gbac_ppo::Metrics>(&metrics).unwrap();
    assert_eq!((lines.len(), bad), (1, 0));
}

#[test]
fn mismatched_envs_are_refused() {
    let device = Device::flex().autodiff();
    let err = Trainer::new(small_ppo_lstm(&device), envs(4), config(10_000))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("8 envs, the VecEnv has 4"), "{err}");
    let mut bad = config(10_000);
    bad.num_minibatches = 3;
    let err = Trainer::new(small_ppo_lstm(&device), envs(8), bad)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("multiple of num_minibatches"), "{err}");
    // Frames of the same size but another shape (32x40 against the envs' 40x32).
    let transposed = tiny_ppo_lstm([32, 40], 3, &device);
    let err = Trainer::new(transposed, envs(8), config(10_000))
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("frames are 1x40x32, the model reads 1x32x40"),
        "{err}"
    );
}

#[test]
fn a_corrupt_checkpoint_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("latest.ckpt"), b"not a checkpoint").unwrap();
    let device = Device::flex().autodiff();
    let err = Trainer::resume(dir.path(), small_ppo_lstm(&device), envs(8))
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("not a gbac checkpoint"), "{err}");
}

/// Every float parameter of `model`, in visiting order.
fn params<M: Module>(model: &M) -> Vec<f32> {
    struct All(Vec<f32>);
    impl burn::module::ModuleVisitor for All {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            self.0
                .extend(param.val().into_data().try_into_vec::<f32>().unwrap());
        }
    }
    let mut all = All(Vec::new());
    model.visit(&mut all);
    all.0
}

fn straight_vs_resumed<A: gbac_networks::Agent + Clone>(make: impl Fn() -> A) {
    straight_vs_resumed_with(config(8 * 32 * 4), make);
}

fn straight_vs_resumed_with<A: gbac_networks::Agent + Clone>(
    cfg: TrainConfig,
    make: impl Fn() -> A,
) {
    let n = cfg.num_envs;
    let mut straight = Trainer::new(make(), envs(n), cfg.clone())
        .unwrap()
        .with_progress(ProgressMode::Silent);
    straight.train().unwrap();

    let dir = tempfile::tempdir().unwrap();
    let mut first = Trainer::new(make(), envs(n), cfg)
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_run_dir(dir.path())
        .unwrap();
    first.train_until(2).unwrap();
    drop(first);
    let meta = gbac_ppo::Checkpoint::load(&dir.path().join("latest.ckpt"))
        .unwrap()
        .meta;
    assert_eq!(meta.obs_norm.is_some(), meta.config.normalize_observations);
    if let Some(stats) = &meta.obs_norm {
        assert!(stats.count() > 100.0, "the statistics are saved");
    }
    let mut second = Trainer::resume(dir.path(), make(), envs(n))
        .unwrap()
        .with_progress(ProgressMode::Silent);
    second.train().unwrap();
    assert_eq!(second.updates_done(), 4);

    let (a, b) = (params(straight.model()), params(second.model()));
    assert_eq!(a.len(), b.len());
    let worst = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst <= 1e-6,
        "resumed parameters differ from the uninterrupted run's by up to {worst}"
    );
    assert_eq!(straight.avg_return_last_100(), second.avg_return_last_100());
}

/// 4 updates straight against 2, a checkpoint, a resume in a fresh trainer, 2 more.
#[test]
fn stop_and_resume_equals_an_uninterrupted_run() {
    let device = Device::flex().autodiff();
    straight_vs_resumed(|| small_ppo_lstm(&device));
    straight_vs_resumed(|| tiny_gbac().init(&device).unwrap());
}

/// CarRacing's shape of run: fewer envs than minibatches (each env's rollout cut into
/// sequences replayed from their own start states) and per-pixel observation
/// normalisation; it trains, and resumes exactly, normaliser statistics included.
#[test]
fn cut_sequences_and_normalised_observations_train_and_resume_exactly() {
    let device = Device::flex().autodiff();
    let cfg = TrainConfig {
        num_envs: 2,
        num_steps: 32,
        num_minibatches: 4,
        total_timesteps: 2 * 32 * 4,
        normalize_observations: true,
        ..config(0)
    };
    assert_eq!((cfg.chunks_per_env(), cfg.sequence_length()), (2, 16));
    let mut t = Trainer::new(small_ppo_lstm(&device), envs(2), cfg.clone())
        .unwrap()
        .with_progress(ProgressMode::Silent);
    t.train().unwrap();
    let m = t.last_metrics().unwrap();
    assert!(m.value_loss.is_finite() && m.action_approx_kl.is_finite());
    straight_vs_resumed_with(cfg, || small_ppo_lstm(&device));
}

/// A NaN reward in update 2: the run stops with an error naming update 2, and update 1's
/// checkpoint stays readable.
#[test]
fn a_nan_stops_the_run_and_keeps_the_last_good_checkpoint() {
    use gbac_envs::testing::ScriptedEnv;
    let device = Device::flex().autodiff();
    let mut rewards = vec![0.5f32; 40];
    rewards.push(f32::NAN);
    let spec = gbac_envs::FrameShape::new(1, 24, 24);
    let envs = (0..2)
        .map(|_| ScriptedEnv::new(spec, 10_000).with_rewards(rewards.clone()))
        .collect();
    let envs = ThreadedVecEnv::new(envs).unwrap();
    let model = tiny_ppo_lstm([24, 24], 4, &device);
    let config = TrainConfig {
        num_envs: 2,
        num_steps: 32,
        num_minibatches: 1,
        total_timesteps: 64 * 10,
        ..config(0)
    };
    let dir = tempfile::tempdir().unwrap();
    let mut trainer = Trainer::new(model, envs, config)
        .unwrap()
        .with_progress(ProgressMode::Silent)
        .with_checkpoint_every(gbac_ppo::CheckpointEvery::Updates(1))
        .with_run_dir(dir.path())
        .unwrap();
    let err = trainer.train().unwrap_err().to_string();
    assert!(
        err.contains("update 2") && err.contains("not finite"),
        "{err}"
    );
    let path = dir.path().join("latest.ckpt");
    let ckpt = gbac_ppo::Checkpoint::load(&path).unwrap();
    assert_eq!(ckpt.meta.update, 1);
    // The counters alone read the same, without the weights.
    assert_eq!(gbac_ppo::Checkpoint::load_meta(&path).unwrap(), ckpt.meta);
    // A checkpoint cut short is a clear error, not a short read.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
    let err = gbac_ppo::Checkpoint::load(&path).err().unwrap().to_string();
    assert!(err.contains("truncated"), "{err}");
}

/// One shared step: the model acts on the frames it is shown, the envs step, the envs whose
/// episode ended start the next, truncated envs hand over their final frame, finished
/// episodes are reported with their env.
#[test]
fn act_and_step_marks_starts_and_keeps_truncated_final_frames() {
    use gbac_envs::testing::ScriptedEnv;
    use gbac_envs::wrappers::{EpisodeStatistics, TimeLimit};
    use gbac_envs::{Env, VecEnv};
    use gbac_networks::{ActMode, Agent};
    use gbac_ppo::{Observer, act_and_step};
    use rand::SeedableRng;
    let device = Device::flex();
    let spec = gbac_envs::FrameShape::new(1, 24, 24);
    // Env 0 terminates after 2 steps; env 1 is truncated after 2 (its episodes run 10).
    let envs: Vec<Box<dyn Env>> = vec![
        Box::new(EpisodeStatistics::new(ScriptedEnv::new(spec, 2))),
        Box::new(EpisodeStatistics::new(
            TimeLimit::new(ScriptedEnv::new(spec, 10), 2).unwrap(),
        )),
    ];
    let mut envs = ThreadedVecEnv::new(envs).unwrap();
    envs.reset(0).unwrap();
    let model = tiny_ppo_lstm([24, 24], 4, &device);
    let mut rng = rand::rngs::Xoshiro256PlusPlus::seed_from_u64(0);
    let mut observer = Observer::raw();
    let mut starts = vec![true; 2];
    let mut state = model.initial_state(2);
    let mut seen = Vec::new();
    let mut step = gbac_ppo::EnvStep::default();
    for t in 0..2 {
        let first_frame = envs.observations()[0];
        let act = act_and_step(
            &model,
            &mut envs,
            &mut observer,
            false,
            &mut starts,
            &state,
            ActMode::Sample,
            &mut rng,
            |o| seen.push((o.starts.to_vec(), o.raw[0], o.act.actions.len())),
            &mut step,
        )
        .unwrap();
        assert_eq!(seen[t].1, first_frame, "the model saw the envs' frames");
        assert_eq!(step.rewards, vec![1.0, 1.0]);
        if t == 0 {
            assert_eq!(starts, vec![false, false]);
            assert!(step.truncated.is_empty() && step.episodes.is_empty());
        } else {
            assert_eq!(starts, vec![true, true], "both episodes ended");
            assert_eq!(
                step.truncated,
                vec![1],
                "env 1 was truncated, env 0 terminated"
            );
            assert_eq!(step.finals.len(), spec.len());
            assert_eq!(
                step.finals[0],
                ScriptedEnv::frame_at(1, 2, 0),
                "env 1's final frame, not the next episode's first"
            );
            let ended: Vec<usize> = step.episodes.iter().map(|(i, _)| *i).collect();
            assert_eq!(ended, vec![0, 1]);
            assert!(step.episodes.iter().all(|(_, e)| e.length == 2));
        }
        state = act.state;
    }
    assert_eq!(
        seen[0].0,
        vec![true, true],
        "the first frames start episodes"
    );
    assert_eq!(seen[1].0, vec![false, false]);
}

//! Parameter counts equal the paper's PyTorch code (two-bias LSTMs, spec §3/§4), and summaries
//! add up.

use burn::tensor::Device;
use gbac_networks::{ActionSpec, Agent, GbacConfig, PpoConfig, PpoLstmConfig, PpoRandomConfig};

fn check<A: Agent>(model: &A, want: usize) {
    let summary = model.summary();
    assert_eq!(model.num_params(), want, "{summary}");
    assert_eq!(summary.total(), want, "{summary}");
}

#[test]
fn gbac_atari_3x40() {
    check(
        &GbacConfig::atari(6).init(&Device::flex()).unwrap(),
        1_729_449,
    );
}

#[test]
fn gbac_car_racing_2x40() {
    check(
        &GbacConfig::car_racing().init(&Device::flex()).unwrap(),
        2_244_393,
    );
}

#[test]
fn ppo_lstm_full_frame_and_84() {
    let device = Device::flex();
    check(&PpoLstmConfig::atari(6).init(&device).unwrap(), 2_031_175);
    check(
        &PpoLstmConfig::new(
            gbac_networks::FrameShape::new(1, 84, 84),
            ActionSpec::Discrete(6),
        )
        .init(&device)
        .unwrap(),
        2_007_591,
    );
}

#[test]
fn ppo_and_ppo_random_by_hand() {
    let device = Device::flex();
    // PPO at 84x84 on 4 frames: Nature CNN (8,192+32, 32,768+64, 36,864+64), FC 3136->512, heads.
    let ppo = PpoConfig::new(
        gbac_networks::FrameShape::new(4, 84, 84),
        ActionSpec::Discrete(6),
    )
    .init(&device)
    .unwrap();
    let cnn = (32 * 4 * 64 + 32) + (64 * 32 * 16 + 64) + (64 * 64 * 9 + 64) + (3136 * 512 + 512);
    check(&ppo, cnn + 512 * 6 + 6 + 512 + 1);
    // PPO Random 3p x 40 as the paper's code has it: GBAC's glimpse CNN ending in an FC of
    // 512, an LSTM of 128, no location network.
    let random = PpoRandomConfig::atari(6).init(&device).unwrap();
    let glimpse = (32 * 3 * 36 + 32) + (64 * 32 * 16 + 64) + (1600 * 512 + 512);
    let lstm = 4 * 128 * (512 + 128) + 8 * 128;
    check(&random, glimpse + lstm + 128 * 6 + 6 + 128 + 1);
}

#[test]
fn the_summary_lists_layers_with_shapes() {
    let model = GbacConfig::atari(6).init(&Device::flex()).unwrap();
    let text = model.summary().to_string();
    for needle in [
        "glimpse.conv1",
        "[32, 12, 12]",
        "[64, 5, 5]",
        "location.lstm",
        "1,729,449",
    ] {
        assert!(text.contains(needle), "missing {needle} in\n{text}");
    }
    let location: usize = model.location_param_ids().len();
    assert_eq!(
        location,
        5 * 2,
        "the location FC, the locator's 2 linears and the LSTM's 2, weight and bias each; \
         not the what/where merge (spec §5)"
    );
    let learned = GbacConfig::atari(6)
        .with_learn_location_sigma(true)
        .init(&Device::flex())
        .unwrap();
    assert_eq!(
        learned.location_param_ids().len(),
        5 * 2 + 1,
        "plus the log-sigma"
    );
    assert_eq!(learned.summary().total(), 1_729_449 + 2);
}

//! Invariants of wrappers and native tasks for any configuration and any actions.

use gbac_envs::native::{Catch, CatchConfig};
use gbac_envs::testing::ScriptedEnv;
use gbac_envs::wrappers::{AreaResize, ClipReward, EpisodeStatistics, FrameStack, MaxAndSkip};
use gbac_envs::{Action, Env, FrameShape};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn area_resize_keeps_values_within_the_source_range(
        src_h in 1usize..60, src_w in 1usize..60, dst in (1usize..60, 1usize..60),
        seed in any::<u32>(),
    ) {
        let (dst_h, dst_w) = (dst.0.min(src_h), dst.1.min(src_w));
        let resize = AreaResize::new([src_h, src_w], [dst_h, dst_w]).unwrap();
        let mut state = seed;
        let src: Vec<u8> = (0..src_h * src_w).map(|_| {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 24) as u8
        }).collect();
        let mut out = vec![0u8; dst_h * dst_w];
        resize.apply(&src, &mut out);
        let (lo, hi) = (*src.iter().min().unwrap(), *src.iter().max().unwrap());
        prop_assert!(out.iter().all(|&v| lo <= v && v <= hi));
        // A constant frame stays constant.
        let flat = vec![src[0]; src.len()];
        resize.apply(&flat, &mut out);
        prop_assert!(out.iter().all(|&v| v == src[0]));
    }

    #[test]
    fn wrapped_observations_always_match_their_spec(
        k in 1usize..5, skip in 1u32..5, episode_len in 1u64..12,
        actions in prop::collection::vec(0usize..4, 1..60),
    ) {
        let env = ScriptedEnv::new(FrameShape::new(2, 3, 5), episode_len);
        let env = MaxAndSkip::new(EpisodeStatistics::new(env), skip).unwrap();
        let env = FrameStack::new(ClipReward::new(env), k).unwrap();
        let mut env = env;
        let spec = env.observation_spec();
        prop_assert_eq!(spec, FrameShape::new(2 * k, 3, 5));
        prop_assert_eq!(env.reset(Some(0)).unwrap().observation.len(), spec.len());
        for a in actions {
            let step = env.step(Action::Discrete(a)).unwrap();
            prop_assert_eq!(step.observation.len(), spec.len());
            prop_assert!([-1.0, 0.0, 1.0].contains(&step.reward));
            if step.done() {
                prop_assert!(step.info.episode.is_some());
                env.reset(None).unwrap();
            }
        }
    }

    #[test]
    fn catch_always_shows_one_ball_and_one_paddle_and_scores_plus_or_minus_one(
        seed in any::<u64>(),
        actions in prop::collection::vec(0usize..3, 1..400),
    ) {
        let config = CatchConfig::default();
        let mut env = Catch::new(config).unwrap();
        env.reset(Some(seed)).unwrap();
        for a in actions {
            let step = env.step(Action::Discrete(a)).unwrap();
            prop_assert!([-1.0, 0.0, 1.0].contains(&step.reward));
            let bright = step.observation.iter().filter(|&&p| p == 255).count();
            // Ball 4x4 and paddle 16x4, overlapping only when the ball lands on it.
            prop_assert!((64..=80).contains(&bright), "{}", bright);
            if step.done() {
                break;
            }
            prop_assert!(env.paddle_col() + config.paddle_width <= config.width);
        }
    }
}

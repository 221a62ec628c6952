//! Generalised advantage estimation (CleanRL's semantics, spec §5).

/// Advantages and returns over a rollout, time-major `[T, N]`.
///
/// `starts[t * N + i]` says observation `t` of env `i` starts a new episode (CleanRL's
/// `dones`), `next_start` the same for the observation after the rollout. A start cuts
/// both the bootstrap and the recursion. For a *truncated* episode, add `gamma * V(final
/// observation)` to the reward of its last step before calling this (the trainer does), so
/// that the return is bootstrapped while the recursion is still cut.
///
/// Returns `(advantages, returns)`, `returns = advantages + values`.
///
/// ```
/// // One env, two steps, no episode boundary: a hand computation.
/// let (adv, ret) = gbac_ppo::gae(&[1.0, 0.0], &[0.5, 0.2], &[false, false], &[0.1], &[false], 0.9, 0.8);
/// let d1 = 0.0 + 0.9 * 0.1 - 0.2;
/// let d0 = 1.0 + 0.9 * 0.2 - 0.5;
/// assert!((adv[1] - d1).abs() < 1e-6 && (adv[0] - (d0 + 0.9 * 0.8 * d1)).abs() < 1e-6);
/// assert!((ret[0] - (adv[0] + 0.5)).abs() < 1e-6);
/// ```
///
/// # Panics
/// If the slices' lengths do not agree.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    starts: &[bool],
    next_value: &[f32],
    next_start: &[bool],
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let n = next_value.len();
    assert!(
        n > 0 && rewards.len().is_multiple_of(n),
        "rewards must be [T, N] with N = next_value.len()"
    );
    assert_eq!(values.len(), rewards.len(), "values must match rewards");
    assert_eq!(starts.len(), rewards.len(), "starts must match rewards");
    assert_eq!(next_start.len(), n, "next_start must have N entries");
    let steps = rewards.len() / n;
    let mut advantages = vec![0.0f32; rewards.len()];
    for i in 0..n {
        let mut last = 0.0f64;
        for t in (0..steps).rev() {
            let (next_nonterminal, next_v) = if t + 1 == steps {
                (
                    f64::from(u8::from(!next_start[i])),
                    f64::from(next_value[i]),
                )
            } else {
                (
                    f64::from(u8::from(!starts[(t + 1) * n + i])),
                    f64::from(values[(t + 1) * n + i]),
                )
            };
            let k = t * n + i;
            let delta =
                f64::from(rewards[k]) + gamma * next_v * next_nonterminal - f64::from(values[k]);
            last = delta + gamma * lambda * next_nonterminal * last;
            advantages[k] = last as f32;
        }
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

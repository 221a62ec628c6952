//! GAE against the golden vectors (CleanRL's semantics) and the truncation rule.

use approx::assert_abs_diff_eq;
use gbac_ppo::gae;
use serde_json::Value;

fn flat_f32(v: &Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .flat_map(|row| {
            row.as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap() as f32)
        })
        .collect()
}

#[test]
fn every_golden_case() {
    // Compiled in: the test binary reads no path that moves with the checkout.
    let text = include_str!("fixtures/gae-golden.json");
    let json: Value = serde_json::from_str(text).unwrap();
    let cases = json["gae"].as_array().unwrap();
    assert_eq!(cases.len(), 12);
    for c in cases {
        let starts: Vec<bool> = flat_f32(&c["dones"]).iter().map(|&d| d > 0.5).collect();
        let next_value: Vec<f32> = c["next_value"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        let next_start: Vec<bool> = c["next_done"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() > 0.5)
            .collect();
        let (adv, ret) = gae(
            &flat_f32(&c["rewards"]),
            &flat_f32(&c["values"]),
            &starts,
            &next_value,
            &next_start,
            c["gamma"].as_f64().unwrap(),
            c["gae_lambda"].as_f64().unwrap(),
        );
        for (a, b) in adv.iter().zip(flat_f32(&c["advantages"])) {
            assert_abs_diff_eq!(*a, b, epsilon = 1e-5);
        }
        for (a, b) in ret.iter().zip(flat_f32(&c["returns"])) {
            assert_abs_diff_eq!(*a, b, epsilon = 1e-5);
        }
    }
}

#[test]
fn truncation_bootstraps_the_return_but_cuts_the_recursion() {
    // One env, 3 steps; step 1 ends an episode. V = [1, 2, 3], next V = 4, gamma 0.5, lambda 1.
    let (g, l) = (0.5, 1.0);
    let values = [1.0, 2.0, 3.0];
    let starts = [false, false, true];
    // Terminated: no bootstrap at step 1.
    let (adv_term, _) = gae(&[0.0, 1.0, 0.0], &values, &starts, &[4.0], &[false], g, l);
    assert_abs_diff_eq!(adv_term[1], 1.0 - 2.0, epsilon = 1e-6);
    // Truncated with V(final) = 10: reward + gamma * 10 at step 1, recursion still cut.
    let (adv_trunc, _) = gae(
        &[0.0, 1.0 + 0.5 * 10.0, 0.0],
        &values,
        &starts,
        &[4.0],
        &[false],
        g,
        l,
    );
    assert_abs_diff_eq!(adv_trunc[1], 1.0 + 5.0 - 2.0, epsilon = 1e-6);
    // Step 2 starts the next episode and only sees its own future.
    assert_abs_diff_eq!(adv_trunc[2], 0.0 + 0.5 * 4.0 - 3.0, epsilon = 1e-6);
    assert_abs_diff_eq!(adv_term[2], adv_trunc[2], epsilon = 1e-6);
    // Step 0 does reach into step 1 (same episode).
    assert_abs_diff_eq!(
        adv_trunc[0],
        (0.0 + 0.5 * 2.0 - 1.0) + 0.5 * adv_trunc[1],
        epsilon = 1e-6
    );
}

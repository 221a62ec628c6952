//! The truncated normal against the golden vectors (spec §8), in f64 on the host and in f32
//! on tensors.

use approx::assert_relative_eq;
use burn::tensor::{Device, Tensor};
use gbac_networks::distributions::{TruncatedNormal, TruncatedNormalTensor};
use serde_json::Value;

fn cases() -> Vec<Value> {
    // Compiled in: the test binary reads no path that moves with the checkout.
    let text = include_str!("fixtures/truncated-normal-golden.json");
    let json: Value = serde_json::from_str(text).unwrap();
    json["truncated_normal"].as_array().unwrap().clone()
}

fn f(case: &Value, key: &str) -> f64 {
    case[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} in {case}"))
}

#[test]
fn host_values_match_every_case() {
    let cases = cases();
    assert_eq!(cases.len(), 32);
    for c in &cases {
        let tn = TruncatedNormal::new(f(c, "mean_param"), f(c, "std"), f(c, "low"), f(c, "high"))
            .unwrap();
        let what = format!("{c}");
        assert_relative_eq!(
            tn.log_prob(f(c, "x")),
            f(c, "log_prob"),
            max_relative = 1e-9,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            tn.entropy(),
            f(c, "entropy"),
            max_relative = 1e-8,
            epsilon = 1e-10
        );
        assert_relative_eq!(
            tn.mean(),
            f(c, "mean"),
            max_relative = 1e-9,
            epsilon = 1e-12
        );
        assert_relative_eq!(
            tn.variance(),
            f(c, "variance"),
            max_relative = 1e-7,
            epsilon = 1e-12
        );
        let x = tn.icdf(f(c, "u"));
        assert!(
            (x - f(c, "icdf_u")).abs() <= 1e-9 * f(c, "icdf_u").abs().max(1.0),
            "icdf: {x} vs {} in {what}",
            f(c, "icdf_u")
        );
    }
}

#[test]
fn tensor_values_match_every_case_in_f32() {
    let device = Device::flex();
    let cases = cases();
    let col = |key: &str| cases.iter().map(|c| f(c, key) as f32).collect::<Vec<_>>();
    // One batch per sigma, as the location policy uses one sigma.
    let mut sigmas: Vec<f64> = cases.iter().map(|c| f(c, "std")).collect();
    sigmas.sort_by(f64::total_cmp);
    sigmas.dedup();
    let (mus, xs) = (col("mean_param"), col("x"));
    for sigma in sigmas {
        let idx: Vec<usize> = (0..cases.len())
            .filter(|&i| f(&cases[i], "std") == sigma)
            .collect();
        let pick = |v: &[f32]| idx.iter().map(|&i| v[i]).collect::<Vec<f32>>();
        let n = idx.len();
        let mu = Tensor::<1>::from_floats(pick(&mus).as_slice(), &device);
        let x = Tensor::<1>::from_floats(pick(&xs).as_slice(), &device);
        let dist = TruncatedNormalTensor::new(mu.clone(), sigma, -1.0, 1.0);
        let lp: Vec<f32> = dist.log_prob(x.clone()).into_data().try_into_vec().unwrap();
        let h: Vec<f32> = dist.entropy().into_data().try_into_vec().unwrap();
        // The learned-sigma form, given the same sigma as a log-sigma tensor, agrees.
        let log_sigma = Tensor::<1>::from_floats(vec![sigma.ln() as f32; n].as_slice(), &device);
        let learned = TruncatedNormalTensor::with_log_sigma(mu, log_sigma, -1.0, 1.0);
        let lp2: Vec<f32> = learned.log_prob(x).into_data().try_into_vec().unwrap();
        let h2: Vec<f32> = learned.entropy().into_data().try_into_vec().unwrap();
        for k in 0..n {
            assert_relative_eq!(lp2[k], lp[k], max_relative = 1e-5, epsilon = 1e-5);
            assert_relative_eq!(h2[k], h[k], max_relative = 1e-5, epsilon = 1e-5);
        }
        assert_eq!(lp.len(), n);
        for (k, &i) in idx.iter().enumerate() {
            let c = &cases[i];
            assert_relative_eq!(
                f64::from(lp[k]),
                f(c, "log_prob"),
                max_relative = 1e-5,
                epsilon = 1e-5
            );
            assert_relative_eq!(
                f64::from(h[k]),
                f(c, "entropy"),
                max_relative = 1e-5,
                epsilon = 1e-5
            );
        }
    }
}

#[test]
fn tensor_log_prob_has_the_gradient_of_the_closed_form() {
    // d/dmu log p(x) = (x - mu)/sigma^2 - d ln Z/dmu, with d ln Z/dmu = (phi(alpha) - phi(beta)) / (sigma Z).
    let device = Device::flex().autodiff();
    let (mu0, sigma, x0) = (0.9f64, 0.1f64, 0.85f64);
    let mu = Tensor::<1>::from_floats([mu0 as f32], &device).require_grad();
    let x = Tensor::<1>::from_floats([x0 as f32], &device);
    let lp = TruncatedNormalTensor::new(mu.clone(), sigma, -1.0, 1.0)
        .log_prob(x)
        .sum();
    let grads = lp.backward();
    let g: f32 = mu.grad(&grads).unwrap().into_scalar();
    let phi = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
    let (alpha, beta) = ((-1.0 - mu0) / sigma, (1.0 - mu0) / sigma);
    let tn = TruncatedNormal::new(mu0, sigma, -1.0, 1.0).unwrap();
    let z = tn.log_normaliser().exp();
    let want = (x0 - mu0) / (sigma * sigma) - (phi(alpha) - phi(beta)) / (sigma * z);
    assert_relative_eq!(f64::from(g), want, max_relative = 1e-4);
}

#[test]
fn learned_log_sigma_gets_the_gradient_of_the_closed_form() {
    // d/d ln(sigma) of log p(x) = z^2 - 1 - d ln Z / d ln(sigma), with
    // d ln Z / d ln(sigma) = (alpha phi(alpha) - beta phi(beta)) / Z, checked against a
    // central finite difference of the host (f64) log-density.
    let device = Device::flex().autodiff();
    for (mu0, sigma0, x0) in [
        (0.0f64, 0.3f64, 0.2f64),
        (0.8, 0.5, -0.3),
        (-0.95, 0.1, -0.9),
    ] {
        let mu = Tensor::<1>::from_floats([mu0 as f32], &device);
        let log_sigma = Tensor::<1>::from_floats([sigma0.ln() as f32], &device).require_grad();
        let x = Tensor::<1>::from_floats([x0 as f32], &device);
        let lp = TruncatedNormalTensor::with_log_sigma(mu, log_sigma.clone(), -1.0, 1.0)
            .log_prob(x)
            .sum();
        let grads = lp.backward();
        let g: f32 = log_sigma.grad(&grads).unwrap().into_scalar();
        let h = 1e-5;
        let at = |ls: f64| {
            TruncatedNormal::new(mu0, ls.exp(), -1.0, 1.0)
                .unwrap()
                .log_prob(x0)
        };
        let want = (at(sigma0.ln() + h) - at(sigma0.ln() - h)) / (2.0 * h);
        assert_relative_eq!(f64::from(g), want, max_relative = 1e-3, epsilon = 1e-4);
    }
}

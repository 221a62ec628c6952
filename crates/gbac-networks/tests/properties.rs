//! Invariants of the truncated normal: samples inside the bounds, a density that integrates
//! to 1, finite values near the bounds.

use gbac_networks::distributions::TruncatedNormal;
use proptest::prelude::*;

proptest! {
    #[test]
    fn samples_stay_inside_and_densities_are_finite(mu in -1.0f64..=1.0, sigma in 0.005f64..2.0, u in 0.0f64..=1.0) {
        let tn = TruncatedNormal::new(mu, sigma, -1.0, 1.0).unwrap();
        let x = tn.icdf(u);
        prop_assert!((-1.0..=1.0).contains(&x));
        prop_assert!(tn.log_prob(x).is_finite());
        prop_assert!(tn.entropy().is_finite());
        prop_assert!((-1.0..=1.0).contains(&tn.mean()));
        prop_assert!(tn.variance() >= 0.0 && tn.variance() <= sigma * sigma * (1.0 + 1e-9));
    }

    #[test]
    fn the_density_integrates_to_one(mu in -1.0f64..=1.0, sigma in 0.05f64..1.0) {
        let tn = TruncatedNormal::new(mu, sigma, -1.0, 1.0).unwrap();
        let n = 20_000;
        let h = 2.0 / n as f64;
        // Simpson's rule on [-1, 1].
        let mut total = 0.0;
        for i in 0..=n {
            let w = if i == 0 || i == n { 1.0 } else if i % 2 == 1 { 4.0 } else { 2.0 };
            total += w * tn.log_prob(-1.0 + i as f64 * h).exp();
        }
        prop_assert!((total * h / 3.0 - 1.0).abs() < 1e-6, "{}", total * h / 3.0);
    }

    #[test]
    fn icdf_is_monotone(mu in -1.0f64..=1.0, sigma in 0.01f64..1.0, a in 0.0f64..=1.0, b in 0.0f64..=1.0) {
        let tn = TruncatedNormal::new(mu, sigma, -1.0, 1.0).unwrap();
        let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
        prop_assert!(tn.icdf(lo) <= tn.icdf(hi));
    }
}

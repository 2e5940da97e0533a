//! Instance noise: `N(0, σ²)` added to the normalised states of a reward learner's batch, a
//! regulariser of discriminators (ConTraIRL's `encoder.state_noise`, C-AIRL's
//! `c_airl.state_noise`, SFM's `sfm.state_noise`, TraIRL's critic's `trairl.state_noise`); not
//! in the paper.

use rand::Rng;

/// Adds `N(0, sigma²)` to every value of `states` (no draws at `sigma = 0`, so runs without
/// noise keep their RNG stream).
pub fn add_instance_noise(states: &mut [f32], sigma: f32, rng: &mut impl Rng) {
    if sigma == 0.0 {
        return;
    }
    let normal = rand_distr::Normal::new(0.0f32, sigma).expect("sigma is validated finite");
    for x in states {
        *x += rand_distr::Distribution::sample(&normal, rng);
    }
}

/// The noise in a report row's reading: `, state noise σ`, or nothing at `sigma = 0`.
pub fn noise_reading(sigma: f32) -> String {
    if sigma > 0.0 {
        format!(", state noise {sigma}")
    } else {
        String::new()
    }
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    #[test]
    fn zero_sigma_draws_nothing_and_a_positive_one_has_its_spread() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut x = vec![1.0f32; 4000];
        add_instance_noise(&mut x, 0.0, &mut rng);
        assert!(x.iter().all(|&v| v == 1.0));
        assert_eq!(rng, ChaCha8Rng::seed_from_u64(1));
        add_instance_noise(&mut x, 0.3, &mut rng);
        let mean = x.iter().sum::<f32>() / 4000.0;
        let sd = (x.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 4000.0).sqrt();
        assert!(
            (mean - 1.0).abs() < 0.02 && (sd - 0.3).abs() < 0.02,
            "{mean} {sd}"
        );
    }
}

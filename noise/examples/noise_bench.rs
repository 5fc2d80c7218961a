//! Nanoseconds per noise value: anf's counter-based Box–Muller against
//! rand_distr's ziggurat on Xoshiro256++, interleaved so machine load hits
//! both alike. Run: `cargo run --release -p noise --example noise_bench`.

use noise::{NoiseFraction, NoiseKey, NoiseSource, NoiseSpec};
use rand::SeedableRng;
use rand::rngs::Xoshiro256PlusPlus;
use rand_distr::{Distribution, StandardNormal};
use std::time::Instant;

fn main() {
    let spec = NoiseSpec { noise_fraction: NoiseFraction::new(0.99).unwrap(), ..NoiseSpec::default() };
    let mut source = NoiseSource::new(&spec, 376, 1).unwrap();
    let original = vec![0.5f32; 376];
    let mut out = vec![0.0f32; source.noisy_dim()];
    let values = (source.noisy_dim() - 376) as f64;
    let (mut ours, mut ziggurat) = (f64::INFINITY, f64::INFINITY);
    for round in 0..5u64 {
        let start = Instant::now();
        for i in 0..200 {
            source.noisy_observation(
                &original,
                NoiseKey { stream: 3, obs_index: round * 1000 + i, permutation: 0 },
                &mut out,
            );
        }
        ours = ours.min(start.elapsed().as_secs_f64() * 1e9 / (200.0 * values));
        let start = Instant::now();
        for i in 0..200 {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(round * 1000 + i);
            for v in out.iter_mut() {
                *v = StandardNormal.sample(&mut rng);
            }
        }
        ziggurat = ziggurat.min(start.elapsed().as_secs_f64() * 1e9 / (200.0 * out.len() as f64));
    }
    let mut raw = f64::INFINITY;
    for round in 0..5u64 {
        let start = Instant::now();
        for i in 0..200 {
            noise::fill_standard_normal(round * 1000 + i, &mut out);
        }
        raw = raw.min(start.elapsed().as_secs_f64() * 1e9 / (200.0 * out.len() as f64));
    }
    println!("ns per noise value (best of 5 rounds of 200 Humanoid n_f 0.99 observations):");
    println!("  anf Box-Muller alone:         {raw:.3}");
    println!("  anf counter-based Box-Muller: {ours:.3}");
    println!("  rand_distr ziggurat:          {ziggurat:.3}");
}

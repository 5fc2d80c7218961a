//! Counter-based standard normal values, written so the compiler vectorises
//! them: pair `p` of a stream comes from SplitMix64 of `seed + p·γ`
//! through the Box–Muller transform, with polynomial `ln` and `sin`/`cos`
//! accurate to a few f32 ulps.
//!
//! Hand-written because the noise is generated for every observation an
//! actor emits and again for every replayed one (up to 7.5 M values per
//! minibatch at Humanoid n_f 0.99): the ziggurat of `rand_distr` costs about
//! 2.5 ns per value here, branching and table lookups included; this runs
//! branch-free on SIMD lanes. Values beyond 5.9 sigma cannot occur (24-bit
//! uniforms), a probability of 4e-9 per value.

const GOLDEN_GAMMA: u64 = 0x9e37_79b9_7f4a_7c15;

/// SplitMix64's output function.
#[inline(always)]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// `ln(x)` for `x` in `(0, 1]`: exponent times ln 2 plus the atanh series of
/// the mantissa folded into `[0.707, 1.414)`.
#[inline(always)]
fn ln_unit(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut exponent = ((bits >> 23) & 0xff) as i32 - 127;
    let mut mantissa = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let fold = mantissa > std::f32::consts::SQRT_2;
    mantissa = if fold { mantissa * 0.5 } else { mantissa };
    exponent += i32::from(fold);
    let s = (mantissa - 1.0) / (mantissa + 1.0);
    let s2 = s * s;
    let series = s * (2.0 + s2 * (2.0 / 3.0 + s2 * (2.0 / 5.0 + s2 * (2.0 / 7.0 + s2 * (2.0 / 9.0)))));
    exponent as f32 * std::f32::consts::LN_2 + series
}

/// `(sin 2πt, cos 2πt)` for `t` in `[0, 1)`: reduced to an eighth of a turn,
/// Taylor polynomials there, then rotated by the quadrant with selects.
#[inline(always)]
fn sincos_turns(t: f32) -> (f32, f32) {
    let quarter = (t * 4.0 + 0.5).floor();
    let phi = (t - quarter * 0.25) * std::f32::consts::TAU;
    let p2 = phi * phi;
    let sin = phi * (1.0 + p2 * (-1.0 / 6.0 + p2 * (1.0 / 120.0 + p2 * (-1.0 / 5040.0 + p2 * (1.0 / 362_880.0)))));
    let cos =
        1.0 + p2 * (-0.5 + p2 * (1.0 / 24.0 + p2 * (-1.0 / 720.0 + p2 * (1.0 / 40_320.0 + p2 * (-1.0 / 3_628_800.0)))));
    // Quadrant q: (sin, cos) of phi + q·π/2 is (s, c), (c, -s), (-s, -c), (-c, s).
    // q in 0..=4 read from the mantissa after adding 2^23: an `as i32`
    // would be a saturating conversion that keeps LLVM from vectorising.
    let q = (quarter + 8_388_608.0).to_bits() & 7;
    let swap = q & 1 != 0;
    let (s, c) = if swap { (cos, sin) } else { (sin, cos) };
    let s = if q & 2 != 0 { -s } else { s };
    let c = if (q + 1) & 2 != 0 { -c } else { c };
    (s, c)
}

/// Box–Muller pairs `first..first + BLOCK` of stream `seed`: cosines into
/// the first half of `z`, sines into the second.
#[inline(always)]
fn pairs(seed: u64, first: u64, z: &mut [f32; 2 * BLOCK]) {
    let scale = 1.0 / (1u32 << 24) as f32;
    let (a, b) = z.split_at_mut(BLOCK);
    for k in 0..BLOCK {
        let h = mix64(seed.wrapping_add((first + k as u64).wrapping_mul(GOLDEN_GAMMA)));
        let u1 = ((h >> 40) as u32 as f32 + 0.5) * scale;
        let u2 = (((h >> 16) & 0x00ff_ffff) as u32 as f32) * scale;
        let r = (-2.0 * ln_unit(u1)).sqrt();
        let (s, c) = sincos_turns(u2);
        a[k] = r * c;
        b[k] = r * s;
    }
}

/// Pairs per block: wide enough for the widest SIMD registers.
const BLOCK: usize = 16;

/// Fills `out` with `mean + std * z`, z standard normal. Block `k` of 32
/// values holds the cosines of pairs `16k..16k + 16`, then their sines.
pub fn fill_gaussian(seed: u64, mean: f32, std: f32, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if avx512::available() {
        // SAFETY: the CPU has AVX-512 F and DQ, checked just above.
        return unsafe { avx512::fill_gaussian(seed, mean, std, out) };
    }
    fill_with(pairs, seed, mean, std, out);
}

/// [`fill_gaussian`] with `pairs` making each block's standard normal values.
#[inline(always)]
fn fill_with(mut pairs: impl FnMut(u64, u64, &mut [f32; 2 * BLOCK]), seed: u64, mean: f32, std: f32, out: &mut [f32]) {
    let mut z = [0.0f32; 2 * BLOCK];
    for (block, chunk) in out.chunks_mut(2 * BLOCK).enumerate() {
        pairs(seed, (block * BLOCK) as u64, &mut z);
        for (value, z) in chunk.iter_mut().zip(&z) {
            *value = mean + std * z;
        }
    }
}

/// [`pairs`] on all 16 lanes of AVX-512 registers. The compiler vectorises the scalar code
/// only 8 lanes wide on CPUs it tunes for 256-bit vectors (Skylake-SP among them), which
/// halves its speed; written out by hand, every lane does exactly the scalar code's IEEE
/// operations in the same order (no fused multiply-adds), so the values are the same bits.
#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{BLOCK, GOLDEN_GAMMA};
    use std::arch::x86_64::*;

    pub(super) fn available() -> bool {
        std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq")
    }

    /// [`super::fill_gaussian`] with these pairs.
    #[target_feature(enable = "avx512f,avx512dq")]
    pub(super) fn fill_gaussian(seed: u64, mean: f32, std: f32, out: &mut [f32]) {
        super::fill_with(|seed, first, z| pairs(seed, first, z), seed, mean, std, out);
    }

    #[target_feature(enable = "avx512f,avx512dq")]
    fn mix64(z: __m512i) -> __m512i {
        let z = _mm512_xor_si512(z, _mm512_srli_epi64::<30>(z));
        let z = _mm512_mullo_epi64(z, _mm512_set1_epi64(0xbf58_476d_1ce4_e5b9_u64 as i64));
        let z = _mm512_xor_si512(z, _mm512_srli_epi64::<27>(z));
        let z = _mm512_mullo_epi64(z, _mm512_set1_epi64(0x94d0_49bb_1331_11eb_u64 as i64));
        _mm512_xor_si512(z, _mm512_srli_epi64::<31>(z))
    }

    /// The low 32 bits of each 64-bit lane of `lo` (lanes 0..8) and `hi` (lanes 8..16).
    #[target_feature(enable = "avx512f")]
    fn narrow(lo: __m512i, hi: __m512i) -> __m512i {
        _mm512_inserti64x4::<1>(_mm512_castsi256_si512(_mm512_cvtepi64_epi32(lo)), _mm512_cvtepi64_epi32(hi))
    }

    #[target_feature(enable = "avx512f")]
    fn ln_unit(x: __m512) -> __m512 {
        let bits = _mm512_castps_si512(x);
        let exponent = _mm512_sub_epi32(
            _mm512_and_si512(_mm512_srli_epi32::<23>(bits), _mm512_set1_epi32(0xff)),
            _mm512_set1_epi32(127),
        );
        let mantissa = _mm512_castsi512_ps(_mm512_or_si512(
            _mm512_and_si512(bits, _mm512_set1_epi32(0x007f_ffff)),
            _mm512_set1_epi32(0x3f80_0000),
        ));
        let fold = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(mantissa, _mm512_set1_ps(std::f32::consts::SQRT_2));
        let mantissa = _mm512_mask_mul_ps(mantissa, fold, mantissa, _mm512_set1_ps(0.5));
        let exponent = _mm512_mask_add_epi32(exponent, fold, exponent, _mm512_set1_epi32(1));
        let one = _mm512_set1_ps(1.0);
        let s = _mm512_div_ps(_mm512_sub_ps(mantissa, one), _mm512_add_ps(mantissa, one));
        let s2 = _mm512_mul_ps(s, s);
        let term = |c: f32, rest: __m512| _mm512_add_ps(_mm512_set1_ps(c), _mm512_mul_ps(s2, rest));
        let series = term(2.0 / 7.0, _mm512_set1_ps(2.0 / 9.0));
        let series = term(2.0, term(2.0 / 3.0, term(2.0 / 5.0, series)));
        let series = _mm512_mul_ps(s, series);
        _mm512_add_ps(_mm512_mul_ps(_mm512_cvtepi32_ps(exponent), _mm512_set1_ps(std::f32::consts::LN_2)), series)
    }

    /// `(sin 2πt, cos 2πt)`, as [`super::sincos_turns`].
    #[target_feature(enable = "avx512f,avx512dq")]
    fn sincos_turns(t: __m512) -> (__m512, __m512) {
        let quarter = _mm512_roundscale_ps::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(_mm512_add_ps(
            _mm512_mul_ps(t, _mm512_set1_ps(4.0)),
            _mm512_set1_ps(0.5),
        ));
        let phi = _mm512_mul_ps(
            _mm512_sub_ps(t, _mm512_mul_ps(quarter, _mm512_set1_ps(0.25))),
            _mm512_set1_ps(std::f32::consts::TAU),
        );
        let p2 = _mm512_mul_ps(phi, phi);
        let term = |c: f32, rest: __m512| _mm512_add_ps(_mm512_set1_ps(c), _mm512_mul_ps(p2, rest));
        let sin = term(1.0, term(-1.0 / 6.0, term(1.0 / 120.0, term(-1.0 / 5040.0, _mm512_set1_ps(1.0 / 362_880.0)))));
        let sin = _mm512_mul_ps(phi, sin);
        let cos = term(1.0 / 40_320.0, _mm512_set1_ps(-1.0 / 3_628_800.0));
        let cos = term(1.0, term(-0.5, term(1.0 / 24.0, term(-1.0 / 720.0, cos))));
        let q = _mm512_and_si512(
            _mm512_castps_si512(_mm512_add_ps(quarter, _mm512_set1_ps(8_388_608.0))),
            _mm512_set1_epi32(7),
        );
        let bit = |v: __m512i, b: i32| _mm512_test_epi32_mask(v, _mm512_set1_epi32(b));
        let swap = bit(q, 1);
        let (s, c) = (_mm512_mask_blend_ps(swap, sin, cos), _mm512_mask_blend_ps(swap, cos, sin));
        let negate = |v: __m512, m: __mmask16| _mm512_mask_xor_ps(v, m, v, _mm512_set1_ps(-0.0));
        let s = negate(s, bit(q, 2));
        let c = negate(c, bit(_mm512_add_epi32(q, _mm512_set1_epi32(1)), 2));
        (s, c)
    }

    #[target_feature(enable = "avx512f,avx512dq")]
    pub(super) fn pairs(seed: u64, first: u64, z: &mut [f32; 2 * BLOCK]) {
        let hash = |lanes: __m512i| {
            let counters = _mm512_add_epi64(_mm512_set1_epi64(first as i64), lanes);
            mix64(_mm512_add_epi64(
                _mm512_set1_epi64(seed as i64),
                _mm512_mullo_epi64(counters, _mm512_set1_epi64(GOLDEN_GAMMA as i64)),
            ))
        };
        let lo = hash(_mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0));
        let hi = hash(_mm512_set_epi64(15, 14, 13, 12, 11, 10, 9, 8));
        let scale = _mm512_set1_ps(1.0 / (1u32 << 24) as f32);
        let top = narrow(_mm512_srli_epi64::<40>(lo), _mm512_srli_epi64::<40>(hi));
        let u1 = _mm512_mul_ps(_mm512_add_ps(_mm512_cvtepi32_ps(top), _mm512_set1_ps(0.5)), scale);
        let middle = _mm512_and_si512(
            narrow(_mm512_srli_epi64::<16>(lo), _mm512_srli_epi64::<16>(hi)),
            _mm512_set1_epi32(0x00ff_ffff),
        );
        let u2 = _mm512_mul_ps(_mm512_cvtepi32_ps(middle), scale);
        let r = _mm512_sqrt_ps(_mm512_mul_ps(_mm512_set1_ps(-2.0), ln_unit(u1)));
        let (s, c) = sincos_turns(u2);
        let (cosines, sines) = z.split_at_mut(BLOCK);
        // SAFETY: each half of `z` holds BLOCK = 16 f32, one unaligned 512-bit store.
        unsafe {
            _mm512_storeu_ps(cosines.as_mut_ptr(), _mm512_mul_ps(r, c));
            _mm512_storeu_ps(sines.as_mut_ptr(), _mm512_mul_ps(r, s));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ln_and_sincos_are_accurate() {
        for i in 1..=100_000u32 {
            let x = i as f32 / 100_000.0;
            let err = (ln_unit(x) as f64 - (x as f64).ln()).abs();
            assert!(err < 2e-6 * (x as f64).ln().abs().max(1.0), "ln({x}): {err}");
            let t = (i - 1) as f32 / 100_000.0;
            let (s, c) = sincos_turns(t);
            let angle = std::f64::consts::TAU * t as f64;
            assert!((s as f64 - angle.sin()).abs() < 1e-6 && (c as f64 - angle.cos()).abs() < 1e-6, "sincos({t})");
        }
        assert!(ln_unit(0.5 / (1u32 << 24) as f32).is_finite());
    }

    /// The AVX-512 blocks equal the scalar ones bit for bit, at the start of streams, at
    /// random counters and where the counter wraps around.
    #[test]
    fn the_avx512_pairs_are_the_scalar_ones_bit_for_bit() {
        #[cfg(target_arch = "x86_64")]
        {
            if !avx512::available() {
                println!("no AVX-512 F and DQ on this CPU: only the scalar path runs here");
                return;
            }
            let seed: u64 = rand::random();
            println!("seed {seed}");
            let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(seed);
            let mut starts: Vec<u64> = (0..64).map(|k| k * BLOCK as u64).collect();
            starts.extend((0..2000).map(|_| rand::Rng::next_u64(&mut rng)));
            starts.push(u64::MAX - 7);
            for (i, first) in starts.into_iter().enumerate() {
                let stream = if i % 2 == 0 { rand::Rng::next_u64(&mut rng) } else { i as u64 };
                let (mut scalar, mut wide) = ([0.0f32; 2 * BLOCK], [0.0f32; 2 * BLOCK]);
                pairs(stream, first, &mut scalar);
                // SAFETY: the CPU has AVX-512 F and DQ, checked above.
                unsafe { avx512::pairs(stream, first, &mut wide) };
                assert_eq!(scalar.map(f32::to_bits), wide.map(f32::to_bits), "stream {stream}, pairs from {first}");
            }
            let mut scalar = vec![0.0f32; 1001];
            let mut wide = scalar.clone();
            fill_with(pairs, 99, 0.5, 2.0, &mut scalar);
            fill_gaussian(99, 0.5, 2.0, &mut wide);
            assert_eq!(scalar, wide, "a whole stream, the last block partial");
        }
    }

    #[test]
    fn values_follow_the_standard_normal() {
        let mut values = vec![0.0f32; 1_000_001];
        fill_gaussian(12345, 0.0, 1.0, &mut values);
        let n = values.len() as f64;
        let mean = values.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = values.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / n;
        let kurtosis = values.iter().map(|&v| (v as f64 - mean).powi(4)).sum::<f64>() / n / (var * var);
        assert!(mean.abs() < 0.005 && (var - 1.0).abs() < 0.005, "mean {mean} var {var}");
        assert!((kurtosis - 3.0).abs() < 0.05, "kurtosis {kurtosis}");
        // The normal CDF at a few points (standard errors below 5e-4).
        for (x, cdf) in [(-1.96f32, 0.025), (-1.0, 0.158_655), (0.0, 0.5), (0.5, 0.691_462), (2.5, 0.993_790)] {
            let below = values.iter().filter(|&&v| v < x).count() as f64 / n;
            assert!((below - cdf).abs() < 0.002, "P(z < {x}) = {below}, expected {cdf}");
        }
        assert!(values.iter().all(|v| v.abs() < 6.0));
    }

    #[test]
    fn streams_are_counter_based() {
        let (mut a, mut b) = (vec![0.0f32; 101], vec![0.0f32; 60]);
        fill_gaussian(7, 0.0, 1.0, &mut a);
        fill_gaussian(7, 0.0, 1.0, &mut b);
        assert_eq!(&a[..60], &b[..], "a prefix of a stream is the shorter stream");
        let mut c = vec![0.0f32; 101];
        fill_gaussian(8, 0.0, 1.0, &mut c);
        assert!(a.iter().zip(&c).all(|(x, y)| x != y), "another seed gives other values");
        let mut d = vec![0.0f32; 101];
        fill_gaussian(7, 4.0, 2.0, &mut d);
        assert!(a.iter().zip(&d).all(|(x, y)| (4.0 + 2.0 * x - y).abs() < 1e-5));
    }
}

//! numpy's float64 summation, so rewards are bit-identical to Gym's.

/// `np.sum(np.square(values))` in numpy's summation order.
pub(crate) fn numpy_sum_squares(values: &[f64]) -> f64 {
    let mut squares = [0.0f64; 64];
    if values.len() <= squares.len() {
        for (s, v) in squares.iter_mut().zip(values) {
            *s = v * v;
        }
        numpy_sum(&squares[..values.len()])
    } else {
        numpy_sum(&values.iter().map(|v| v * v).collect::<Vec<_>>())
    }
}

/// numpy's `add.reduce` of a contiguous float64 array: pairwise summation,
/// with eight interleaved partial sums per block of up to 128 values.
/// Matching it keeps rewards bit-identical to Gym's.
pub(crate) fn numpy_sum(values: &[f64]) -> f64 {
    pairwise_sum(values)
}

fn pairwise_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        return a.iter().fold(0.0, |acc, v| acc + v);
    }
    if n <= 128 {
        let mut r = [0.0f64; 8];
        r.copy_from_slice(&a[..8]);
        let blocks = n - n % 8;
        for chunk in a[8..blocks].chunks_exact(8) {
            for (acc, v) in r.iter_mut().zip(chunk) {
                *acc += v;
            }
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for v in &a[blocks..] {
            res += v;
        }
        return res;
    }
    let half = (n / 2) - (n / 2) % 8;
    pairwise_sum(&a[..half]) + pairwise_sum(&a[half..])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_summation_order() {
        // From 8 values on, numpy keeps eight partial sums, then adds the rest.
        let a = [1e16, 1.0, -1e16, 1.0, 0.0, 0.0, 0.0, 0.0, 3.0];
        let expected = (((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))) + a[8];
        assert_eq!(numpy_sum(&a), expected);
        assert_ne!(numpy_sum(&a), a.iter().fold(0.0, |s, v| s + v), "the order matters for this input");
        assert_eq!(numpy_sum(&[]), 0.0);
        assert_eq!(numpy_sum(&[2.0, 3.0]), 5.0);
        let long: Vec<f64> = (0..300).map(f64::from).collect();
        assert_eq!(numpy_sum(&long), 44850.0);
    }
}

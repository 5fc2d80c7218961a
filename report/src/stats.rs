//! Means over seeds with Student-t 95% confidence intervals.

use statrs::distribution::{ContinuousCDF, StudentsT};

/// Mean of a sample and the half-width of its 95% confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeanCi {
    /// Samples (seeds).
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// `t(0.975, n-1) * s / sqrt(n)` with `s` the sample standard deviation;
    /// `None` for a single sample (no spread to estimate).
    pub half_width: Option<f64>,
}

impl MeanCi {
    /// The interval's ends (the mean twice for a single sample).
    pub fn bounds(&self) -> (f64, f64) {
        let h = self.half_width.unwrap_or(0.0);
        (self.mean - h, self.mean + h)
    }
}

/// Mean and 95% CI of `values`; `None` when empty. Seeds are treated as independent
/// draws, the interval as the t interval of their mean (what seed-averaged RL curves
/// usually show; with 2-5 seeds it is wide, as it should be).
pub fn mean_ci(values: &[f64]) -> Option<MeanCi> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some(MeanCi { n, mean, half_width: None });
    }
    let variance = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = StudentsT::new(0.0, 1.0, (n - 1) as f64).expect("n >= 2 gives a valid t distribution").inverse_cdf(0.975);
    Some(MeanCi { n, mean, half_width: Some(t * (variance / n as f64).sqrt()) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Worked by hand: values 1, 2, 3, 6: mean 3, s^2 = (4+1+0+9)/3 = 14/3, s/sqrt(4) = 1.0801;
    /// t(0.975, 3) = 3.18245 (tables), so 3.4374.
    #[test]
    fn the_interval_is_the_t_interval_of_the_mean() {
        let ci = mean_ci(&[1.0, 2.0, 3.0, 6.0]).unwrap();
        assert_eq!(ci.n, 4);
        assert!((ci.mean - 3.0).abs() < 1e-12);
        assert!((ci.half_width.unwrap() - 3.18245 * (14.0f64 / 3.0).sqrt() / 2.0).abs() < 1e-4, "{ci:?}");
        // two seeds: t(0.975, 1) = 12.7062
        let two = mean_ci(&[10.0, 20.0]).unwrap();
        assert!((two.half_width.unwrap() - 12.7062 * 5.0).abs() < 1e-3, "{two:?}");
        assert_eq!(mean_ci(&[5.0]).unwrap().half_width, None);
        assert_eq!(mean_ci(&[]), None);
    }
}

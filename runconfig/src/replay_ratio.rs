//! The replay ratio R: gradient updates per training env step (the paper's "train every k env
//! steps" is R = 1/k; the paper uses R = 1). Kept exact as a fraction p/q in lowest terms, so
//! that the number of updates after N training transitions is floor(N * p / q) on every
//! machine, in integers.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// Updates per training env step, exact.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub struct ReplayRatio {
    /// p: updates ...
    updates: u64,
    /// ... per q training env steps (p and q coprime, q >= 1).
    per_steps: u64,
}

/// A replay ratio that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InvalidReplayRatio {
    /// Neither a decimal nor a fraction of whole numbers.
    #[error("replay ratio {0:?} is not a number: write a decimal (0.25, 2) or a fraction of whole numbers (1/3)")]
    NotANumber(String),
    /// Zero or negative.
    #[error("replay ratio {0:?} must be positive (updates per training env step, e.g. 0.25, 1/3, 1, 4)")]
    NotPositive(String),
    /// A fraction over zero.
    #[error("replay ratio {0:?} divides by zero")]
    ZeroDenominator(String),
    /// More than [`ReplayRatio::MAX`] updates per env step.
    #[error("replay ratio {0:?} is above {max}: at most {max} updates per training env step", max = ReplayRatio::MAX)]
    TooLarge(String),
    /// More digits than an exact 64-bit fraction holds.
    #[error("replay ratio {0:?} has too many digits to keep exact: write it as a fraction such as 1/3")]
    TooPrecise(String),
}

impl ReplayRatio {
    /// One update per training env step: the paper's setting and the default.
    pub const ONE: ReplayRatio = ReplayRatio { updates: 1, per_steps: 1 };
    /// The largest ratio accepted: above it a run is all updates and no data.
    pub const MAX: u64 = 1000;

    /// p/q, reduced; refused unless 0 < p/q <= [`ReplayRatio::MAX`].
    pub fn new(updates: u64, per_steps: u64) -> Result<ReplayRatio, InvalidReplayRatio> {
        ReplayRatio::checked(updates, per_steps, &format!("{updates}/{per_steps}"))
    }

    fn checked(updates: u64, per_steps: u64, text: &str) -> Result<ReplayRatio, InvalidReplayRatio> {
        if per_steps == 0 {
            return Err(InvalidReplayRatio::ZeroDenominator(text.to_owned()));
        }
        if updates == 0 {
            return Err(InvalidReplayRatio::NotPositive(text.to_owned()));
        }
        if u128::from(updates) > u128::from(per_steps) * u128::from(ReplayRatio::MAX) {
            return Err(InvalidReplayRatio::TooLarge(text.to_owned()));
        }
        let divisor = gcd(updates, per_steps);
        Ok(ReplayRatio { updates: updates / divisor, per_steps: per_steps / divisor })
    }

    /// Updates after `steps` training env steps: floor(steps * R), exact. Saturates at
    /// `u64::MAX` (a valid config never gets there: see `TrainConfig::validate`).
    pub fn updates_after(self, steps: u64) -> u64 {
        let exact = u128::from(steps) * u128::from(self.updates) / u128::from(self.per_steps);
        u64::try_from(exact).unwrap_or(u64::MAX)
    }

    /// Whether floor(steps * R) fits a u64 counter.
    pub fn fits(self, steps: u64) -> bool {
        u128::from(steps) * u128::from(self.updates) / u128::from(self.per_steps) <= u128::from(u64::MAX)
    }

    /// (p, q): p updates per q training env steps, in lowest terms.
    pub fn fraction(self) -> (u64, u64) {
        (self.updates, self.per_steps)
    }

    /// R as a float, for display and rates.
    pub fn as_f64(self) -> f64 {
        self.updates as f64 / self.per_steps as f64
    }
}

impl Default for ReplayRatio {
    fn default() -> Self {
        ReplayRatio::ONE
    }
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// A whole or decimal number without sign or exponent (`4`, `0.25`, `.5`) as an exact
/// fraction; `None` if it is not one, `Some(Err)` if it does not fit 64 bits.
fn decimal(text: &str) -> Option<Result<(u64, u64), ()>> {
    let (whole, fraction) = text.split_once('.').unwrap_or((text, ""));
    let digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if (whole.is_empty() && fraction.is_empty()) || !digits(whole) || !digits(fraction) {
        return None;
    }
    let all = format!("{whole}{fraction}");
    let all = all.trim_start_matches('0');
    let numerator = if all.is_empty() { Ok(0) } else { all.parse::<u64>().map_err(drop) };
    let denominator = u32::try_from(fraction.len()).ok().and_then(|n| 10u64.checked_pow(n)).ok_or(());
    Some(numerator.and_then(|n| denominator.map(|d| (n, d))))
}

impl FromStr for ReplayRatio {
    type Err = InvalidReplayRatio;

    fn from_str(text: &str) -> Result<ReplayRatio, InvalidReplayRatio> {
        let trimmed = text.trim();
        let owned = || text.to_owned();
        if let Some(rest) = trimmed.strip_prefix('-') {
            // A negative number is refused for its sign, not as a malformed one.
            return match rest.parse::<f64>() {
                Ok(value) if !value.is_nan() => Err(InvalidReplayRatio::NotPositive(owned())),
                _ => Err(InvalidReplayRatio::NotANumber(owned())),
            };
        }
        let (updates, per_steps) = match trimmed.split_once('/') {
            Some((p, q)) => {
                fn whole(s: &str) -> Option<&str> {
                    let s = s.trim();
                    (!s.is_empty() && s.bytes().all(|b| b.is_ascii_digit())).then_some(s)
                }
                let (Some(p), Some(q)) = (whole(p), whole(q)) else {
                    return Err(InvalidReplayRatio::NotANumber(owned()));
                };
                let big = |s: &str| s.trim_start_matches('0').len() > 19;
                match (p.parse::<u64>(), q.parse::<u64>()) {
                    (Ok(p), Ok(q)) => (p, q),
                    _ if big(p) || big(q) => return Err(InvalidReplayRatio::TooPrecise(owned())),
                    _ => return Err(InvalidReplayRatio::NotANumber(owned())),
                }
            }
            None => match decimal(trimmed) {
                Some(Ok(fraction)) => fraction,
                Some(Err(())) => return Err(InvalidReplayRatio::TooPrecise(owned())),
                None => return Err(InvalidReplayRatio::NotANumber(owned())),
            },
        };
        ReplayRatio::checked(updates, per_steps, text)
    }
}

impl fmt::Display for ReplayRatio {
    /// `4`, `1/4`, `2/3`: the form a run folder and a report show.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.per_steps == 1 {
            write!(f, "{}", self.updates)
        } else {
            write!(f, "{}/{}", self.updates, self.per_steps)
        }
    }
}

impl From<ReplayRatio> for String {
    fn from(ratio: ReplayRatio) -> String {
        ratio.to_string()
    }
}

impl TryFrom<String> for ReplayRatio {
    type Error = InvalidReplayRatio;

    fn try_from(text: String) -> Result<ReplayRatio, InvalidReplayRatio> {
        text.parse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ratio(text: &str) -> ReplayRatio {
        text.parse().unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn decimals_and_fractions_are_kept_exact_in_lowest_terms() {
        assert_eq!(ratio("0.25").fraction(), (1, 4));
        assert_eq!(ratio("1/4").fraction(), (1, 4));
        assert_eq!(ratio("2/8").fraction(), (1, 4));
        assert_eq!(ratio("1/3").fraction(), (1, 3));
        assert_eq!(ratio("0.5").fraction(), (1, 2));
        assert_eq!(ratio(".5").fraction(), (1, 2));
        assert_eq!(ratio("2").fraction(), (2, 1));
        assert_eq!(ratio("4.0").fraction(), (4, 1));
        assert_eq!(ratio(" 1 ").fraction(), (1, 1));
        assert_eq!(ratio("1000").fraction(), (1000, 1));
        assert_eq!(ratio("0.333").fraction(), (333, 1000));
        assert_eq!(ratio("0.0000000000000000001").fraction(), (1, 10_000_000_000_000_000_000));
        assert_eq!(ReplayRatio::default(), ReplayRatio::ONE);
        assert_eq!(ratio("1/4").to_string(), "1/4");
        assert_eq!(ratio("4").to_string(), "4");
        assert_eq!(ratio("0.75").to_string(), "3/4");
    }

    #[test]
    fn bad_ratios_are_refused_for_what_is_wrong() {
        use InvalidReplayRatio::*;
        let error = |text: &str| text.parse::<ReplayRatio>().unwrap_err();
        for text in ["0", "0.0", "0/5", "-1", "-0.25", "-0"] {
            assert_eq!(error(text), NotPositive(text.to_owned()), "{text}");
        }
        for text in ["NaN", "nan", "inf", "", ".", "1e-3", "1/", "/4", "1/2/3", "0.5/2", "1/-4", "+1", "x", "-nan"] {
            assert_eq!(error(text), NotANumber(text.to_owned()), "{text}");
        }
        assert_eq!(error("1/0"), ZeroDenominator("1/0".to_owned()));
        assert_eq!(error("0/0"), ZeroDenominator("0/0".to_owned()));
        for text in ["1001", "1000.5", "2001/2", "18446744073709551615"] {
            assert_eq!(error(text), TooLarge(text.to_owned()), "{text}");
        }
        for text in ["0.00000000000000000001", "1/100000000000000000000"] {
            assert_eq!(error(text), TooPrecise(text.to_owned()), "{text}");
        }
        let message = error("1001").to_string();
        assert!(message.contains("above 1000"), "{message}");
        let message = error("-1").to_string();
        assert!(message.contains("must be positive"), "{message}");
    }

    #[test]
    fn config_files_hold_the_fraction_and_refuse_a_bad_one() {
        assert_eq!(serde_json::to_string(&ratio("0.25")).unwrap(), "\"1/4\"");
        assert_eq!(serde_json::from_str::<ReplayRatio>("\"0.25\"").unwrap(), ratio("1/4"));
        let message = serde_json::from_str::<ReplayRatio>("\"1/0\"").unwrap_err().to_string();
        assert!(message.contains("divides by zero"), "{message}");
        assert!(serde_json::from_str::<ReplayRatio>("0.25").is_err(), "a JSON number is not the file's form");
    }

    #[test]
    fn huge_step_counts_do_not_overflow() {
        let thousand = ratio("1000");
        assert!(!thousand.fits(u64::MAX));
        assert_eq!(thousand.updates_after(u64::MAX), u64::MAX);
        assert!(thousand.fits(u64::MAX / 1000));
        assert_eq!(ratio("1/3").updates_after(u64::MAX), u64::MAX / 3);
    }

    proptest! {
        /// floor(N * R) against an independent count: the updates a learner that adds p/q
        /// per step makes, in integers, kept as a whole part and a remainder.
        #[test]
        fn the_update_count_is_the_floor_of_steps_times_the_ratio(index in 0usize..5, steps in 0u64..5000) {
            let (text, p, q) = [("1/4", 1u64, 4u64), ("1/3", 1, 3), ("1", 1, 1), ("2", 2, 1), ("4", 4, 1)][index];
            let ratio = ratio(text);
            let (mut whole, mut remainder) = (0u64, 0u64);
            for n in 1..=steps {
                remainder += p;
                while remainder >= q {
                    remainder -= q;
                    whole += 1;
                }
                prop_assert_eq!(ratio.updates_after(n), whole, "after {} steps at {}", n, text);
            }
            prop_assert_eq!(ratio.updates_after(steps), whole);
        }
    }
}

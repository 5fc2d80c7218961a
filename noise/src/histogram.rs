//! Per-feature histograms of a task's original features: recorded from a
//! running policy, saved to a JSON file, and sampled by imitated noise.

use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const FORMAT: &str = "anf-feature-histograms";
const VERSION: u32 = 1;

/// Largest bin edge magnitude a histogram file may hold: no recorded feature of a MuJoCo task
/// comes near it, and a noise value stays far inside `f32`'s range.
pub const MAX_EDGE: f64 = 1e9;

/// The SHA-256 of a file's bytes, as lowercase hex.
pub fn file_sha256(path: &Path) -> Result<String, HistogramError> {
    use sha2::{Digest, Sha256};
    let bytes =
        std::fs::read(path).map_err(|e| HistogramError::Io { path: path.to_owned(), message: e.to_string() })?;
    Ok(Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect())
}

/// A histogram file is unreadable or inconsistent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HistogramError {
    /// The file could not be read or written.
    #[error("histogram file {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        message: String,
    },
    /// The file is not JSON of the expected shape.
    #[error("histogram file {path} is not an anf histogram file: {message} (write one with `anf env histogram`)")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's message.
        message: String,
    },
    /// The file parses but a value is invalid.
    #[error("histogram file {path}: {problem}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, naming the feature.
        problem: String,
    },
}

/// What is wrong with one feature's histogram.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidHistogram {
    /// Fewer than two bin edges.
    #[error("needs at least 2 bin edges, has {0}")]
    TooFewEdges(usize),
    /// Not one mass per bin.
    #[error("has {edges} edges but {masses} masses (need one mass per bin)")]
    MassCount {
        /// Bin edges.
        edges: usize,
        /// Masses.
        masses: usize,
    },
    /// A bin edge is NaN or infinite.
    #[error("has a non-finite bin edge {0}")]
    NonFiniteEdge(f64),
    /// A bin edge is beyond [`MAX_EDGE`].
    #[error("has a bin edge {0:e} beyond ±{MAX_EDGE:e}, no feature's recorded range")]
    EdgeTooLarge(f64),
    /// The edges do not increase strictly (at this edge).
    #[error("bin edges are not strictly increasing at edge {0}")]
    NotIncreasing(usize),
    /// A mass is negative or not finite.
    #[error("has an invalid probability mass {0}")]
    BadMass(f64),
    /// The masses do not sum to 1.
    #[error("probability masses sum to {0}, not 1")]
    MassSum(f64),
}

/// One feature's histogram: `mass[b]` is the probability of
/// `[edges[b], edges[b + 1])`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureHistogram {
    /// Bin edges, strictly increasing, one more than bins.
    pub edges: Vec<f64>,
    /// Probability mass of every bin, summing to 1.
    pub mass: Vec<f64>,
    #[serde(skip)]
    cumulative: Vec<f64>,
}

impl FeatureHistogram {
    /// A histogram from edges and masses, checked.
    pub fn new(edges: Vec<f64>, mass: Vec<f64>) -> Result<FeatureHistogram, InvalidHistogram> {
        let mut histogram = FeatureHistogram { edges, mass, cumulative: Vec::new() };
        histogram.prepare()?;
        Ok(histogram)
    }

    fn prepare(&mut self) -> Result<(), InvalidHistogram> {
        if self.edges.len() < 2 {
            return Err(InvalidHistogram::TooFewEdges(self.edges.len()));
        }
        if self.mass.len() + 1 != self.edges.len() {
            return Err(InvalidHistogram::MassCount { edges: self.edges.len(), masses: self.mass.len() });
        }
        if let Some(&bad) = self.edges.iter().find(|e| !e.is_finite()) {
            return Err(InvalidHistogram::NonFiniteEdge(bad));
        }
        if let Some(&bad) = self.edges.iter().find(|e| e.abs() > MAX_EDGE) {
            return Err(InvalidHistogram::EdgeTooLarge(bad));
        }
        if let Some(i) = self.edges.windows(2).position(|w| w[0] >= w[1]) {
            return Err(InvalidHistogram::NotIncreasing(i + 1));
        }
        if let Some(&bad) = self.mass.iter().find(|m| !(m.is_finite() && **m >= 0.0)) {
            return Err(InvalidHistogram::BadMass(bad));
        }
        let total: f64 = self.mass.iter().sum();
        if (total - 1.0).abs() > 1e-6 {
            return Err(InvalidHistogram::MassSum(total));
        }
        let mut running = 0.0;
        self.cumulative = self
            .mass
            .iter()
            .map(|m| {
                running += m / total;
                running
            })
            .collect();
        Ok(())
    }

    /// A bin by its mass, then a uniform value inside it.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        let u: f64 = rng.random();
        let last = self.mass.len() - 1;
        let bin = self.cumulative.partition_point(|&c| c <= u).min(last);
        let (low, high) = (self.edges[bin], self.edges[bin + 1]);
        low + (high - low) * rng.random::<f64>()
    }
}

/// The histograms of every original feature of a task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeatureHistograms {
    /// Always "anf-feature-histograms".
    pub format: String,
    /// File format version.
    pub version: u32,
    /// Task the features come from.
    pub task: String,
    /// Env steps observed.
    pub steps: u64,
    /// The policy that acted (e.g. "random", "zero").
    pub policy: String,
    /// One histogram per original feature, in observation order.
    pub features: Vec<FeatureHistogram>,
}

impl FeatureHistograms {
    /// Reads and validates a file written by [`FeatureHistograms::save`].
    pub fn load(path: &Path) -> Result<FeatureHistograms, HistogramError> {
        // Bytes, not text: a file that is not UTF-8 is no histogram file, rather than unreadable.
        let bytes =
            std::fs::read(path).map_err(|e| HistogramError::Io { path: path.to_owned(), message: e.to_string() })?;
        let mut histograms: FeatureHistograms = serde_json::from_slice(&bytes)
            .map_err(|e| HistogramError::Parse { path: path.to_owned(), message: e.to_string() })?;
        let invalid = |problem: String| HistogramError::Invalid { path: path.to_owned(), problem };
        if histograms.format != FORMAT {
            return Err(invalid(format!("format is {:?}, expected {FORMAT:?}", histograms.format)));
        }
        if histograms.version != VERSION {
            return Err(invalid(format!(
                "format version {} is not supported (this build reads {VERSION})",
                histograms.version
            )));
        }
        if histograms.features.is_empty() {
            return Err(invalid("has no features".to_owned()));
        }
        for (i, feature) in histograms.features.iter_mut().enumerate() {
            feature.prepare().map_err(|problem| invalid(format!("feature {i} {problem}")))?;
        }
        Ok(histograms)
    }

    /// Writes the histograms as JSON.
    pub fn save(&self, path: &Path) -> Result<(), HistogramError> {
        let text = serde_json::to_string_pretty(self).expect("histograms always serialise");
        std::fs::write(path, text).map_err(|e| HistogramError::Io { path: path.to_owned(), message: e.to_string() })
    }
}

/// Collects original observations and turns them into histograms.
#[derive(Debug, Clone)]
pub struct HistogramRecorder {
    features: Vec<Vec<f64>>,
}

impl HistogramRecorder {
    /// A recorder for observations of `dim` features.
    pub fn new(dim: usize) -> HistogramRecorder {
        HistogramRecorder { features: vec![Vec::new(); dim] }
    }

    /// Adds one observation.
    pub fn observe(&mut self, observation: &[f64]) {
        assert_eq!(observation.len(), self.features.len(), "observation of another task");
        for (values, &v) in self.features.iter_mut().zip(observation) {
            values.push(v);
        }
    }

    /// Observations added so far.
    pub fn len(&self) -> usize {
        self.features.first().map_or(0, Vec::len)
    }

    /// Whether nothing was observed yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `bins` equal-width bins over each feature's observed range (a constant
    /// feature gets the range value ± 0.5, as numpy does).
    pub fn finish(&self, bins: usize, task: &str, policy: &str) -> FeatureHistograms {
        assert!(bins > 0 && !self.is_empty(), "need at least one bin and one observation");
        let features = self
            .features
            .iter()
            .map(|values| {
                let finite = values.iter().copied().filter(|v| v.is_finite());
                let (mut low, mut high) =
                    finite.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
                if !low.is_finite() {
                    (low, high) = (-0.5, 0.5);
                } else if low == high {
                    (low, high) = (low - 0.5, high + 0.5);
                }
                let width = (high - low) / bins as f64;
                let edges: Vec<f64> =
                    (0..=bins).map(|b| if b == bins { high } else { low + width * b as f64 }).collect();
                let mut counts = vec![0u64; bins];
                let mut total = 0u64;
                for &v in values.iter().filter(|v| v.is_finite()) {
                    let bin = (((v - low) / width) as usize).min(bins - 1);
                    counts[bin] += 1;
                    total += 1;
                }
                let total = total.max(1) as f64;
                let mass: Vec<f64> = counts.iter().map(|&c| c as f64 / total).collect();
                let mass = if mass.iter().sum::<f64>() == 0.0 { vec![1.0 / bins as f64; bins] } else { mass };
                FeatureHistogram::new(edges, mass).expect("recorded histograms are valid")
            })
            .collect();
        FeatureHistograms {
            format: FORMAT.to_owned(),
            version: VERSION,
            task: task.to_owned(),
            steps: self.len() as u64,
            policy: policy.to_owned(),
            features,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand::rngs::Xoshiro256PlusPlus;

    fn temp_file(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("anf-hist-{}-{name}", std::process::id()))
    }

    #[test]
    fn recorded_histograms_round_trip_and_sample_inside_the_range() {
        let mut recorder = HistogramRecorder::new(2);
        for i in 0..1000 {
            recorder.observe(&[i as f64 / 1000.0, 3.0]);
        }
        let histograms = recorder.finish(10, "Test-v0", "random");
        assert_eq!(histograms.features[0].mass, vec![0.1; 10]);
        let constant = &histograms.features[1];
        assert_eq!((constant.edges.len(), constant.edges[0], constant.edges[10]), (11, 2.5, 3.5));
        assert_eq!(constant.mass[5], 1.0, "the constant 3.0 lies in the middle bin");
        let path = temp_file("roundtrip.json");
        histograms.save(&path).unwrap();
        let loaded = FeatureHistograms::load(&path).unwrap();
        assert_eq!(loaded, histograms);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let samples: Vec<f64> = (0..10_000).map(|_| loaded.features[0].sample(&mut rng)).collect();
        assert!(samples.iter().all(|&v| (0.0..=0.999).contains(&v)));
        let mean = samples.iter().sum::<f64>() / samples.len() as f64;
        assert!((mean - 0.4995).abs() < 0.02, "mean {mean}");
    }

    #[test]
    fn sampling_follows_the_mass() {
        let histogram = FeatureHistogram::new(vec![0.0, 1.0, 2.0, 3.0], vec![0.7, 0.0, 0.3]).unwrap();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(2);
        let samples: Vec<f64> = (0..20_000).map(|_| histogram.sample(&mut rng)).collect();
        assert!(samples.iter().all(|&v| !(1.0..2.0).contains(&v)), "an empty bin was sampled");
        let low = samples.iter().filter(|&&v| v < 1.0).count() as f64 / samples.len() as f64;
        assert!((low - 0.7).abs() < 0.02, "fraction in the first bin {low}");
    }

    #[test]
    fn malformed_files_are_rejected_with_the_reason() {
        let cases = [
            ("not json", "is not an anf histogram file"),
            (r#"{"format":"x","version":1,"task":"t","steps":1,"policy":"p","features":[]}"#, "format is"),
            (
                r#"{"format":"anf-feature-histograms","version":9,"task":"t","steps":1,"policy":"p","features":[{"edges":[0,1],"mass":[1]}]}"#,
                "version 9",
            ),
            (
                r#"{"format":"anf-feature-histograms","version":1,"task":"t","steps":1,"policy":"p","features":[]}"#,
                "no features",
            ),
            (
                r#"{"format":"anf-feature-histograms","version":1,"task":"t","steps":1,"policy":"p","features":[{"edges":[0,1,1],"mass":[0.5,0.5]}]}"#,
                "feature 0 bin edges are not strictly increasing",
            ),
            (
                r#"{"format":"anf-feature-histograms","version":1,"task":"t","steps":1,"policy":"p","features":[{"edges":[0,1],"mass":[0.5]}]}"#,
                "sum to 0.5",
            ),
            (
                r#"{"format":"anf-feature-histograms","version":1,"task":"t","steps":1,"policy":"p","features":[{"edges":[0,1,2],"mass":[1]}]}"#,
                "one mass per bin",
            ),
            (
                r#"{"format":"anf-feature-histograms","version":1,"task":"t","steps":1,"policy":"p","features":[{"edges":[0,1],"mass":[-1]}]}"#,
                "invalid probability mass",
            ),
        ];
        for (i, (text, expected)) in cases.iter().enumerate() {
            let path = temp_file(&format!("bad{i}.json"));
            std::fs::write(&path, text).unwrap();
            let err = FeatureHistograms::load(&path).unwrap_err().to_string();
            assert!(err.contains(expected), "case {i}: {err}");
        }
        let missing = FeatureHistograms::load(Path::new("/nonexistent/h.json")).unwrap_err();
        assert!(matches!(missing, HistogramError::Io { .. }));
    }

    #[test]
    fn each_flaw_of_a_histogram_is_its_own_error() {
        use InvalidHistogram::*;
        let cases: [(Vec<f64>, Vec<f64>, InvalidHistogram); 7] = [
            (vec![0.0], vec![], TooFewEdges(1)),
            (vec![0.0, 1.0, 2.0], vec![1.0], MassCount { edges: 3, masses: 1 }),
            (vec![0.0, f64::INFINITY], vec![1.0], NonFiniteEdge(f64::INFINITY)),
            (vec![-2e9, 0.0], vec![1.0], EdgeTooLarge(-2e9)),
            (vec![0.0, 1.0, 1.0], vec![0.5, 0.5], NotIncreasing(2)),
            (vec![0.0, 1.0, 2.0], vec![1.5, -0.5], BadMass(-0.5)),
            (vec![0.0, 1.0, 2.0], vec![0.25, 0.5], MassSum(0.75)),
        ];
        for (edges, mass, expected) in cases {
            assert_eq!(FeatureHistogram::new(edges, mass).unwrap_err(), expected);
        }
        assert!(FeatureHistogram::new(vec![0.0, 1.0, 2.0], vec![0.25, 0.75]).is_ok());
    }

    /// A valid histogram: strictly increasing edges inside ±MAX_EDGE, masses summing to 1.
    fn histograms() -> impl Strategy<Value = FeatureHistogram> {
        (-MAX_EDGE / 2.0..MAX_EDGE / 2.0, prop::collection::vec((1e-6f64..1e6, 0.0f64..1.0), 1..12)).prop_map(
            |(start, bins)| {
                let mut edges = vec![start];
                for (width, _) in &bins {
                    edges.push(edges[edges.len() - 1] + width);
                }
                let total: f64 = bins.iter().map(|(_, m)| m).sum();
                let mass = if total > 0.0 {
                    bins.iter().map(|(_, m)| m / total).collect()
                } else {
                    vec![1.0 / bins.len() as f64; bins.len()]
                };
                FeatureHistogram::new(edges, mass).unwrap()
            },
        )
    }

    fn file_of(features: Vec<FeatureHistogram>) -> FeatureHistograms {
        FeatureHistograms {
            format: FORMAT.to_owned(),
            version: VERSION,
            task: "Test-v0".to_owned(),
            steps: 10,
            policy: "random".to_owned(),
            features,
        }
    }

    fn load_bytes(name: &str, bytes: &[u8]) -> Result<FeatureHistograms, HistogramError> {
        let path = temp_file(name);
        std::fs::write(&path, bytes).unwrap();
        let loaded = FeatureHistograms::load(&path);
        std::fs::remove_file(&path).unwrap();
        loaded
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn saved_histograms_load_equal_and_sample_inside_their_range(
            features in prop::collection::vec(histograms(), 1..5),
            seed: u64,
        ) {
            let histograms = file_of(features);
            let text = serde_json::to_string_pretty(&histograms).unwrap();
            let loaded = load_bytes("prop-roundtrip.json", text.as_bytes()).unwrap();
            prop_assert_eq!(&loaded, &histograms);
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            for feature in &loaded.features {
                let v = feature.sample(&mut rng);
                prop_assert!(feature.edges[0] <= v && v <= feature.edges[feature.edges.len() - 1], "{v}");
            }
        }

        /// Bytes that are not JSON, or not UTF-8, are not a histogram file.
        #[test]
        fn random_bytes_are_not_a_histogram_file(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            let error = load_bytes("prop-random.json", &bytes).unwrap_err();
            prop_assert!(matches!(error, HistogramError::Parse { .. }), "{error}");
        }

        /// Any edges and masses JSON can hold: the file loads exactly when every feature is
        /// valid, and is otherwise refused naming the first invalid feature.
        #[test]
        fn edges_and_masses_load_or_are_refused_naming_the_feature(
            features in prop::collection::vec(
                (
                    prop::collection::vec(prop_oneof![-3.0f64..3.0, Just(0.0), Just(2e9), any::<f64>()], 0..5),
                    prop::collection::vec(prop_oneof![Just(0.5), Just(1.0), Just(-0.0), -1.0f64..1.0], 0..4),
                ),
                0..4,
            ),
        ) {
            let features: Vec<_> = features
                .into_iter()
                .map(|(edges, mass)| FeatureHistogram { edges, mass, cumulative: Vec::new() })
                .collect();
            let first_invalid =
                features.iter().position(|f| FeatureHistogram::new(f.edges.clone(), f.mass.clone()).is_err());
            // JSON has no NaN or infinity: those are written as null and refused by the parser.
            let finite = features.iter().all(|f| f.edges.iter().chain(&f.mass).all(|v| v.is_finite()));
            let text = serde_json::to_string(&file_of(features.clone())).unwrap();
            match load_bytes("prop-values.json", text.as_bytes()) {
                Ok(loaded) => {
                    prop_assert!(finite && !features.is_empty() && first_invalid.is_none());
                    prop_assert_eq!(loaded.features.len(), features.len());
                }
                Err(HistogramError::Parse { .. }) => prop_assert!(!finite),
                Err(HistogramError::Invalid { problem, .. }) => {
                    prop_assert!(finite);
                    match first_invalid {
                        _ if features.is_empty() => prop_assert_eq!(problem, "has no features"),
                        Some(i) => prop_assert!(problem.starts_with(&format!("feature {i} ")), "{problem}"),
                        None => prop_assert!(false, "refused valid features: {problem}"),
                    }
                }
                Err(e) => prop_assert!(false, "{e}"),
            }
        }
    }
}

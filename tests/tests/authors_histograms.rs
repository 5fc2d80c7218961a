//! scripts/npy-to-histograms.py: the authors' imitated-noise file (np.save of a dict of
//! 'probs' and 'bin_edges') into anf's histogram file, checked on a file this test writes with
//! known bins, through anf's noise sampler and a training run; and on the authors' own file
//! where it is at hand (ANF_AUTHORS_NPY=path/to/real_feats_distr_HalfCheetah.npy).

use noise::{NoiseDistribution, NoiseFraction, NoiseKey, NoiseSource, NoiseSpec};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/npy-to-histograms.py")
}

fn python(args: &[&str]) -> Output {
    Command::new("python3").args(args).output().expect("python3 runs (scripts/setup.sh --slurm installs numpy)")
}

fn convert(npy: &Path, task: &str, out: &Path) -> Output {
    let script = script();
    python(&[script.to_str().unwrap(), npy.to_str().unwrap(), "--task", task, "--out", out.to_str().unwrap()])
}

/// Writes `probs` and `bin_edges` as the authors do: `np.save(path, dict)`.
fn write_npy(path: &Path, probs: &[Vec<f64>], edges: &[Vec<f64>]) {
    let code = format!(
        "import numpy as np\nnp.save({:?}, {{'probs': [np.array(p) for p in {probs:?}], \
         'bin_edges': [np.array(e) for e in {edges:?}]}})",
        path.to_str().unwrap()
    );
    let output = python(&["-c", &code]);
    assert!(
        output.status.success(),
        "numpy writes the file (scripts/setup.sh --slurm installs it): {}",
        String::from_utf8_lossy(&output.stderr)
    );
}

/// Feature i of 17: edges i, i + 1, i + 2, i + 4; masses 1/2, 0, 1/2 (odd i) or 1/4, 1/4, 1/2.
fn known_bins() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let edges: Vec<Vec<f64>> = (0..17).map(|i| [0.0, 1.0, 2.0, 4.0].map(|e| e + i as f64).to_vec()).collect();
    let probs = (0..17).map(|i| if i % 2 == 1 { vec![0.5, 0.0, 0.5] } else { vec![0.25, 0.25, 0.5] }).collect();
    (probs, edges)
}

#[test]
fn a_converted_file_holds_the_authors_bins_and_training_samples_from_them() {
    let dir = tempfile::tempdir().unwrap();
    let (npy, json) = (dir.path().join("known.npy"), dir.path().join("known.json"));
    let (probs, edges) = known_bins();
    write_npy(&npy, &probs, &edges);
    let output = convert(&npy, "HalfCheetah-v3", &json);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let written: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        (written["format"].as_str(), written["task"].as_str()),
        (Some("anf-feature-histograms"), Some("HalfCheetah-v3"))
    );
    let features = written["features"].as_array().unwrap();
    assert_eq!(features.len(), 17);
    for (i, feature) in features.iter().enumerate() {
        let numbers =
            |key: &str| -> Vec<f64> { feature[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
        assert_eq!((numbers("edges"), numbers("mass")), (edges[i].clone(), probs[i].clone()), "feature {i}");
    }

    // anf's sampler, as every actor and the replay buffer use it: noise feature j imitates
    // original feature j mod 17, a bin by its mass, then uniformly inside it.
    let seed = 20261221;
    println!("noise seed {seed}");
    let spec = NoiseSpec {
        noise_fraction: NoiseFraction::new(0.9).unwrap(),
        distribution: NoiseDistribution::Imitated { histograms: json.clone(), sha256: None },
        permute_every: None,
    };
    let mut source = NoiseSource::new(&spec, 17, seed).unwrap();
    let mut counts = vec![[0u32; 3]; 17];
    let mut out = vec![0.0f32; 170];
    let observations = 2000;
    for index in 0..observations {
        let key = NoiseKey { stream: noise::actor_stream(seed, 0), obs_index: index, permutation: 0 };
        source.noisy_observation(&[0.0; 17], key, &mut out);
        for (j, &value) in out[17..].iter().enumerate() {
            let feature = j % 17;
            let value = f64::from(value);
            let bin = edges[feature].windows(2).position(|e| e[0] <= value && value <= e[1]);
            let bin = bin.unwrap_or_else(|| panic!("noise feature {j}: {value} outside feature {feature}'s bins"));
            counts[feature][bin] += 1;
        }
    }
    let per_feature = f64::from(observations as u32 * 9);
    for (feature, count) in counts.iter().enumerate() {
        for (bin, &n) in count.iter().enumerate() {
            let (p, share) = (probs[feature][bin], f64::from(n) / per_feature);
            // 5 standard deviations of a share of 18,000 draws; a bin of mass 0 is never drawn.
            let tolerance = 5.0 * (p * (1.0 - p) / per_feature).sqrt();
            assert!((share - p).abs() <= tolerance, "feature {feature} bin {bin}: {share} drawn, mass {p}");
            if p == 0.0 {
                assert_eq!(n, 0, "feature {feature} bin {bin} has mass 0");
            }
        }
    }

    // And a training run takes the file, recording its hash.
    let run = dir.path().join("run");
    let json_arg = json.to_str().unwrap();
    let args = ["train-local", "--task", "HalfCheetah-v3", "--noise-fraction", "0.9", "--noise-histograms", json_arg];
    let rest = ["--random-steps", "100", "--steps", "100", "--eval-every", "100", "--eval-episodes", "1", "--run-dir"];
    let output = Command::new(tests::anf_bin()).args(args).args(rest).arg(&run).output().unwrap();
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let config: Value = serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
    let distribution = &config["noise"]["distribution"];
    assert_eq!(distribution["sha256"].as_str().unwrap(), noise::file_sha256(&json).unwrap(), "{distribution}");
}

#[test]
fn files_that_are_not_the_authors_dict_get_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.json");
    let (probs, edges) = known_bins();
    let npy = dir.path().join("known.npy");
    write_npy(&npy, &probs, &edges);
    let mut bad_mass = probs.clone();
    bad_mass[3] = vec![0.5, 0.25, 0.5];
    let sums = dir.path().join("sums.npy");
    write_npy(&sums, &bad_mass, &edges);
    let mut short = edges.clone();
    short[5].pop();
    let shape = dir.path().join("shape.npy");
    write_npy(&shape, &probs, &short);
    let plain = dir.path().join("plain.npy");
    let code = format!("import numpy as np\nnp.save({:?}, np.zeros(3))", plain.to_str().unwrap());
    assert!(python(&["-c", &code]).status.success());
    let not_npy = dir.path().join("text.npy");
    std::fs::write(&not_npy, "not numpy").unwrap();
    let cases = [
        (&npy, "Hopper-v3", "the file has 17 features, Hopper-v3 has 11"),
        (&sums, "HalfCheetah-v3", "feature 3: its probabilities sum to 1.25"),
        (&shape, "HalfCheetah-v3", "feature 5 has 3 probabilities and 3 edges"),
        (&plain, "HalfCheetah-v3", "not the authors' dict"),
        (&not_npy, "HalfCheetah-v3", "not a .npy file numpy can read"),
    ];
    for (file, task, expected) in cases {
        let output = convert(file, task, &out);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!output.status.success() && stderr.contains(expected), "{}: {stderr}", file.display());
        assert!(!stderr.contains("Traceback"), "a message, not a traceback: {stderr}");
    }
    assert!(!out.exists(), "nothing written for a bad file");
}

/// The authors' own file, where it is at hand: 17 features of 100 bins, accepted by anf.
#[test]
fn the_authors_halfcheetah_file_converts_where_it_is_at_hand() {
    let Some(npy) = std::env::var_os("ANF_AUTHORS_NPY") else {
        println!("ANF_AUTHORS_NPY not set: the authors' file is not at hand, only the known-bins tests ran");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("authors.json");
    let output = convert(Path::new(&npy), "HalfCheetah-v3", &json);
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let loaded = noise::FeatureHistograms::load(&json).unwrap();
    assert_eq!(loaded.features.len(), 17);
    assert!(loaded.features.iter().all(|f| f.mass.len() == 100 && f.edges.len() == 101));
}

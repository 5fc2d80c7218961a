//! One environment's noisy observations, in the order it emits them.

use crate::{NoiseKey, NoiseSource};

/// The sequence of noisy observations of one environment: each emitted observation's original
/// features get the next key of the stream (`obs_index` 0, 1, 2, ... over every episode) and the
/// permutation in force, and its noisy form is made on first read. Whatever emits the original
/// features (anf's tasks, another library's environment stepped from Python) therefore gets the
/// same noisy observations from the same features, stream and permutations.
#[derive(Debug, Clone)]
pub struct ObservationStream {
    noise: NoiseSource,
    stream: u64,
    next_obs_index: u64,
    permutation: u32,
    original: Vec<f32>,
    obs: Vec<f32>,
    /// `obs` holds the noisy form of the current `key`.
    obs_current: bool,
    key: NoiseKey,
}

impl ObservationStream {
    /// The observations of noise stream `stream` (see [`crate::actor_stream`]), starting at
    /// index 0 with permutation 0.
    pub fn new(noise: NoiseSource, stream: u64) -> ObservationStream {
        let (d_og, d_ene) = (noise.original_dim(), noise.noisy_dim());
        ObservationStream {
            noise,
            stream,
            next_obs_index: 0,
            permutation: 0,
            original: vec![0.0; d_og],
            obs: vec![0.0; d_ene],
            obs_current: false,
            key: NoiseKey { stream, obs_index: 0, permutation: 0 },
        }
    }

    /// The noise source, e.g. to regenerate observations elsewhere.
    pub fn noise_source(&self) -> &NoiseSource {
        &self.noise
    }

    /// The noise stream.
    pub fn stream(&self) -> u64 {
        self.stream
    }

    /// The index the next emitted observation gets.
    pub fn next_obs_index(&self) -> u64 {
        self.next_obs_index
    }

    /// Makes `index` the next observation's index (to continue a saved stream).
    pub fn set_next_obs_index(&mut self, index: u64) {
        self.next_obs_index = index;
    }

    /// The PENE permutation the next emitted observations get.
    pub fn permutation(&self) -> u32 {
        self.permutation
    }

    /// Sets the PENE permutation of the observations emitted from now on (0: none); an
    /// environment changes it at an episode's start.
    pub fn set_permutation(&mut self, permutation: u32) {
        self.permutation = permutation;
    }

    /// Emits the next observation from its original features (`d_og` values, rounded to f32).
    ///
    /// # Panics
    /// If `original` does not yield exactly `d_og` values.
    pub fn emit(&mut self, original: impl IntoIterator<Item = f32>) {
        const OTHER: &str = "original features of another environment";
        let mut values = original.into_iter();
        for slot in &mut self.original {
            *slot = values.next().expect(OTHER);
        }
        assert!(values.next().is_none(), "{OTHER}");
        self.key = NoiseKey { stream: self.stream, obs_index: self.next_obs_index, permutation: self.permutation };
        self.next_obs_index += 1;
        self.obs_current = false;
    }

    /// The current noisy observation (`d_ene` values, generated on the first read after an
    /// emit).
    pub fn observation(&mut self) -> &[f32] {
        if !self.obs_current {
            self.noise.noisy_observation(&self.original, self.key, &mut self.obs);
            self.obs_current = true;
        }
        &self.obs
    }

    /// The current observation's original features (the compact form, with
    /// [`ObservationStream::key`]).
    pub fn original(&self) -> &[f32] {
        &self.original
    }

    /// The key of the current observation.
    pub fn key(&self) -> NoiseKey {
        self.key
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{NoiseFraction, NoiseSpec, actor_stream};

    #[test]
    fn emitted_observations_take_consecutive_keys_and_the_permutation_in_force() {
        let spec = NoiseSpec {
            noise_fraction: NoiseFraction::new(0.5).unwrap(),
            permute_every: Some(10),
            ..NoiseSpec::default()
        };
        let source = NoiseSource::new(&spec, 3, 11).unwrap();
        let stream = actor_stream(11, 2);
        let mut observations = ObservationStream::new(source.clone(), stream);
        let mut reference = source;
        for (index, permutation) in [(0u64, 0u32), (1, 0), (2, 3), (3, 3)] {
            observations.set_permutation(permutation);
            let original = [index as f32, 0.5, -1.0];
            observations.emit(original);
            let key = NoiseKey { stream, obs_index: index, permutation };
            assert_eq!(observations.key(), key);
            let mut expected = vec![0.0; 6];
            reference.noisy_observation(&original, key, &mut expected);
            assert_eq!(observations.observation(), &expected[..], "observation {index}");
            assert_eq!(observations.original(), &original[..]);
        }
        assert_eq!(observations.next_obs_index(), 4);
    }

    #[test]
    #[should_panic(expected = "original features of another environment")]
    fn too_few_original_features_are_refused() {
        let source = NoiseSource::new(&NoiseSpec::default(), 3, 0).unwrap();
        ObservationStream::new(source, 1).emit([1.0, 2.0]);
    }
}

//! Typed configuration of an agent: which algorithm, which network topology,
//! and the hyperparameters (defaults: the paper's Table "tab:hyper").

use nn::{SparseMoments, SparsityConfig, SparsityDistribution};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The base RL algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Algorithm {
    /// Soft actor-critic, Gaussian policy with tanh squashing.
    Sac,
    /// Twin delayed DDPG, deterministic policy.
    Td3,
}

/// Which layers are sparse and whether their topology evolves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Topology {
    /// Every layer dense.
    Dense,
    /// ANF: the input layer sparse at `input_sparsity`, updated by SET.
    Anf {
        /// s_i (paper: 0.8).
        input_sparsity: f64,
    },
    /// Static-ANF: ANF's initial random input mask, never updated.
    StaticAnf {
        /// s_i (paper: 0.8).
        input_sparsity: f64,
    },
    /// DS (Sokar et al. 2022): every layer but the output sparse, 50% of the
    /// whole network, updated by SET (split over the layers by
    /// [`AgentConfig::sparsity_distribution`]).
    Ds,
    /// Sparser-ANF: input and hidden layers sparse with one sparsity giving
    /// `global_sparsity` for the whole network; output dense; updated by SET.
    SparserAnf {
        /// s (paper: 0.8, 0.9, 0.95, 0.98).
        global_sparsity: f64,
    },
}

impl Topology {
    /// The sparsity plan of every network; `distribution` splits a global
    /// sparsity (DS, Sparser-ANF) over the sparse layers.
    pub fn sparsity(self, distribution: SparsityDistribution) -> SparsityConfig {
        match self {
            Topology::Dense => SparsityConfig::Dense,
            Topology::Anf { input_sparsity } | Topology::StaticAnf { input_sparsity } => {
                SparsityConfig::Anf { input_sparsity }
            }
            Topology::Ds => SparsityConfig::Ds { distribution },
            Topology::SparserAnf { global_sparsity } => SparsityConfig::Sparser { global_sparsity, distribution },
        }
    }

    /// Whether a global sparsity is split over several sparse layers (so the
    /// distribution matters).
    pub fn has_global_sparsity(self) -> bool {
        matches!(self, Topology::Ds | Topology::SparserAnf { .. })
    }

    /// Whether SET updates the sparse layers during training.
    pub fn is_dynamic(self) -> bool {
        matches!(self, Topology::Anf { .. } | Topology::Ds | Topology::SparserAnf { .. })
    }
}

/// An algorithm by its name in the paper: `SAC`, `TD3`, `ANF-SAC`, `ANF-TD3`,
/// `Static-ANF-SAC`, `Static-ANF-TD3`, `DS-SAC`, `DS-TD3`, `Sparser-ANF-SAC`,
/// `Sparser-ANF-TD3`. ANF variants use s_i = 0.8 and Sparser variants s =
/// 0.9 unless changed afterwards.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    /// Base algorithm.
    pub algorithm: Algorithm,
    /// Network topology.
    pub topology: Topology,
}

/// The name is not one of the paper's algorithms.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown algorithm {0:?}: choose SAC, TD3, ANF-SAC, ANF-TD3, Static-ANF-SAC, Static-ANF-TD3, DS-SAC, DS-TD3, Sparser-ANF-SAC or Sparser-ANF-TD3"
)]
pub struct UnknownAlgorithm(pub String);

impl FromStr for Variant {
    type Err = UnknownAlgorithm;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (prefix, base) = match s.rsplit_once('-') {
            Some((prefix, base)) => (prefix, base),
            None => ("", s),
        };
        let algorithm = match base {
            "SAC" => Algorithm::Sac,
            "TD3" => Algorithm::Td3,
            _ => return Err(UnknownAlgorithm(s.to_owned())),
        };
        let topology = match prefix {
            "" => Topology::Dense,
            "ANF" => Topology::Anf { input_sparsity: nn::ANF_INPUT_SPARSITY },
            "Static-ANF" => Topology::StaticAnf { input_sparsity: nn::ANF_INPUT_SPARSITY },
            "DS" => Topology::Ds,
            "Sparser-ANF" => Topology::SparserAnf { global_sparsity: 0.9 },
            _ => return Err(UnknownAlgorithm(s.to_owned())),
        };
        Ok(Variant { algorithm, topology })
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let prefix = match self.topology {
            Topology::Dense => "",
            Topology::Anf { .. } => "ANF-",
            Topology::StaticAnf { .. } => "Static-ANF-",
            Topology::Ds => "DS-",
            Topology::SparserAnf { .. } => "Sparser-ANF-",
        };
        let base = match self.algorithm {
            Algorithm::Sac => "SAC",
            Algorithm::Td3 => "TD3",
        };
        write!(f, "{prefix}{base}")
    }
}

/// SAC's entropy temperature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Temperature {
    /// alpha fixed (paper: 0.2).
    Fixed {
        /// alpha.
        alpha: f64,
    },
    /// Automatic tuning towards entropy -action_dim, starting at `initial`.
    Auto {
        /// alpha before the first update.
        initial: f64,
    },
}

/// SAC's own settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SacConfig {
    /// The entropy temperature (fixed 0.2).
    pub temperature: Temperature,
}

/// TD3's own settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Td3Config {
    /// Actor and target update every this many critic updates (2).
    pub policy_delay: u32,
    /// Exploration noise std as a fraction of the action bound (0.1).
    pub exploration_noise: f64,
    /// Target policy smoothing noise std, fraction of the bound (0.2).
    pub target_noise: f64,
    /// Clip of the smoothing noise, fraction of the bound (0.5).
    pub target_noise_clip: f64,
}

/// The base algorithm with the settings only it has.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum AlgorithmConfig {
    /// Soft actor-critic.
    Sac(SacConfig),
    /// TD3.
    Td3(Td3Config),
}

/// The paper's SAC settings.
pub const PAPER_SAC: SacConfig = SacConfig { temperature: Temperature::Fixed { alpha: 0.2 } };

/// The paper's TD3 settings.
pub const PAPER_TD3: Td3Config =
    Td3Config { policy_delay: 2, exploration_noise: 0.1, target_noise: 0.2, target_noise_clip: 0.5 };

impl AlgorithmConfig {
    /// The paper's settings of `algorithm`.
    pub fn paper(algorithm: Algorithm) -> AlgorithmConfig {
        match algorithm {
            Algorithm::Sac => AlgorithmConfig::Sac(PAPER_SAC),
            Algorithm::Td3 => AlgorithmConfig::Td3(PAPER_TD3),
        }
    }

    /// Which algorithm.
    pub fn algorithm(&self) -> Algorithm {
        match self {
            AlgorithmConfig::Sac(_) => Algorithm::Sac,
            AlgorithmConfig::Td3(_) => Algorithm::Td3,
        }
    }
}

/// Every hyperparameter of the update rule: what every algorithm shares, and
/// [`AgentConfig::algorithm`] with what only one has. Files keep the flat
/// layout configs have always had (see [`ConfigFile`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ConfigFile", into = "ConfigFile")]
pub struct AgentConfig {
    /// The base algorithm and its own settings.
    pub algorithm: AlgorithmConfig,
    /// Which layers are sparse and whether their topology evolves.
    pub topology: Topology,
    /// Hidden layer widths (paper: 256, 256).
    pub hidden: Vec<usize>,
    /// Adam learning rate (1e-3).
    pub lr: f64,
    /// L2 weight decay added to the gradient (2e-4).
    pub weight_decay: f64,
    /// Discount gamma (0.99).
    pub discount: f64,
    /// Polyak coefficient tau (0.005).
    pub tau: f64,
    /// Minibatch size (100).
    pub batch_size: usize,
    /// SET: updates between topology updates (Delta T = 1000).
    pub topology_period: u64,
    /// SET: fraction of connections dropped and regrown (0.05).
    pub drop_fraction: f64,
    /// How DS / Sparser-ANF split their global sparsity over the sparse
    /// layers. The paper says uniform for Sparser-ANF and nothing for DS;
    /// DS uses Erdős–Rényi, as Sokar et al.'s public code does.
    pub sparsity_distribution: SparsityDistribution,
    /// Which positions of sparse layers have Adam moments: existing
    /// connections only (ANF's masked Adam, the paper's) or every position
    /// (DS as Sokar et al., PyTorch's Adam over masked weights).
    pub sparse_moments: SparseMoments,
}

impl AgentConfig {
    /// The paper's settings for `variant`.
    pub fn paper(variant: Variant) -> AgentConfig {
        AgentConfig {
            algorithm: AlgorithmConfig::paper(variant.algorithm),
            topology: variant.topology,
            hidden: vec![256, 256],
            lr: 1e-3,
            weight_decay: 2e-4,
            discount: 0.99,
            tau: 0.005,
            batch_size: 100,
            topology_period: 1000,
            drop_fraction: 0.05,
            sparsity_distribution: match variant.topology {
                Topology::Ds => SparsityDistribution::ErdosRenyi,
                _ => SparsityDistribution::Uniform,
            },
            sparse_moments: match variant.topology {
                Topology::Ds => SparseMoments::AllPositions,
                _ => SparseMoments::Existing,
            },
        }
    }

    /// The algorithm by its name in the paper.
    pub fn variant(&self) -> Variant {
        Variant { algorithm: self.algorithm.algorithm(), topology: self.topology }
    }

    /// The std of the exploration noise added to a deterministic policy's actions, as a
    /// fraction of the action bound: TD3's setting; SAC explores by sampling (0).
    pub fn exploration_noise(&self) -> f64 {
        match self.algorithm {
            AlgorithmConfig::Td3(td3) => td3.exploration_noise,
            AlgorithmConfig::Sac(_) => 0.0,
        }
    }

    /// The sparsity plan of every network.
    pub fn sparsity(&self) -> SparsityConfig {
        self.topology.sparsity(self.sparsity_distribution)
    }

    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let check = |ok: bool, field: &'static str, value: f64, rule: &'static str| {
            if ok { Ok(()) } else { Err(ConfigError { field, value, rule }) }
        };
        let unit = |v: f64| v.is_finite() && (0.0..1.0).contains(&v);
        let positive = |v: f64| v.is_finite() && v > 0.0;
        match self.topology {
            Topology::Anf { input_sparsity } | Topology::StaticAnf { input_sparsity } => {
                check(unit(input_sparsity), "input_sparsity", input_sparsity, "in [0, 1)")?
            }
            Topology::SparserAnf { global_sparsity } => {
                check(unit(global_sparsity), "global_sparsity", global_sparsity, "in [0, 1)")?
            }
            Topology::Dense | Topology::Ds => {}
        }
        check(!self.hidden.is_empty() && self.hidden.iter().all(|&h| h > 0), "hidden", 0.0, "non-empty, all > 0")?;
        check(positive(self.lr), "lr", self.lr, "> 0")?;
        check(self.weight_decay.is_finite() && self.weight_decay >= 0.0, "weight_decay", self.weight_decay, ">= 0")?;
        check(
            self.discount.is_finite() && (0.0..=1.0).contains(&self.discount),
            "discount",
            self.discount,
            "in [0, 1]",
        )?;
        check(self.tau.is_finite() && self.tau > 0.0 && self.tau <= 1.0, "tau", self.tau, "in (0, 1]")?;
        check(self.batch_size > 0, "batch_size", self.batch_size as f64, ">= 1")?;
        match self.algorithm {
            AlgorithmConfig::Sac(SacConfig { temperature: Temperature::Fixed { alpha } }) => {
                check(alpha.is_finite() && alpha >= 0.0, "alpha", alpha, ">= 0")?
            }
            AlgorithmConfig::Sac(SacConfig { temperature: Temperature::Auto { initial } }) => {
                check(positive(initial), "initial alpha", initial, "> 0")?
            }
            AlgorithmConfig::Td3(td3) => {
                check(td3.policy_delay > 0, "policy_delay", f64::from(td3.policy_delay), ">= 1")?;
                for (field, value) in [
                    ("exploration_noise", td3.exploration_noise),
                    ("target_noise", td3.target_noise),
                    ("target_noise_clip", td3.target_noise_clip),
                ] {
                    check(value.is_finite() && value >= 0.0, field, value, ">= 0")?;
                }
            }
        }
        check(self.topology_period > 0, "topology_period", self.topology_period as f64, ">= 1")?;
        check(
            self.drop_fraction.is_finite() && (0.0..=1.0).contains(&self.drop_fraction),
            "drop_fraction",
            self.drop_fraction,
            "in [0, 1]",
        )
    }
}

/// An [`AgentConfig`] as files hold it: flat, the algorithm's own settings beside the shared
/// ones. Files written before the split carry both algorithms' settings; the other
/// algorithm's are accepted at the paper's values (which those files hold) and refused
/// otherwise, since they would be silently ignored.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    variant: Variant,
    hidden: Vec<usize>,
    lr: f64,
    weight_decay: f64,
    discount: f64,
    tau: f64,
    batch_size: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    temperature: Option<Temperature>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    policy_delay: Option<u32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    exploration_noise: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    target_noise: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    target_noise_clip: Option<f64>,
    topology_period: u64,
    drop_fraction: f64,
    /// Configs written before this field existed meant uniform.
    #[serde(default)]
    sparsity_distribution: SparsityDistribution,
    /// Configs written before this field existed meant existing only.
    #[serde(default)]
    sparse_moments: SparseMoments,
}

impl From<AgentConfig> for ConfigFile {
    fn from(c: AgentConfig) -> ConfigFile {
        let (sac, td3) = match c.algorithm {
            AlgorithmConfig::Sac(sac) => (Some(sac), None),
            AlgorithmConfig::Td3(td3) => (None, Some(td3)),
        };
        ConfigFile {
            variant: c.variant(),
            hidden: c.hidden,
            lr: c.lr,
            weight_decay: c.weight_decay,
            discount: c.discount,
            tau: c.tau,
            batch_size: c.batch_size,
            temperature: sac.map(|s| s.temperature),
            policy_delay: td3.map(|t| t.policy_delay),
            exploration_noise: td3.map(|t| t.exploration_noise),
            target_noise: td3.map(|t| t.target_noise),
            target_noise_clip: td3.map(|t| t.target_noise_clip),
            topology_period: c.topology_period,
            drop_fraction: c.drop_fraction,
            sparsity_distribution: c.sparsity_distribution,
            sparse_moments: c.sparse_moments,
        }
    }
}

/// Refuses a setting of another algorithm than `variant`'s unless it holds the paper's value.
fn foreign<V: PartialEq + std::fmt::Debug>(
    variant: Variant,
    field: &str,
    found: Option<V>,
    paper: V,
    owner: &str,
) -> Result<(), String> {
    match found {
        Some(v) if v != paper => {
            Err(format!("agent setting {field} = {v:?} is a {owner} setting and {variant} has none: remove it"))
        }
        _ => Ok(()),
    }
}

impl TryFrom<ConfigFile> for AgentConfig {
    type Error = String;
    fn try_from(f: ConfigFile) -> Result<AgentConfig, String> {
        let Variant { algorithm, topology } = f.variant;
        let v = f.variant;
        let algorithm = match algorithm {
            Algorithm::Sac => {
                foreign(v, "policy_delay", f.policy_delay, PAPER_TD3.policy_delay, "TD3")?;
                foreign(v, "exploration_noise", f.exploration_noise, PAPER_TD3.exploration_noise, "TD3")?;
                foreign(v, "target_noise", f.target_noise, PAPER_TD3.target_noise, "TD3")?;
                foreign(v, "target_noise_clip", f.target_noise_clip, PAPER_TD3.target_noise_clip, "TD3")?;
                AlgorithmConfig::Sac(SacConfig { temperature: f.temperature.unwrap_or(PAPER_SAC.temperature) })
            }
            Algorithm::Td3 => {
                foreign(v, "temperature", f.temperature, PAPER_SAC.temperature, "SAC")?;
                AlgorithmConfig::Td3(Td3Config {
                    policy_delay: f.policy_delay.unwrap_or(PAPER_TD3.policy_delay),
                    exploration_noise: f.exploration_noise.unwrap_or(PAPER_TD3.exploration_noise),
                    target_noise: f.target_noise.unwrap_or(PAPER_TD3.target_noise),
                    target_noise_clip: f.target_noise_clip.unwrap_or(PAPER_TD3.target_noise_clip),
                })
            }
        };
        Ok(AgentConfig {
            algorithm,
            topology,
            hidden: f.hidden,
            lr: f.lr,
            weight_decay: f.weight_decay,
            discount: f.discount,
            tau: f.tau,
            batch_size: f.batch_size,
            topology_period: f.topology_period,
            drop_fraction: f.drop_fraction,
            sparsity_distribution: f.sparsity_distribution,
            sparse_moments: f.sparse_moments,
        })
    }
}

/// A hyperparameter is out of range.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("agent setting {field} = {value} is invalid: it must be {rule}")]
pub struct ConfigError {
    /// The setting.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// What it must be.
    pub rule: &'static str,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_paper_name_parses_and_prints_back() {
        for name in [
            "SAC",
            "TD3",
            "ANF-SAC",
            "ANF-TD3",
            "Static-ANF-SAC",
            "Static-ANF-TD3",
            "DS-SAC",
            "DS-TD3",
            "Sparser-ANF-SAC",
            "Sparser-ANF-TD3",
        ] {
            let variant: Variant = name.parse().unwrap();
            assert_eq!(variant.to_string(), name);
        }
        assert_eq!(
            "ANF-TD3".parse::<Variant>().unwrap(),
            Variant { algorithm: Algorithm::Td3, topology: Topology::Anf { input_sparsity: 0.8 } }
        );
        for bad in ["PPO", "ANF-PPO", "Foo-SAC", "", "anf-sac"] {
            assert!(bad.parse::<Variant>().unwrap_err().to_string().contains("choose SAC"), "{bad}");
        }
    }

    #[test]
    fn dynamic_topologies() {
        let dynamic: Vec<bool> = ["SAC", "ANF-SAC", "Static-ANF-SAC", "DS-SAC", "Sparser-ANF-SAC"]
            .iter()
            .map(|n| n.parse::<Variant>().unwrap().topology.is_dynamic())
            .collect();
        assert_eq!(dynamic, [false, true, false, true, true]);
    }

    #[test]
    fn invalid_settings_name_the_field() {
        let mut config = AgentConfig::paper("ANF-SAC".parse().unwrap());
        assert_eq!(config.validate(), Ok(()));
        config.topology = Topology::Anf { input_sparsity: 1.0 };
        assert_eq!(config.validate().unwrap_err().field, "input_sparsity");
        config = AgentConfig::paper("TD3".parse().unwrap());
        config.tau = 0.0;
        assert!(config.validate().unwrap_err().to_string().contains("tau = 0"));
        config.tau = 0.005;
        config.drop_fraction = f64::NAN;
        assert_eq!(config.validate().unwrap_err().field, "drop_fraction");
    }

    /// A config file of a SAC run as every version before the split wrote it: flat, with
    /// TD3's settings at the paper's values.
    const LEGACY_SAC: &str = r#"{"variant":{"algorithm":"Sac","topology":{"kind":"anf","input_sparsity":0.8}},
        "hidden":[256,256],"lr":0.001,"weight_decay":0.0002,"discount":0.99,"tau":0.005,"batch_size":100,
        "temperature":{"kind":"fixed","alpha":0.2},"policy_delay":2,"exploration_noise":0.1,"target_noise":0.2,
        "target_noise_clip":0.5,"topology_period":1000,"drop_fraction":0.05,"sparsity_distribution":"uniform",
        "sparse_moments":"existing"}"#;

    #[test]
    fn files_before_the_split_read_as_the_same_config() {
        let config: AgentConfig = serde_json::from_str(LEGACY_SAC).unwrap();
        assert_eq!(config, AgentConfig::paper("ANF-SAC".parse().unwrap()));
        let legacy_td3 = LEGACY_SAC.replace(r#""algorithm":"Sac""#, r#""algorithm":"Td3""#);
        let td3: AgentConfig = serde_json::from_str(&legacy_td3).unwrap();
        assert_eq!(td3, AgentConfig::paper("ANF-TD3".parse().unwrap()));
    }

    #[test]
    fn a_file_holds_only_its_algorithms_settings_and_reads_back() {
        let mut td3 = AgentConfig::paper("DS-TD3".parse().unwrap());
        td3.algorithm = AlgorithmConfig::Td3(Td3Config { policy_delay: 3, ..PAPER_TD3 });
        let text = serde_json::to_string(&td3).unwrap();
        assert!(text.contains(r#""policy_delay":3"#) && !text.contains("temperature"), "{text}");
        assert_eq!(serde_json::from_str::<AgentConfig>(&text).unwrap(), td3);
        let mut sac = AgentConfig::paper("SAC".parse().unwrap());
        sac.algorithm = AlgorithmConfig::Sac(SacConfig { temperature: Temperature::Auto { initial: 1.0 } });
        let text = serde_json::to_string(&sac).unwrap();
        assert!(text.contains(r#""kind":"auto""#) && !text.contains("policy_delay"), "{text}");
        assert_eq!(serde_json::from_str::<AgentConfig>(&text).unwrap(), sac);
    }

    #[test]
    fn another_algorithms_setting_off_the_paper_value_is_refused() {
        let bad = LEGACY_SAC.replace(r#""policy_delay":2"#, r#""policy_delay":4"#);
        let err = serde_json::from_str::<AgentConfig>(&bad).unwrap_err().to_string();
        assert!(err.contains("policy_delay = 4 is a TD3 setting and ANF-SAC has none"), "{err}");
        let td3 = LEGACY_SAC
            .replace(r#""algorithm":"Sac""#, r#""algorithm":"Td3""#)
            .replace(r#""alpha":0.2"#, r#""alpha":0.1"#);
        let err = serde_json::from_str::<AgentConfig>(&td3).unwrap_err().to_string();
        assert!(err.contains("temperature = Fixed { alpha: 0.1 } is a SAC setting"), "{err}");
        let typo = LEGACY_SAC.replace("drop_fraction", "drop_fractoin");
        assert!(serde_json::from_str::<AgentConfig>(&typo).unwrap_err().to_string().contains("drop_fractoin"));
    }
}

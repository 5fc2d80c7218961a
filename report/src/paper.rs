//! The returns the paper reports (SPEC §5: 1M steps, 5 seeds), to print beside ours.

use crate::cells::Cell;

/// One reported return.
struct PaperReturn {
    algorithm: &'static str,
    task: &'static str,
    n_f: &'static str,
    /// Noise mean (sigma 1 for all of them).
    mu: &'static str,
    /// Sparser-ANF's global sparsity.
    s: Option<&'static str>,
    value: f64,
}

const fn row(algorithm: &'static str, task: &'static str, n_f: &'static str, value: f64) -> PaperReturn {
    PaperReturn { algorithm, task, n_f, mu: "0", s: None, value }
}

const fn with_mu(algorithm: &'static str, mu: &'static str, value: f64) -> PaperReturn {
    PaperReturn { algorithm, task: "HalfCheetah-v3", n_f: "0.98", mu, s: None, value }
}

const PAPER: [PaperReturn; 20] = [
    row("ANF-TD3", "Humanoid-v3", "0.9", 4968.3),
    row("TD3", "Humanoid-v3", "0.9", 817.3),
    PaperReturn {
        algorithm: "Sparser-ANF-TD3",
        task: "Humanoid-v3",
        n_f: "0.9",
        mu: "0",
        s: Some("0.95"),
        value: 4806.4,
    },
    row("ANF-TD3", "HalfCheetah-v3", "0.9", 11086.4),
    row("TD3", "HalfCheetah-v3", "0.9", 9452.6),
    row("ANF-TD3", "Walker2d-v3", "0.9", 4622.0),
    row("TD3", "Walker2d-v3", "0.9", 3554.8),
    row("ANF-TD3", "Hopper-v3", "0.9", 3329.7),
    row("TD3", "Hopper-v3", "0.9", 2941.8),
    row("ANF-SAC", "HalfCheetah-v3", "0.9", 11913.8),
    row("ANF-SAC", "HalfCheetah-v3", "0.95", 9920.5),
    row("ANF-SAC", "HalfCheetah-v3", "0.98", 9250.4),
    row("ANF-SAC", "HalfCheetah-v3", "0.99", 10007.2),
    with_mu("ANF-SAC", "1", 5642.2),
    with_mu("ANF-SAC", "-2", 5047.8),
    with_mu("ANF-SAC", "4", 636.9),
    with_mu("SAC", "0", 6124.3),
    with_mu("SAC", "1", 3744.4),
    with_mu("SAC", "-2", 419.1),
    with_mu("SAC", "4", -35.3),
];

/// The paper's return for the cell's setting, if SPEC §5 has one: same algorithm, task,
/// n_f, Gaussian noise with sigma 1 and the cell's mean, no PENE, the paper's s_i (0.8)
/// for ANF and its s for Sparser-ANF.
pub fn paper_return(cell: &Cell) -> Option<f64> {
    let gaussian = cell.get("noise") == "gaussian" && cell.get("sigma") == "1" && cell.get("T_p") == "none";
    let s_i_ok = cell.get("s_i").is_empty() || cell.get("s_i") == "0.8";
    if !gaussian || !s_i_ok {
        return None;
    }
    PAPER
        .iter()
        .find(|p| {
            p.algorithm == cell.get("algorithm")
                && p.task == cell.get("task")
                && p.n_f == cell.get("n_f")
                && p.mu == cell.get("mu")
                && p.s.is_none_or(|s| s == cell.get("s"))
        })
        .map(|p| p.value)
}

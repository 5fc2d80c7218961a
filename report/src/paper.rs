//! The returns the paper's result tables report (1M steps, 5 seeds), to print beside ours.

use crate::cells::Cell;
use std::fmt;

/// One reported return and the table it is in.
struct PaperReturn {
    table: u8,
    algorithm: &'static str,
    task: &'static str,
    n_f: &'static str,
    /// Noise mean (sigma 1 for all of them).
    mu: &'static str,
    /// ANF's input-layer sparsity where the table changes it (otherwise the paper's 0.8).
    s_i: Option<&'static str>,
    /// Sparser-ANF's global sparsity.
    s: Option<&'static str>,
    value: f64,
}

/// Table 2 (Humanoid, HalfCheetah) and Table 6 (Walker2d, Hopper): TD3's family at n_f 0.9.
const fn td3(
    table: u8,
    algorithm: &'static str,
    task: &'static str,
    s: Option<&'static str>,
    value: f64,
) -> PaperReturn {
    PaperReturn { table, algorithm, task, n_f: "0.9", mu: "0", s_i: None, s, value }
}

/// Table 7: ANF-SAC and SAC on HalfCheetah at n_f 0.98 with noise N(mu, 1).
const fn with_mu(algorithm: &'static str, mu: &'static str, value: f64) -> PaperReturn {
    PaperReturn { table: 7, algorithm, task: "HalfCheetah-v3", n_f: "0.98", mu, s_i: None, s: None, value }
}

/// Table 8: ANF-SAC on HalfCheetah, input-layer sparsity `s_i` (0.8 or matched to n_f).
const fn matching(n_f: &'static str, s_i: Option<&'static str>, value: f64) -> PaperReturn {
    PaperReturn { table: 8, algorithm: "ANF-SAC", task: "HalfCheetah-v3", n_f, mu: "0", s_i, s: None, value }
}

const SPARSER: &str = "Sparser-ANF-TD3";

/// Every return of the paper's result tables. Tables 2 and 6 repeat none of Table 7's or 8's
/// settings; Table 7's mu 0 row and Table 8's 80% row repeat each other (9250.4 both).
const PAPER: [PaperReturn; 31] = [
    td3(2, "ANF-TD3", "Humanoid-v3", None, 4968.3),
    td3(2, "TD3", "Humanoid-v3", None, 817.3),
    td3(2, SPARSER, "Humanoid-v3", Some("0.8"), 4963.1),
    td3(2, SPARSER, "Humanoid-v3", Some("0.95"), 4806.4),
    td3(2, "ANF-TD3", "HalfCheetah-v3", None, 11086.4),
    td3(2, "TD3", "HalfCheetah-v3", None, 9452.6),
    td3(2, SPARSER, "HalfCheetah-v3", Some("0.8"), 10640.3),
    td3(2, SPARSER, "HalfCheetah-v3", Some("0.95"), 8357.9),
    td3(6, "ANF-TD3", "Walker2d-v3", None, 4622.0),
    td3(6, "TD3", "Walker2d-v3", None, 3554.8),
    td3(6, SPARSER, "Walker2d-v3", Some("0.8"), 4060.7),
    td3(6, SPARSER, "Walker2d-v3", Some("0.95"), 2677.4),
    td3(6, "ANF-TD3", "Hopper-v3", None, 3329.7),
    td3(6, "TD3", "Hopper-v3", None, 2941.8),
    td3(6, SPARSER, "Hopper-v3", Some("0.8"), 3309.1),
    td3(6, SPARSER, "Hopper-v3", Some("0.95"), 2807.2),
    with_mu("ANF-SAC", "0", 9250.4),
    with_mu("ANF-SAC", "1", 5642.2),
    with_mu("ANF-SAC", "-2", 5047.8),
    with_mu("ANF-SAC", "4", 636.9),
    with_mu("SAC", "0", 6124.3),
    with_mu("SAC", "1", 3744.4),
    with_mu("SAC", "-2", 419.1),
    with_mu("SAC", "4", -35.3),
    matching("0.9", Some("0.9"), 11041.1),
    matching("0.95", Some("0.95"), 10259.0),
    matching("0.98", Some("0.98"), 10090.3),
    matching("0.99", Some("0.99"), 8641.2),
    matching("0.9", None, 11913.8),
    matching("0.95", None, 9920.5),
    matching("0.99", None, 10007.2),
];

/// What the paper says of a cell's setting.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PaperNumber {
    /// A return in one of its result tables.
    Table {
        /// The return.
        value: f64,
        /// The table's number.
        table: u8,
    },
    /// A setting the paper ran but shows only in a figure.
    FigureOnly,
}

impl fmt::Display for PaperNumber {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PaperNumber::Table { value, table } => write!(f, "{value:.1} (Table {table})"),
            PaperNumber::FigureOnly => f.write_str("figure only"),
        }
    }
}

/// The paper's algorithms, tasks and noise fractions (Figures 4 and 15 span n_f 0.8 to 0.99).
const ALGORITHMS: [&str; 10] = [
    "SAC",
    "TD3",
    "ANF-SAC",
    "ANF-TD3",
    "DS-SAC",
    "DS-TD3",
    "Static-ANF-SAC",
    "Static-ANF-TD3",
    "Sparser-ANF-SAC",
    "Sparser-ANF-TD3",
];
const TASKS: [&str; 4] = ["Humanoid-v3", "HalfCheetah-v3", "Walker2d-v3", "Hopper-v3"];
const NOISE_FRACTIONS: [&str; 5] = ["0.8", "0.9", "0.95", "0.98", "0.99"];

/// The paper's number for the cell's setting: same algorithm, task, n_f, Gaussian noise with
/// sigma 1 and the cell's mean, no PENE, the cell's s_i and s. A setting of the paper's
/// (its algorithms, tasks and noise fractions, its loop of one update per step and its replay)
/// that no table holds is "figure only"; anything else has no paper number. `paper_replay`
/// is the paper's `(replay_noise, replay_permutation)`.
pub fn paper_number(cell: &Cell, paper_replay: (&str, &str)) -> Option<PaperNumber> {
    if !papers_loop(cell, paper_replay) {
        return None;
    }
    let gaussian = gaussian_without_pene(cell);
    let found = PAPER.iter().find(|p| {
        gaussian
            && p.algorithm == cell.get("algorithm")
            && p.task == cell.get("task")
            && p.n_f == cell.get("n_f")
            && p.mu == cell.get("mu")
            && p.s_i.map_or(cell.get("s_i").is_empty() || cell.get("s_i") == "0.8", |s_i| s_i == cell.get("s_i"))
            && p.s.is_none_or(|s| s == cell.get("s"))
    });
    Some(found.map_or(PaperNumber::FigureOnly, |p| PaperNumber::Table { value: p.value, table: p.table }))
}

/// The cell is one of the paper's algorithms, tasks and noise fractions, in its loop of one
/// update per step and its replay.
fn papers_loop(cell: &Cell, paper_replay: (&str, &str)) -> bool {
    cell.get("R") == "1"
        && (cell.get("replay_noise"), cell.get("replay_permutation")) == paper_replay
        && ALGORITHMS.contains(&cell.get("algorithm"))
        && TASKS.contains(&cell.get("task"))
        && NOISE_FRACTIONS.contains(&cell.get("n_f"))
}

/// Noise N(mu, 1) without PENE.
fn gaussian_without_pene(cell: &Cell) -> bool {
    cell.get("noise") == "gaussian" && cell.get("sigma") == "1" && cell.get("T_p") == "none"
}

/// A mean learning curve of one of the paper's figures, read by eye at a few training steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperCurve {
    /// The figure's number.
    pub figure: u8,
    /// (training step, return of the mean line there).
    pub readings: &'static [(u64, f64)],
}

/// How the readings were taken, for the report to say beside them.
pub const HOW_READ: &str = "measured on the pixels of the authors' figure of this panel (their repository's \
`figures/learning_curves_halfcheetah_nf98.png`, 731 x 454): the centre of the mean line, in its colour, in the \
3 pixel columns around each step, against the gridlines (0 and 1M steps at columns 129 and 502, returns 0 \
and 10,000 at rows 351 and 85, so one row is 38 of return); within about 100, the line's width";

/// Figure 5's HalfCheetah panel (n_f 0.98, noise N(0, 1), the paper's s_i), as [`HOW_READ`]
/// says, rounded to 50.
const FIGURE_5: [(&str, [(u64, f64); 3]); 4] = [
    ("ANF-SAC", [(100_000, 5550.0), (500_000, 8250.0), (1_000_000, 9400.0)]),
    ("SAC", [(100_000, 3400.0), (500_000, 5500.0), (1_000_000, 6200.0)]),
    ("ANF-TD3", [(100_000, 6000.0), (500_000, 8500.0), (1_000_000, 9500.0)]),
    ("TD3", [(100_000, 3500.0), (500_000, 4900.0), (1_000_000, 5150.0)]),
];

/// The paper's curve for the cell's setting, where readings of one are held: as for
/// [`paper_number`], and the setting of the figure's panel.
pub fn paper_curve(cell: &Cell, paper_replay: (&str, &str)) -> Option<PaperCurve> {
    let panel = papers_loop(cell, paper_replay)
        && gaussian_without_pene(cell)
        && cell.get("task") == "HalfCheetah-v3"
        && cell.get("n_f") == "0.98"
        && cell.get("mu") == "0"
        && (cell.get("s_i").is_empty() || cell.get("s_i") == "0.8");
    let (_, readings) = FIGURE_5.iter().find(|(algorithm, _)| panel && *algorithm == cell.get("algorithm"))?;
    Some(PaperCurve { figure: 5, readings })
}

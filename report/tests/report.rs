//! A report of hand-made run folders, whose numbers are worked out by hand below.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// A run folder with evaluations `base + train_step` at train steps 0, 10, .., `last` of 100
/// training steps, and (ANF) two connectivity rows.
fn run(dir: &Path, algorithm: &str, seed: u64, base: f64, last: u64, original: f64) {
    let mut config = runconfig::TrainConfig::paper(
        taskspec::TaskConfig::new(taskspec::TaskName::HalfCheetah),
        noise::NoiseSpec { noise_fraction: noise::NoiseFraction::new(0.98).unwrap(), ..Default::default() },
        agents::AgentConfig::paper(algorithm.parse().unwrap()),
        seed,
    );
    config.train_steps = 100;
    config.eval_every = 10;
    config.random_steps = 1000;
    let run = dir.join(format!("{algorithm}-{seed}"));
    std::fs::create_dir_all(&run).unwrap();
    runconfig::save(&config, &run.join("config.json")).unwrap();
    let mut eval = "train_step,env_step,update,permutation,mean_return,return_0\n".to_owned();
    for step in (0..=last).step_by(10) {
        let r = base + step as f64;
        let _ = writeln!(eval, "{step},{},{step},0,{r},{r}", 1000 + step);
    }
    std::fs::write(run.join("eval.csv"), eval).unwrap();
    if algorithm.starts_with("ANF") {
        let connectivity = format!(
            "env_step,update,network,layer,permutation,mean_original,mean_noise,per_input,original_inputs\n\
             1000,0,actor,0,0,51,51,50 52 51 51,0\n\
             1100,100,actor,0,0,{original},50,{} 50 50 50,0\n",
            original as u32
        );
        std::fs::write(run.join("connectivity.csv"), connectivity).unwrap();
    }
}

fn rows(path: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = fields(lines.next().unwrap());
    lines.map(|l| header.iter().cloned().zip(fields(l)).collect()).collect()
}

/// A CSV line's fields; a quoted field may hold commas and doubled quotes.
fn fields(line: &str) -> Vec<String> {
    let mut out = vec![String::new()];
    let (mut quoted, mut chars) = (false, line.chars().peekable());
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                chars.next();
                out.last_mut().unwrap().push('"');
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(String::new()),
            (c, _) => out.last_mut().unwrap().push(c),
        }
    }
    out
}

fn number(row: &BTreeMap<String, String>, column: &str) -> f64 {
    row[column].parse().unwrap_or_else(|_| panic!("{column} of {row:?}"))
}

fn image_size(path: &Path) -> (u32, u32) {
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()));
    let reader = decoder.read_info().unwrap();
    (reader.info().width, reader.info().height)
}

#[test]
fn cells_curves_and_connectivity_hold_the_hand_computed_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("fixture");
    // ANF-SAC: headlines (mean of steps 90 and 100) 96, 97, 101.
    run(&runs, "ANF-SAC", 0, 1.0, 100, 60.0);
    run(&runs, "ANF-SAC", 1, 2.0, 100, 62.0);
    run(&runs, "ANF-SAC", 2, 6.0, 100, 64.0);
    // SAC: headlines 95 and 105; seed 2 stopped at step 50 (incomplete).
    run(&runs, "SAC", 0, 0.0, 100, 0.0);
    run(&runs, "SAC", 1, 10.0, 100, 0.0);
    run(&runs, "SAC", 2, 20.0, 50, 0.0);
    let out = dir.path().join("report");
    let summary =
        report::write_report(std::slice::from_ref(&runs), &out, "anf report fixture", Default::default()).unwrap();
    assert_eq!((summary.runs, summary.complete), (6, 5));

    let cells = rows(&out.join("cells.csv"));
    let anf = cells.iter().find(|c| c["algorithm"] == "ANF-SAC").unwrap();
    // mean 98; s^2 = (4 + 1 + 9) / 2 = 7; t(0.975, 2) = 4.302653 (tables); 4.302653 * sqrt(7/3).
    assert!((number(anf, "return") - 98.0).abs() < 1e-9);
    let half = 4.302653 * (7.0f64 / 3.0).sqrt();
    assert!((number(anf, "ci95_high") - (98.0 + half)).abs() < 1e-4, "{anf:?}");
    assert_eq!(anf["paper_return"], "9250.4", "SPEC §5: ANF-SAC, HalfCheetah, n_f 0.98");
    // 850 inputs (17 / 0.02): 850 * 256 * 0.2 + 256 * 256 + 256 * 12
    assert_eq!(anf["actor_params"], "112128");
    let sac = cells.iter().find(|c| c["algorithm"] == "SAC").unwrap();
    // complete seeds only: mean 100, t(0.975, 1) = 12.7062, s / sqrt(2) = 5.
    assert!((number(sac, "return") - 100.0).abs() < 1e-9);
    assert!((number(sac, "ci95_low") - (100.0 - 12.7062 * 5.0)).abs() < 1e-3, "{sac:?}");
    assert_eq!((sac["seeds"].as_str(), sac["complete"].as_str()), ("3", "2"));
    assert_eq!(sac["paper_return"], "6124.3");
    assert_eq!(sac["actor_params"], "286208", "850 * 256 + 256 * 256 + 256 * 12");

    // The curve at step 50 holds all three SAC seeds: (0 + 10 + 20) / 3 + 50.
    let curves = rows(&out.join("curves.csv"));
    let at_50 = curves.iter().find(|c| c["line"] == "SAC" && c["train_step"] == "50").unwrap();
    assert_eq!(at_50["seeds"], "3");
    assert!((number(at_50, "mean_return") - 60.0).abs() < 1e-9);
    let at_60 = curves.iter().find(|c| c["line"] == "SAC" && c["train_step"] == "60").unwrap();
    assert_eq!(at_60["seeds"], "2", "seed 2 stopped at 50");
    assert_eq!(at_60["env_step"], "1060");

    // Connectivity: originals 60, 62, 64 at the second row; initial level (50+52+51+51)/4.
    let connectivity = rows(&out.join("connectivity.csv"));
    let last = connectivity.iter().find(|c| c["network"] == "actor" && c["env_step"] == "1100").unwrap();
    assert!((number(last, "mean_original") - 62.0).abs() < 1e-9);
    assert!((number(last, "mean_noise") - 50.0).abs() < 1e-9);
    assert!((number(last, "initial") - 51.0).abs() < 1e-9);

    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        markdown.contains(
            "| ANF-SAC | HalfCheetah-v3 | n_f 0.98 | lead 64 | 98.0 ± 6.6 | 3 of 3 | 112128 | 9250.4 (Table 7) |"
        ),
        "{markdown}"
    );
    assert!(markdown.contains("SAC-2`: last evaluation at training step 50 of 100"), "{markdown}");
    assert!(
        markdown
            .contains("ANF-SAC: Adam moments of existing weights only (masked) (`existing`), sparsity split `uniform`"),
        "the report says which optimizer the sparse cells used: {markdown}"
    );
    let plots = out.join("plots");
    for name in [
        "curves-fixture-halfcheetah-v3-n-f-0.98",
        "connectivity-fixture-anf-sac-halfcheetah-v3-n-f-0.98",
        "inputs-fixture-anf-sac-halfcheetah-v3-n-f-0.98",
    ] {
        assert_eq!(image_size(&plots.join(format!("{name}.png"))), report::plots::SIZE, "{name}");
        let svg = std::fs::read_to_string(plots.join(format!("{name}.svg"))).unwrap();
        assert!(svg.starts_with("<svg"), "{name}");
        assert!(markdown.contains(&format!("plots/{name}.png")), "{name} is in the report");
    }
}

#[test]
fn a_folder_without_runs_is_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let err =
        report::write_report(&[dir.path().to_owned()], &dir.path().join("out"), "x", Default::default()).unwrap_err();
    assert!(err.to_string().contains("no run folders"), "{err}");
}

/// A run at replay ratio `ratio` whose learner's clock (metrics.csv) ran `seconds_per_step`
/// per env step after a random phase of 1000 steps that took 2 s; evaluations at training
/// steps 0, 50, 100 returning `base + step`.
fn timed_run(dir: &Path, ratio: &str, seed: u64, base: f64, seconds_per_step: f64) {
    let mut config = runconfig::TrainConfig::paper(
        taskspec::TaskConfig::new(taskspec::TaskName::Hopper),
        noise::NoiseSpec::default(),
        agents::AgentConfig::paper("SAC".parse().unwrap()),
        seed,
    );
    (config.train_steps, config.eval_every, config.random_steps) = (100, 50, 1000);
    config.replay_ratio = ratio.parse().unwrap();
    let run = dir.join(format!("r{ratio}-{seed}").replace('/', "_"));
    std::fs::create_dir_all(&run).unwrap();
    runconfig::save(&config, &run.join("config.json")).unwrap();
    let mut eval = "train_step,env_step,update,permutation,mean_return,return_0\n".to_owned();
    for step in [0u64, 50, 100] {
        let _ = writeln!(eval, "{step},{},0,0,{r},{r}", 1000 + step, r = base + step as f64);
    }
    std::fs::write(run.join("eval.csv"), eval).unwrap();
    // Rows at env steps 1000 (2 s), 1040 and 1100.
    let mut metrics = "env_step,update,updates_per_second,wall_seconds,policy_lag\n".to_owned();
    for env_step in [1000u64, 1040, 1100] {
        let _ = writeln!(metrics, "{env_step},0,1,{},0", 2.0 + (env_step - 1000) as f64 * seconds_per_step);
    }
    std::fs::write(run.join("metrics.csv"), metrics).unwrap();
}

#[test]
fn cells_name_the_replay_ratio_and_curves_carry_the_learners_wall_clock() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("ratios");
    timed_run(&runs, "1", 0, 0.0, 1.0);
    timed_run(&runs, "1", 1, 10.0, 3.0);
    timed_run(&runs, "1/4", 0, 5.0, 0.25);
    let out = dir.path().join("report");
    report::write_report(std::slice::from_ref(&runs), &out, "x", Default::default()).unwrap();
    let cells = rows(&out.join("cells.csv"));
    let mut settings: Vec<&str> = cells.iter().map(|c| c["setting"].as_str()).collect();
    settings.sort_unstable();
    assert_eq!(settings, ["n_f 0; R 1", "n_f 0; R 1/4"]);
    let curves = rows(&out.join("curves.csv"));
    let at = |line_setting: &str, step: &str| {
        curves.iter().find(|c| c["panel"].ends_with(line_setting) && c["train_step"] == step).unwrap().clone()
    };
    // R 1, step 50 (env step 1050): seed 0 at 2 + 40 + 10 = 52 s; seed 1 at 2 + 120 + 30 = 152 s.
    assert!((number(&at("R 1", "50"), "wall_seconds") - 102.0).abs() < 1e-9);
    // Step 0 (env step 1000) is the first row itself: 2 s; 1/4 at step 100: 2 + 25 = 27 s.
    assert!((number(&at("R 1", "0"), "wall_seconds") - 2.0).abs() < 1e-9);
    assert!((number(&at("R 1/4", "100"), "wall_seconds") - 27.0).abs() < 1e-9);
    let wall = "plots/wall-ratios-sac-hopper-v3.png";
    assert!(!out.join(wall).exists(), "only when asked for");
    let options = report::ReportOptions { wall_time: true };
    report::write_report(std::slice::from_ref(&runs), &out, "x", options).unwrap();
    assert_eq!(image_size(&out.join(wall)), report::plots::SIZE);
    let svg = std::fs::read_to_string(out.join("plots/wall-ratios-sac-hopper-v3.svg")).unwrap();
    assert!(svg.contains("n_f 0, R 1 (2 seeds)") && svg.contains("n_f 0, R 1/4 (1 seed)"), "one line per ratio");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let shared = md.lines().find(|l| l.starts_with("Every run of this section: ")).unwrap_or_default();
    for said in ["task Hopper-v3", "n_f 0", "training steps 100", "random steps 1000", "loop lead 64", "learner anf"] {
        assert!(shared.contains(said), "{said:?} named once for the section: {shared}");
    }
    assert!(!shared.contains("replay ratio"), "R varies, so the table names it: {shared}");
    // A run without a clock (an older version's metrics.csv) gets no wall-time curve.
    let old = runs.join("r1-0/metrics.csv");
    std::fs::write(&old, "env_step,update,updates_per_second,policy_lag\n1100,0,1,0\n").unwrap();
    let out = dir.path().join("again");
    report::write_report(std::slice::from_ref(&runs), &out, "x", options).unwrap();
    let svg = std::fs::read_to_string(out.join("plots/wall-ratios-sac-hopper-v3.svg")).unwrap();
    assert!(!svg.contains("R 1 (") && svg.contains("R 1/4"), "R 1 lost its clock: no line");
    let curves = rows(&out.join("curves.csv"));
    let at_50 = curves.iter().find(|c| c["panel"].ends_with("R 1") && c["train_step"] == "50").unwrap();
    assert_eq!((at_50["seeds"].as_str(), at_50["wall_seconds"].as_str()), ("2", ""), "its returns still count");
}

/// The (panel, line) pairs of a report's learning curves, sorted.
fn panel_lines(out: &Path) -> Vec<[String; 2]> {
    let mut lines: Vec<[String; 2]> =
        rows(&out.join("curves.csv")).into_iter().map(|c| [c["panel"].clone(), c["line"].clone()]).collect();
    lines.sort_unstable();
    lines.dedup();
    lines
}

/// A run of a learner of the user's own (`--learner-bin`, kept in `run_state.json`) is a cell
/// of its own, named by the learner's file name; anf's own learner is `anf`.
#[test]
fn a_learner_of_the_users_own_is_a_setting_of_its_runs() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("learners");
    timed_run(&runs, "1", 0, 0.0, 1.0);
    timed_run(&runs, "1", 1, 10.0, 1.0);
    let own = runs.join("torch-0");
    timed_run(&own, "1", 0, 20.0, 2.0);
    let own = own.join("r1-0");
    let mut state = runconfig::RunState::new("r1", 0, 1);
    state.launches[0].learner_bin = Some("/opt/learners/torch_sac_learner.py".into());
    state.save(&own).unwrap();
    let out = dir.path().join("report");
    report::write_report(std::slice::from_ref(&runs), &out, "x", Default::default()).unwrap();
    let cells = rows(&out.join("cells.csv"));
    let mut settings: Vec<(&str, &str)> = cells.iter().map(|c| (c["setting"].as_str(), c["seeds"].as_str())).collect();
    settings.sort_unstable();
    assert_eq!(settings, [("n_f 0; learner anf", "2"), ("n_f 0; learner torch_sac_learner.py", "1")]);
    // One panel, a line per learner.
    assert_eq!(
        panel_lines(&out),
        [["Hopper-v3; n_f 0", "SAC (learner anf)"], ["Hopper-v3; n_f 0", "SAC (learner torch_sac_learner.py)"]]
    );
    // The user's learner's mean of its last 10%: step 100 returns 20 + 100.
    let own_cell = cells.iter().find(|c| c["setting"].ends_with(".py")).unwrap();
    assert_eq!(number(own_cell, "return"), 120.0);
}

/// A run folder of `config` with evaluations returning 1 at training steps 0 and 100.
fn run_of(dir: &Path, name: &str, mut config: runconfig::TrainConfig) {
    (config.train_steps, config.eval_every, config.random_steps) = (100, 100, 1000);
    let run = dir.join(name);
    std::fs::create_dir_all(&run).unwrap();
    runconfig::save(&config, &run.join("config.json")).unwrap();
    let eval = "train_step,env_step,update,permutation,mean_return,return_0\n0,1000,0,0,1,1\n100,1100,100,0,1,1\n";
    std::fs::write(run.join("eval.csv"), eval).unwrap();
}

fn config(algorithm: &str, task: &str, n_f: f64, mu: f64) -> runconfig::TrainConfig {
    runconfig::TrainConfig::paper(
        taskspec::TaskConfig::new(task.parse().unwrap()),
        noise::NoiseSpec {
            noise_fraction: noise::NoiseFraction::new(n_f).unwrap(),
            distribution: noise::NoiseDistribution::Gaussian { mean: mu as f32, std: 1.0 },
            permute_every: None,
        },
        agents::AgentConfig::paper(algorithm.parse().unwrap()),
        0,
    )
}

/// The paper column of a report of one run: (paper_return, paper_source) of cells.csv.
fn paper_column(config: runconfig::TrainConfig) -> (String, String) {
    let dir = tempfile::tempdir().unwrap();
    run_of(dir.path(), "run", config);
    let out = dir.path().join("report");
    report::write_report(&[dir.path().join("run")], &out, "x", Default::default()).unwrap();
    let cells = rows(&out.join("cells.csv"));
    assert_eq!(cells.len(), 1);
    (cells[0]["paper_return"].clone(), cells[0]["paper_source"].clone())
}

/// The paper's result tables as its LaTeX source writes them (Tables 2, 6, 7 and 8 of
/// anf-aamas2023.tex, rows copied verbatim): the test reads its numbers from this text.
const PAPER_TABLES: &str = r"
% Table 2 (tab:overview)
ANF-TD3               & Humanoid     & \textbf{4968.3}   & 262,400     \\
TD3                   & Humanoid     & 817.3             & 1,032,448   \\
Sparser(80\%)-ANF-TD3 & Humanoid     & 4963.1            & 206,489     \\
Sparser(95\%)-ANF-TD3 & Humanoid     & 4806.4            & \textbf{51,622}      \\
ANF-TD3               & HalfCheetah  & \textbf{11086.4}  & 75,776      \\
TD3                   & HalfCheetah  & 9452.6            & 110,592     \\
Sparser(80\%)-ANF-TD3 & HalfCheetah  & 10640.3           & 22,118      \\
Sparser(95\%)-ANF-TD3 & HalfCheetah  & 8357.9            & \textbf{5,529}       \\
% Table 6 (tab:overview_ext)
ANF-TD3               & Walker2d-v3     & \textbf{4622.0}   & 75,776     \\
TD3                   & Walker2d-v3     & 3554.8             & 110,592   \\
Sparser(80\%)-ANF-TD3 & Walker2d-v3     & 4060.7            & 22,118     \\
Sparser(95\%)-ANF-TD3 & Walker2d-v3     & 2677.4            & \textbf{5,529}      \\
ANF-TD3               & Hopper-v3  & \textbf{3329.7}   & 71,936      \\
TD3                   & Hopper-v3  & 2941.8            & 94,464     \\
Sparser(80\%)-ANF-TD3 & Hopper-v3  & 3309.1            & 18,892      \\
Sparser(95\%)-ANF-TD3 & Hopper-v3  & 2807.2            & \textbf{4,723}       \\
% Table 7 (tab:non-zero)
Avg. returns     & $\mu=0$ & $\mu=1$ & $\mu=-2$ & $\mu=4$ \\
ANF-SAC & 9250.4  &  5642.2  &  5047.8  &  636.9 \\
SAC    &      6124.3 &   3744.4   &  419.1 &   $-$35.3 \\
% Table 8 (tab:matching)
Avg. returns     & $n_f=.90$ &  $n_f=.95$ & $n_f=.98$ & $n_f=.99$ \\
matching input-layer-sparsity & 11041.1  &  10259.0  &  10090.3  &   8641.2   \\
80\% input-layer-sparsity   &    11913.8  &   9920.5  &   9250.4 &   10007.2  \\
";

/// One number of the paper: its table, setting and return.
#[derive(Debug, Clone)]
struct Reported {
    table: u32,
    algorithm: String,
    task: String,
    n_f: f64,
    mu: f64,
    /// s_i matched to n_f (Table 8's first row).
    matched: bool,
    /// Sparser-ANF's global sparsity.
    s: Option<f64>,
    value: f64,
}

fn latex_number(cell: &str) -> f64 {
    let plain = cell.trim().replace("\\textbf{", "").replace('}', "").replace("$-$", "-");
    plain.parse().unwrap_or_else(|_| panic!("not a number: {cell:?}"))
}

/// Every number of [`PAPER_TABLES`], read from its rows and headers.
fn reported() -> Vec<Reported> {
    let mut table = 0;
    let mut header: Vec<f64> = Vec::new();
    let mut out = Vec::new();
    for line in PAPER_TABLES.lines().map(str::trim).filter(|l| !l.is_empty()) {
        if let Some(rest) = line.strip_prefix("% Table ") {
            table = rest.split(' ').next().unwrap().parse().unwrap();
            continue;
        }
        let cells: Vec<&str> = line.trim_end_matches("\\\\").split('&').map(str::trim).collect();
        match table {
            2 | 6 => {
                let (algorithm, s) = match cells[0].strip_prefix("Sparser(") {
                    Some(rest) => ("Sparser-ANF-TD3", Some(latex_number(&rest[..2]) / 100.0)),
                    None => (cells[0], None),
                };
                let task = if cells[1].ends_with("-v3") { cells[1].to_owned() } else { format!("{}-v3", cells[1]) };
                let value = latex_number(cells[2]);
                out.push(Reported {
                    table,
                    algorithm: algorithm.into(),
                    task,
                    n_f: 0.9,
                    mu: 0.0,
                    matched: false,
                    s,
                    value,
                });
            }
            7 | 8 if cells[0] == "Avg. returns" => {
                header = cells[1..]
                    .iter()
                    .map(|c| {
                        let number = c.trim_matches('$').split('=').nth(1).unwrap();
                        number.parse::<f64>().unwrap_or_else(|_| panic!("{c}"))
                    })
                    .collect();
            }
            7 | 8 => {
                for (column, cell) in cells[1..].iter().enumerate() {
                    let (algorithm, n_f, mu) = match table {
                        7 => (cells[0], 0.98, header[column]),
                        _ => ("ANF-SAC", header[column], 0.0),
                    };
                    out.push(Reported {
                        table,
                        algorithm: algorithm.into(),
                        task: "HalfCheetah-v3".into(),
                        n_f,
                        mu,
                        matched: cells[0].starts_with("matching"),
                        s: None,
                        value: latex_number(cell),
                    });
                }
            }
            other => panic!("table {other}"),
        }
    }
    out
}

#[test]
fn the_paper_column_holds_every_number_of_the_papers_result_tables() {
    let tex = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/paper/anf-aamas2023.tex");
    if let Ok(source) = std::fs::read_to_string(&tex) {
        let squeeze = |text: &str| text.split_whitespace().collect::<Vec<_>>().join(" ");
        let source = squeeze(&source);
        for line in PAPER_TABLES.lines().filter(|l| !l.trim().is_empty() && !l.starts_with('%')) {
            assert!(source.contains(&squeeze(line)), "not in the paper's source: {line}");
        }
    }
    let numbers = reported();
    assert_eq!(numbers.len(), 16 + 8 + 8, "Tables 2 and 6: 8 rows each; Tables 7 and 8: 2 by 4");
    for number in &numbers {
        let mut config = config(&number.algorithm, &number.task, number.n_f, number.mu);
        if let Some(s) = number.s {
            config.agent.topology = agents::Topology::SparserAnf { global_sparsity: s };
        }
        if number.matched {
            config.agent.topology = agents::Topology::Anf { input_sparsity: number.n_f };
        }
        let (value, source) = paper_column(config);
        assert_eq!(value.parse::<f64>().unwrap(), number.value, "{number:?}");
        // Table 7's mu 0 and Table 8's 80% at n_f 0.98 are one setting (9250.4 both).
        let same_setting = |n: &&Reported| {
            (n.algorithm.as_str(), n.task.as_str(), n.n_f, n.mu, n.matched, n.s)
                == (number.algorithm.as_str(), number.task.as_str(), number.n_f, number.mu, number.matched, number.s)
        };
        let tables: Vec<String> = numbers.iter().filter(same_setting).map(|n| format!("Table {}", n.table)).collect();
        assert!(tables.contains(&source), "{number:?}: the report cites {source}, the paper has it in {tables:?}");
    }
    // A setting of the paper's that only a figure shows, and one the paper never ran.
    let figure = config("ANF-SAC", "Humanoid-v3", 0.9, 0.0);
    assert_eq!(paper_column(figure), (String::new(), "figure only".to_owned()), "Figure 6");
    let mut quarter = config("ANF-TD3", "HalfCheetah-v3", 0.9, 0.0);
    quarter.replay_ratio = "1/4".parse().unwrap();
    assert_eq!(paper_column(quarter), (String::new(), String::new()), "the paper ran R 1 only");
}

#[test]
fn run_folders_given_side_by_side_form_one_table_and_experiments_keep_their_sections() {
    let dir = tempfile::tempdir().unwrap();
    let lockstep = {
        let mut c = config("ANF-SAC", "HalfCheetah-v3", 0.98, 0.0);
        c.system.sync = runconfig::SyncMode::Lockstep;
        c
    };
    run_of(dir.path(), "one", lockstep);
    run_of(dir.path(), "two", config("ANF-SAC", "HalfCheetah-v3", 0.98, 0.0));
    let experiment = dir.path().join("experiment");
    run_of(&experiment.join("main"), "seed=0", config("SAC", "Hopper-v3", 0.9, 0.0));
    std::fs::write(experiment.join("plan.json"), "{}").unwrap();
    let out = dir.path().join("report");
    let one = dir.path().join("one");
    let inputs = [one.clone(), dir.path().join("two"), experiment, one];
    report::write_report(&inputs, &out, "x", Default::default()).unwrap();
    let cells = rows(&out.join("cells.csv"));
    let sections: Vec<(&str, &str, &str)> =
        cells.iter().map(|c| (c["section"].as_str(), c["setting"].as_str(), c["loop"].as_str())).collect();
    assert_eq!(
        sections,
        [
            ("one, two", "n_f 0.98; loop lockstep", "lockstep"),
            ("one, two", "n_f 0.98; loop lead 64", "lead 64"),
            ("experiment", "n_f 0.9", "lead 64")
        ],
        "one section of the two run folders (the one given twice counted once), one of the experiment"
    );
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert_eq!(markdown.matches("\n## ").count(), 2, "{markdown}");
    assert!(markdown.contains("| ANF-SAC | HalfCheetah-v3 | n_f 0.98, loop lockstep | lockstep |"), "{markdown}");
}

#[test]
fn curves_count_training_steps_on_their_x_axis() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("fixture");
    run(&runs, "ANF-SAC", 0, 1.0, 100, 60.0);
    let out = dir.path().join("report");
    report::write_report(std::slice::from_ref(&runs), &out, "x", Default::default()).unwrap();
    for plot in ["curves-fixture-halfcheetah-v3-n-f-0.98", "connectivity-fixture-anf-sac-halfcheetah-v3-n-f-0.98"] {
        let svg = std::fs::read_to_string(out.join(format!("plots/{plot}.svg"))).unwrap();
        assert!(svg.contains("training steps (env steps after the random phase)"), "{plot}: {svg}");
        assert!(!svg.contains("env steps<"), "{plot}");
    }
}

/// A histogram file of `features` features: feature i has bins [i, i + 1) and [i + 1, i + 3)
/// with masses `first` and 1 - `first`.
fn histogram_file(path: &Path, task: &str, policy: &str, features: usize, first: f64) {
    let features = (0..features)
        .map(|i| {
            let i = i as f64;
            noise::FeatureHistogram::new(vec![i, i + 1.0, i + 3.0], vec![first, 1.0 - first]).unwrap()
        })
        .collect();
    let recording = noise::FeatureHistograms {
        format: "anf-feature-histograms".into(),
        version: 1,
        task: task.into(),
        steps: 10_000,
        policy: policy.into(),
        features,
    };
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    recording.save(path).unwrap();
}

#[test]
fn recorded_histograms_are_drawn_per_task_trained_against_random() {
    let dir = tempfile::tempdir().unwrap();
    let folder = dir.path().join("recordings");
    histogram_file(
        &folder.join("trained/task=HalfCheetah-v3,seed=0.json"),
        "HalfCheetah-v3",
        "trained x (update 9)",
        17,
        0.25,
    );
    histogram_file(&folder.join("random/task=HalfCheetah-v3,seed=0.json"), "HalfCheetah-v3", "random", 17, 0.75);
    histogram_file(&folder.join("random/task=Humanoid-v3,seed=0.json"), "Humanoid-v3", "random", 376, 0.5);
    std::fs::write(folder.join("plan-like.json"), "{\"not\": \"a histogram\"}").unwrap();
    let out = dir.path().join("report");
    let summary = report::write_report(std::slice::from_ref(&folder), &out, "x", Default::default()).unwrap();
    assert_eq!(summary.runs, 0);
    let rows = rows(&out.join("histograms.csv"));
    assert_eq!(rows.len(), 2 * 17 * 2 + 376 * 2, "every bin of every feature of the three files");
    let bin = |task: &str, policy: &str, feature: &str, bin: &str| {
        rows.iter()
            .find(|r| r["task"] == task && r["policy"] == policy && r["feature"] == feature && r["bin"] == bin)
            .unwrap_or_else(|| panic!("{task} {policy} {feature} {bin}"))
            .clone()
    };
    let trained = bin("HalfCheetah-v3", "trained policy", "16", "1");
    assert_eq!((number(&trained, "low"), number(&trained, "high"), number(&trained, "mass")), (17.0, 19.0, 0.75));
    let random = bin("HalfCheetah-v3", "random policy", "3", "0");
    assert_eq!((number(&random, "low"), number(&random, "high"), number(&random, "mass")), (3.0, 4.0, 0.75));
    let plots = out.join("plots");
    assert_eq!(
        image_size(&plots.join("features-recordings-halfcheetah-v3.png")),
        report::plots::feature_figure_size(17),
        "17 panels"
    );
    assert_eq!(
        image_size(&plots.join("features-recordings-humanoid-v3.png")),
        report::plots::feature_figure_size(45),
        "Humanoid: its first 45 features, as the paper"
    );
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(markdown.contains("the first 45 of 376 features"), "{markdown}");
    let svg = std::fs::read_to_string(plots.join("features-recordings-halfcheetah-v3.svg")).unwrap();
    assert!(svg.contains("random policy (blue) against trained policy (orange)"), "{svg}");
    assert!(svg.contains("feature 16") && !svg.contains("feature 17"), "one panel per feature");

    // A damaged recording is an error that names it, not a file passed over.
    let damaged = folder.join("trained/task=HalfCheetah-v3,seed=0.json");
    let text = std::fs::read_to_string(&damaged).unwrap().replacen("0.25", "0.5", 1);
    std::fs::write(&damaged, text).unwrap();
    let err = report::write_report(std::slice::from_ref(&folder), &out, "x", Default::default()).unwrap_err();
    assert!(err.to_string().contains("seed=0.json") && err.to_string().contains("sum to"), "{err}");
}

/// A 1M-step run of `config` evaluated every 100k training steps up to `last`, returning
/// `base + step / divisor`.
fn long_run(dir: &Path, name: &str, config: runconfig::TrainConfig, base: f64, divisor: f64, last: u64) {
    budget_run(dir, name, config, 1_000_000, base, divisor, last);
}

/// As [`long_run`], with a budget of `steps` training steps.
fn budget_run(
    dir: &Path,
    name: &str,
    mut config: runconfig::TrainConfig,
    steps: u64,
    base: f64,
    divisor: f64,
    last: u64,
) {
    (config.train_steps, config.eval_every, config.random_steps) = (steps, 100_000, 25_000);
    let run = dir.join(name);
    std::fs::create_dir_all(&run).unwrap();
    runconfig::save(&config, &run.join("config.json")).unwrap();
    let mut eval = "train_step,env_step,update,permutation,mean_return,return_0\n".to_owned();
    for step in (0..=last).step_by(100_000) {
        let _ = writeln!(eval, "{step},{},{step},0,{r},{r}", 25_000 + step, r = base + step as f64 / divisor);
    }
    std::fs::write(run.join("eval.csv"), eval).unwrap();
}

#[test]
fn curves_of_figure_5s_settings_sit_beside_its_readings() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("full");
    let anf = || config("ANF-SAC", "HalfCheetah-v3", 0.98, 0.0);
    long_run(&runs, "anf-0", anf(), 0.0, 100.0, 1_000_000);
    long_run(&runs, "anf-1", anf(), 1000.0, 100.0, 500_000);
    long_run(&runs, "sac-0", config("SAC", "HalfCheetah-v3", 0.98, 0.0), 0.0, 200.0, 200_000);
    // A short run reaches none of the readings: no row.
    long_run(&runs, "anf-td3-0", config("ANF-TD3", "HalfCheetah-v3", 0.98, 0.0), 0.0, 100.0, 0);
    // Settings no panel of Figure 5 shows: n_f 0.9, noise mean 1, a replay ratio of 1/4.
    long_run(&runs, "td3-0", config("TD3", "HalfCheetah-v3", 0.98, 0.0), 0.0, 100.0, 1_000_000);
    long_run(&runs, "anf-09", config("ANF-SAC", "HalfCheetah-v3", 0.9, 0.0), 0.0, 100.0, 1_000_000);
    long_run(&runs, "anf-mu1", config("ANF-SAC", "HalfCheetah-v3", 0.98, 1.0), 0.0, 100.0, 1_000_000);
    let mut quarter = anf();
    quarter.replay_ratio = "1/4".parse().unwrap();
    long_run(&runs, "anf-r4", quarter, 0.0, 100.0, 1_000_000);
    let out = dir.path().join("report");
    report::write_report(std::slice::from_ref(&runs), &out, "x", Default::default()).unwrap();

    let readings = rows(&out.join("readings.csv"));
    let got: Vec<(String, String, String, String, String)> = readings
        .iter()
        .map(|r| {
            let f = |c: &str| r[c].clone();
            (f("line"), f("train_step"), f("seeds"), f("mean_return"), f("paper_return"))
        })
        .collect();
    let row = |line: &str, step: &str, seeds: &str, mean: &str, paper: &str| {
        (line.to_owned(), step.to_owned(), seeds.to_owned(), mean.to_owned(), paper.to_owned())
    };
    // ANF-SAC at 100k: (1000 + 2000) / 2; at 500k (5000 + 6000) / 2; at 1M seed 0 alone.
    // SAC stopped at 200k: its 500k and 1M are not reached. The readings: the paper's Figure 5
    // measured on its pixels (ANF-SAC 5,550 / 8,250 / 9,400, SAC 3,400 / 5,500 / 6,200,
    // TD3 3,500 / 4,900 / 5,150).
    assert_eq!(
        got,
        vec![
            row("ANF-SAC", "100000", "2", "1500", "5550"),
            row("ANF-SAC", "500000", "2", "5500", "8250"),
            row("ANF-SAC", "1000000", "1", "10000", "9400"),
            row("SAC", "100000", "1", "500", "3400"),
            row("SAC", "500000", "", "", "5500"),
            row("SAC", "1000000", "", "", "6200"),
            row("TD3", "100000", "1", "1000", "3500"),
            row("TD3", "500000", "1", "5000", "4900"),
            row("TD3", "1000000", "1", "10000", "5150"),
        ],
        "only Figure 5's settings, each reading once"
    );
    assert!(readings.iter().all(|r| r["paper_source"] == "Figure 5"));
    // Two seeds 1000 apart: s = 707.1, s / sqrt(2) = 500, t(0.975, 1) = 12.7062.
    let low: f64 = readings[0]["ci95_low"].parse().unwrap();
    assert!((low - (1500.0 - 12.7062 * 500.0)).abs() < 0.1, "{low}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("the centre of the mean line"), "the report says how the figure was read");
    assert!(md.contains("| SAC | 500000 | not reached |  | 5500 (Figure 5) |"), "{md}");
    let svg = std::fs::read_to_string(out.join("plots/curves-full-halfcheetah-v3-n-f-0.98-mu-0-r-1.svg"))
        .unwrap_or_else(|e| panic!("{e}: {:?}", std::fs::read_dir(out.join("plots")).unwrap().collect::<Vec<_>>()));
    assert!(svg.contains("the paper&apos;s Figure 5") || svg.contains("the paper's Figure 5"), "a legend entry");
}

/// Runs that differ in how they ran (lockstep or a lead) are lines of one panel, as learners
/// are; a run of 100k steps is set beside the paper's reading at 100k only, and the paper's
/// crosses are drawn once for the two lines of one algorithm.
#[test]
fn loops_are_lines_of_one_panel_and_readings_stop_at_the_budget() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("loops");
    let lead = config("ANF-SAC", "HalfCheetah-v3", 0.98, 0.0);
    let mut lockstep = lead.clone();
    lockstep.system.sync = runconfig::SyncMode::Lockstep;
    budget_run(&runs, "lead-0", lead, 100_000, 0.0, 100.0, 100_000);
    budget_run(&runs, "lockstep-0", lockstep, 100_000, 500.0, 100.0, 100_000);
    let out = dir.path().join("report");
    report::write_report(std::slice::from_ref(&runs), &out, "x", Default::default()).unwrap();

    assert_eq!(
        panel_lines(&out),
        [
            ["HalfCheetah-v3; n_f 0.98", "ANF-SAC (loop lead 64)"],
            ["HalfCheetah-v3; n_f 0.98", "ANF-SAC (loop lockstep)"]
        ]
    );
    // At 100k: 0 + 100000 / 100 and 500 + 1000; the paper's ANF-SAC reads 5,550 there. No
    // rows at 500k or 1M, which no 100k run reaches.
    let readings = rows(&out.join("readings.csv"));
    let got: Vec<(&str, &str, &str)> =
        readings.iter().map(|r| (r["line"].as_str(), r["train_step"].as_str(), r["mean_return"].as_str())).collect();
    assert_eq!(got, [("ANF-SAC (loop lead 64)", "100000", "1000"), ("ANF-SAC (loop lockstep)", "100000", "1500")]);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(!md.contains("not reached"), "{md}");
    let svg = std::fs::read_to_string(out.join("plots/curves-loops-halfcheetah-v3-n-f-0.98.svg"))
        .unwrap_or_else(|e| panic!("{e}: {:?}", std::fs::read_dir(out.join("plots")).unwrap().collect::<Vec<_>>()));
    let legend = |text: &str| svg.matches(text).count();
    assert_eq!(legend("ANF-SAC (loop lockstep) (1 seed)"), 1, "{svg}");
    assert_eq!(
        legend("the paper&apos;s Figure 5") + legend("the paper's Figure 5"),
        1,
        "one legend entry for the crosses"
    );
}

#[test]
fn each_run_says_its_learners_wall_time_rate_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("clocked");
    run(&runs, "ANF-SAC", 0, 1.0, 100, 60.0);
    run(&runs, "SAC", 0, 0.0, 50, 0.0);
    // ANF-SAC: 2,000 updates by 25 s of the learner's clock, launched three times.
    let anf = runs.join("ANF-SAC-0");
    std::fs::write(anf.join("metrics.csv"), "env_step,update,wall_seconds\n2000,1000,10\n3000,2000,25\n").unwrap();
    let mut state = runconfig::RunState::new("r1", 100, 1);
    state.resume("r2", 200, 1);
    state.resume("r3", 300, 1);
    state.save(&anf).unwrap();
    let out = dir.path().join("report");
    report::write_report(std::slice::from_ref(&runs), &out, "x", Default::default()).unwrap();

    let rows = rows(&out.join("runs.csv"));
    let anf = rows.iter().find(|r| r["algorithm"] == "ANF-SAC").unwrap();
    assert_eq!((anf["updates"].as_str(), anf["wall_seconds"].as_str()), ("2000", "25"));
    assert!((number(anf, "updates_per_second") - 80.0).abs() < 1e-9, "2000 / 25");
    assert_eq!(anf["resumes"], "2", "three launches");
    // SAC has neither file (a copied folder): no clock, and no count of resumes rather than 0.
    let sac = rows.iter().find(|r| r["algorithm"] == "SAC").unwrap();
    assert_eq!((sac["updates"].as_str(), sac["updates_per_second"].as_str(), sac["resumes"].as_str()), ("", "", ""));
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    // Headline of ANF-SAC: (1 + 90 + 1 + 100) / 2.
    assert!(md.contains("| `ANF-SAC-0` | 96.0 | 0.01 h | 80.0 | 2 |"), "{md}");
    assert!(md.contains("| `SAC-0` | not finished |  |  |  |"), "{md}");
}

//! The paper's tables written from run directories: `report.md` and `report.json`, one table
//! per game in the paper's layout with the paper's figures beside gbac's, and a curve figure
//! per row.
//!
//! A row is a game, a model and its input: a glimpse (`3p x 40`), the full frame
//! (`full 210x160 frame`) or the resized one (`resized 84x84`). Its gbac figures are the mean
//! +- std over the row's **finished, tested** runs (those that trained their whole plan and
//! have a `results.json`); any other run is a row of its own, marked unfinished or not
//! tested, and never averaged in. A run without `results.json` (still training, or never
//! tested) is read from its latest checkpoint: its steps and best training average.
//!
//! Runs share a row only when they share their settings: everything in `experiment.json`
//! but the seed and what changes how a run computes, not what it learns (its device, update
//! shards, act parts and test episodes). Runs of one model and input with other settings
//! (another plan, no KL stop, another learning rate) are rows of their own, each named by
//! the settings that differ (`total_timesteps 300000, target_kl none`), so that a mean never
//! mixes two settings.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::report::{
    draw_legend, font, format_steps, line_key, moving_average, pe, read_episodes, return_chart,
};
use super::results::{RESULTS_FILE, Results, mean_std};
use super::{Experiment, Result};
use gbac_ppo::{Checkpoint, RunDir};

/// The paper's figures, from its text (`src/experiment/paper-tables.json`).
const PAPER_TABLES: &str = include_str!("paper-tables.json");

/// One row of the paper's tables: mean and std over its three runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperRow {
    /// Model name, as gbac names it (`gbac`, `ppo`, `ppo-lstm`, `ppo-random`).
    pub algo: String,
    /// `full frame` or `resized 84x84`, for models without glimpses.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    /// Glimpse patches.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patches: Option<usize>,
    /// Glimpse size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub glimpse: Option<usize>,
    /// Max. train avg.: mean, std.
    pub max_train_avg: [f64; 2],
    /// Test avg.: mean, std.
    pub test: [f64; 2],
}

/// One game's table of the paper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PaperGame {
    /// gbac's game name (`pong`, ...).
    pub game: String,
    /// The paper's environment id.
    pub env_id: String,
    /// The paper's training steps per run.
    pub steps: u64,
    /// Its rows, in the paper's order.
    pub rows: Vec<PaperRow>,
}

#[derive(Deserialize)]
struct PaperFile {
    games: Vec<PaperGame>,
}

/// The paper's tables (Pong, SpaceInvaders, CarRacing, with the resized-frame rows of PPO
/// and PPO+LSTM).
///
/// ```
/// let pong = gbac::experiment::report::paper_tables()
///     .iter()
///     .find(|g| g.game == "pong")
///     .unwrap();
/// assert_eq!(pong.steps, 15_000_000);
/// let gbac = pong.rows.iter().find(|r| r.algo == "gbac" && r.patches == Some(3)).unwrap();
/// assert_eq!(gbac.test, [19.82, 0.88]);
/// ```
pub fn paper_tables() -> &'static [PaperGame] {
    static TABLES: OnceLock<Vec<PaperGame>> = OnceLock::new();
    TABLES.get_or_init(|| {
        serde_json::from_str::<PaperFile>(PAPER_TABLES)
            .expect("paper-tables.json is valid (tested)")
            .games
    })
}

/// What a row's model reads.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Input {
    Glimpse { patches: usize, size: usize },
    Full { height: usize, width: usize },
    Resized { height: usize, width: usize },
}

impl Input {
    fn of(exp: &Experiment) -> Self {
        let frame = exp.game.frame(exp.resize);
        match exp.algo.has_glimpse() {
            true => Self::Glimpse {
                patches: exp.patches,
                size: exp.glimpse,
            },
            false if exp.resize => Self::Resized {
                height: frame.height,
                width: frame.width,
            },
            false => Self::Full {
                height: frame.height,
                width: frame.width,
            },
        }
    }

    fn name(&self) -> String {
        match self {
            Self::Glimpse { patches, size } => format!("{patches}p x {size}"),
            Self::Full { height, width } => format!("full {height}x{width} frame"),
            Self::Resized { height, width } => format!("resized {height}x{width}"),
        }
    }

    fn slug(&self) -> String {
        match self {
            Self::Glimpse { patches, size } => format!("{patches}px{size}"),
            Self::Full { .. } => "full".into(),
            Self::Resized { height, width } => format!("{height}x{width}"),
        }
    }

    fn matches(&self, row: &PaperRow) -> bool {
        match self {
            Self::Glimpse { patches, size } => {
                row.patches == Some(*patches) && row.glimpse == Some(*size)
            }
            Self::Full { .. } => row.input.as_deref() == Some("full frame"),
            Self::Resized { height, width } => {
                row.input.as_deref() == Some(format!("resized {height}x{width}").as_str())
            }
        }
    }

    fn of_paper(row: &PaperRow, full: (usize, usize)) -> Self {
        match (row.patches, row.glimpse, row.input.as_deref()) {
            (Some(patches), Some(size), _) => Self::Glimpse { patches, size },
            (_, _, Some("full frame")) | (_, _, None) => Self::Full {
                height: full.0,
                width: full.1,
            },
            (_, _, Some(_)) => Self::Resized {
                height: 84,
                width: 84,
            },
        }
    }
}

/// Fields of `experiment.json` (dotted paths) that change how a run computes, not what it
/// learns, and so do not part runs into rows: the seed (a row is over seeds), the device,
/// the update's shards and the rollout's act parts (the same algorithm; at most the last
/// bits differ) and the test's episode count (each run's own is in its results).
const NOT_SETTINGS: [&str; 5] = [
    "train.seed",
    "device",
    "eval_episodes",
    "train.update_shards",
    "train.act_parts",
];

/// A run's settings, what parts runs into rows: its [`Experiment::fields`] without
/// [`NOT_SETTINGS`], each value as its JSON text (so that settings compare and order).
type Settings = BTreeMap<String, String>;

fn settings_of(exp: &Experiment) -> Settings {
    exp.fields()
        .into_iter()
        .filter(|(path, _)| !NOT_SETTINGS.contains(&path.as_str()))
        .map(|(path, value)| (path, value.to_string()))
        .collect()
}

/// Names each of `settings` (one model and input's distinct settings) by the fields in which
/// they differ, `name value` joined by commas (`train.` left off, `null` as `none`); `None`
/// for all when there is only one.
fn settings_labels(settings: &[&Settings]) -> Vec<Option<String>> {
    if settings.len() < 2 {
        return vec![None; settings.len()];
    }
    let keys: std::collections::BTreeSet<&String> =
        settings.iter().flat_map(|s| s.keys()).collect();
    let differ: Vec<&String> = keys
        .into_iter()
        .filter(|k| settings.iter().any(|s| s.get(*k) != settings[0].get(*k)))
        .collect();
    settings
        .iter()
        .map(|s| {
            let parts: Vec<String> = differ
                .iter()
                .map(|k| {
                    let value = match s.get(*k).map(String::as_str) {
                        None | Some("null") => "none".to_string(),
                        Some(json) => serde_json::from_str::<String>(json)
                            .unwrap_or_else(|_| json.to_string()),
                    };
                    format!("{} {value}", k.strip_prefix("train.").unwrap_or(k))
                })
                .collect();
            Some(parts.join(", "))
        })
        .collect()
}

/// The paper's order of models: PPO, PPO+LSTM, GBAC, PPO Random.
fn algo_rank(algo: &str) -> usize {
    ["ppo", "ppo-lstm", "gbac", "ppo-random"]
        .iter()
        .position(|a| *a == algo)
        .unwrap_or(4)
}

fn model_name(algo: &str) -> &str {
    match algo {
        "gbac" => "GBAC",
        "ppo" => "PPO",
        "ppo-lstm" => "PPO+LSTM",
        "ppo-random" => "PPO Random",
        other => other,
    }
}

/// One run directory as the report reads it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRow {
    /// Its directory.
    pub dir: PathBuf,
    /// Its seed.
    pub seed: u64,
    /// Environment steps trained.
    pub steps: u64,
    /// Steps its plan trains (its learning rates anneal over them).
    pub planned_steps: u64,
    /// Whether it trained its whole plan.
    pub finished: bool,
    /// Best 100-episode training average.
    pub max_train_avg: Option<f64>,
    /// Test: mean and std over its test episodes (none: not tested, no `results.json`).
    pub test: Option<[f64; 2]>,
    /// Test episodes.
    pub test_episodes: usize,
    /// Which checkpoint was tested.
    pub checkpoint: Option<String>,
    /// Training environment steps per second.
    pub steps_per_s: f64,
    /// Pixels the model reads per step.
    pub pixels_per_step: usize,
    /// Parameters of the model (known once tested).
    pub parameters: Option<usize>,
    /// Which CPU trained which steps, from its `starts.jsonl` (empty where the run has none).
    pub trained_on: Vec<super::starts::Segment>,
}

impl RunRow {
    /// Whether the row's mean takes this run: it trained its whole plan and was tested.
    pub fn averaged(&self) -> bool {
        self.finished && self.test.is_some()
    }

    /// What keeps the run out of its row's mean (empty when nothing does).
    pub fn status(&self) -> &'static str {
        match (self.finished, self.test.is_some()) {
            (true, true) => "",
            (false, true) => "unfinished",
            (true, false) => "not tested",
            (false, false) => "unfinished, not tested",
        }
    }
}

/// The mean and std over a row's finished, tested runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OverRuns {
    /// How many finished, tested runs.
    pub runs: usize,
    /// Their seeds.
    pub seeds: Vec<u64>,
    /// Max. train avg.: mean, std over runs.
    pub max_train_avg: Option<[f64; 2]>,
    /// Test avg.: mean, std over runs of each run's test mean.
    pub test: [f64; 2],
}

/// One row of a game's table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TableRow {
    /// Model name (`gbac`, ...).
    pub algo: String,
    /// Its input, as the table names it (`3p x 40`, `full 210x160 frame`, `resized 84x84`).
    pub input: String,
    /// The paper's figures, where the paper has this row.
    pub paper: Option<PaperRow>,
    /// gbac's finished, tested runs, averaged (none: no run has finished its plan and been
    /// tested).
    pub gbac: Option<OverRuns>,
    /// Every run of the row, finished or not.
    pub runs: Vec<RunRow>,
    /// The curve figure's file, beside the report.
    pub curve: Option<String>,
    /// The first run's glimpse heatmap and test-episode GIF, copied beside the report.
    pub pictures: Vec<String>,
    /// What sets this row's runs apart from the other rows of its model and input, the
    /// differing settings as `name value` (`total_timesteps 300000, target_kl none`); none
    /// when the model and input have one setting.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settings: Option<String>,
    /// The input's (and settings') part of file names.
    #[serde(skip)]
    slug: String,
}

/// One game's table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GameTable {
    /// Game name.
    pub game: String,
    /// Environment id of its runs.
    pub env_id: String,
    /// The paper's steps per run, where the paper has the game.
    pub paper_steps: Option<u64>,
    /// Rows: the paper's, in its order, then gbac's rows the paper does not have.
    pub rows: Vec<TableRow>,
}

/// The whole report, as `report.json` holds it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// One table per game with runs.
    pub games: Vec<GameTable>,
    /// Directories left out, each with why.
    pub skipped: Vec<String>,
}

/// A run directory read: its game, env id, model, input, settings, full frame and row.
struct Loaded {
    game: String,
    env_id: String,
    algo: String,
    input: Input,
    settings: Settings,
    full: (usize, usize),
    row: RunRow,
}

fn run_row(dir: &Path) -> Result<Loaded> {
    let exp = Experiment::load(dir)?;
    let full = exp.game.frame(false);
    let planned_steps = exp.train.steps_to_train();
    // (steps, best training average, test, test episodes, checkpoint, speed, parameters)
    let (steps, max_train_avg, test, test_episodes, checkpoint, steps_per_s, parameters) =
        if dir.join(RESULTS_FILE).is_file() {
            let r = Results::load(dir)?;
            (
                r.steps,
                r.train_max_avg,
                Some([r.test_mean, r.test_std]),
                r.test_episodes,
                Some(r.checkpoint),
                r.steps_per_s,
                Some(r.parameters),
            )
        } else {
            // Still training, or never tested: where its latest checkpoint stands.
            let meta = Checkpoint::load_meta(&RunDir::new(dir).latest()).map_err(|e| {
                format!(
                    "no {RESULTS_FILE} and no readable latest checkpoint ({e}); train it \
                     (`--run-dir {} --resume`) or test it (`eval --run-dir {}`)",
                    dir.display(),
                    dir.display()
                )
            })?;
            let speed = meta.global_step as f64 / meta.elapsed_s.max(1e-9);
            (
                meta.global_step,
                meta.best_avg_return,
                None,
                0,
                None,
                speed,
                None,
            )
        };
    let row = RunRow {
        dir: dir.to_path_buf(),
        seed: exp.train.seed,
        steps,
        planned_steps,
        finished: steps >= planned_steps,
        max_train_avg,
        test,
        test_episodes,
        checkpoint,
        steps_per_s,
        pixels_per_step: exp.pixels_per_step(),
        parameters,
        trained_on: super::starts::segments(&super::starts::read(dir)?, steps),
    };
    Ok(Loaded {
        game: exp.game_name(),
        env_id: exp.env_id().into(),
        algo: exp.algo.name().into(),
        input: Input::of(&exp),
        settings: settings_of(&exp),
        full: (full.height, full.width),
        row,
    })
}

fn over_runs(runs: &[&RunRow]) -> Option<OverRuns> {
    if runs.is_empty() {
        return None;
    }
    let tests: Vec<f64> = runs.iter().filter_map(|r| r.test.map(|t| t[0])).collect();
    let trains: Vec<f64> = runs.iter().filter_map(|r| r.max_train_avg).collect();
    let (tm, ts) = mean_std(&tests);
    Some(OverRuns {
        runs: runs.len(),
        seeds: runs.iter().map(|r| r.seed).collect(),
        max_train_avg: (trains.len() == runs.len()).then(|| {
            let (m, s) = mean_std(&trains);
            [m, s]
        }),
        test: [tm, ts],
    })
}

/// Groups run directories into the games' tables (no pictures).
///
/// # Errors
/// None of `dirs` is a run (an `experiment.json` with a `results.json` or a checkpoint).
pub fn build_report(dirs: &[PathBuf]) -> Result<Report> {
    let mut skipped = Vec::new();
    // (model's rank, model, input) -> settings -> runs
    type Rows = BTreeMap<(usize, String, Input), BTreeMap<Settings, Vec<RunRow>>>;
    // game -> (env id, full frame, rows)
    let mut games: BTreeMap<String, (String, (usize, usize), Rows)> = BTreeMap::new();
    for dir in dirs {
        match run_row(dir) {
            Ok(l) => games
                .entry(l.game)
                .or_insert_with(|| (l.env_id, l.full, Rows::new()))
                .2
                .entry((algo_rank(&l.algo), l.algo, l.input))
                .or_default()
                .entry(l.settings)
                .or_default()
                .push(l.row),
            Err(e) => skipped.push(format!("`{}`: {e}", dir.display())),
        }
    }
    if games.is_empty() {
        return Err(format!(
            "none of the {} directories is a run with results.json or a checkpoint",
            dirs.len()
        )
        .into());
    }
    // A row per setting of a model and input, each named by what differs among them.
    fn rows_of(
        algo: &str,
        input: &Input,
        paper: Option<&PaperRow>,
        by_settings: BTreeMap<Settings, Vec<RunRow>>,
    ) -> Vec<TableRow> {
        let labels = settings_labels(&by_settings.keys().collect::<Vec<_>>());
        by_settings
            .into_values()
            .zip(labels)
            .map(|(runs, label)| table_row(algo, input, label, paper.cloned(), runs))
            .collect()
    }
    let mut tables = Vec::new();
    for (game, (env_id, full, mut rows)) in games {
        let paper = paper_tables().iter().find(|p| p.game == game);
        let mut table = Vec::new();
        // The paper's rows first, in its order, with gbac's runs where there are some (a
        // row per setting).
        if let Some(paper) = paper {
            for p in &paper.rows {
                let key = rows
                    .keys()
                    .find(|(_, algo, input)| *algo == p.algo && input.matches(p))
                    .cloned();
                match key.and_then(|k| rows.remove(&k).map(|runs| (k, runs))) {
                    Some(((_, algo, input), runs)) => {
                        table.extend(rows_of(&algo, &input, Some(p), runs));
                    }
                    None => {
                        let input = Input::of_paper(p, full);
                        table.push(table_row(
                            &p.algo,
                            &input,
                            None,
                            Some(p.clone()),
                            Vec::new(),
                        ));
                    }
                }
            }
        }
        for ((_, algo, input), runs) in rows {
            table.extend(rows_of(&algo, &input, None, runs));
        }
        tables.push(GameTable {
            game,
            env_id,
            paper_steps: paper.map(|p| p.steps),
            rows: table,
        });
    }
    Ok(Report {
        games: tables,
        skipped,
    })
}

fn table_row(
    algo: &str,
    input: &Input,
    settings: Option<String>,
    paper: Option<PaperRow>,
    mut runs: Vec<RunRow>,
) -> TableRow {
    runs.sort_by_key(|r| (r.seed, r.dir.clone()));
    let averaged: Vec<&RunRow> = runs.iter().filter(|r| r.averaged()).collect();
    // The settings' words, as a file name can hold them.
    let slug = match &settings {
        Some(s) => {
            let words: Vec<&str> = s
                .split(|c: char| !(c.is_ascii_alphanumeric() || c == '.' || c == '_'))
                .filter(|w| !w.is_empty())
                .collect();
            format!("{}-{}", input.slug(), words.join("-"))
        }
        None => input.slug(),
    };
    TableRow {
        algo: algo.into(),
        input: input.name(),
        paper,
        gbac: over_runs(&averaged),
        runs,
        curve: None,
        pictures: Vec::new(),
        settings,
        slug,
    }
}

fn pm(v: [f64; 2]) -> String {
    format!("{:+.2} +- {:.2}", v[0], v[1])
}

fn paper_pm(v: [f64; 2]) -> String {
    format!("{:.2} +- {:.2}", v[0], v[1])
}

fn steps_name(steps: u64) -> String {
    format_steps(steps as f64)
}

/// A row's model, input and settings (where they part it from others), as headings name it.
fn row_title(row: &TableRow) -> String {
    match &row.settings {
        Some(settings) => format!("{}, {} ({settings})", model_name(&row.algo), row.input),
        None => format!("{}, {}", model_name(&row.algo), row.input),
    }
}

/// The markdown of one game's table and its runs.
fn game_markdown(t: &GameTable) -> String {
    let mut md = String::new();
    let budget = t.paper_steps.map_or(String::new(), |s| {
        format!(" (the paper: {} steps)", steps_name(s))
    });
    let _ = writeln!(md, "## {} (`{}`){budget}\n", t.game, t.env_id);
    md += "| model | input | paper: max train avg. | paper: test | gbac: runs, steps | gbac: max train avg. | gbac: test |\n";
    md += "|---|---|---:|---:|---|---:|---:|\n";
    for row in &t.rows {
        let (pt, pe) = row.paper.as_ref().map_or(("-".into(), "-".into()), |p| {
            (paper_pm(p.max_train_avg), paper_pm(p.test))
        });
        let mut model = model_name(&row.algo).to_string();
        if let Some(settings) = &row.settings {
            let _ = write!(model, ", {settings}");
        }
        if row.paper.is_none() {
            model += " (not in the paper)";
        }
        match &row.gbac {
            Some(g) => {
                let steps: Vec<u64> = row
                    .runs
                    .iter()
                    .filter(|r| r.averaged())
                    .map(|r| r.steps)
                    .collect();
                let steps = if steps.iter().all(|s| *s == steps[0]) {
                    steps_name(steps[0])
                } else {
                    steps
                        .iter()
                        .map(|s| steps_name(*s))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let seeds = g
                    .seeds
                    .iter()
                    .map(u64::to_string)
                    .collect::<Vec<_>>()
                    .join(", ");
                let runs = format!(
                    "{} run{} (seed{} {seeds}), {steps}",
                    g.runs,
                    if g.runs == 1 { "" } else { "s" },
                    if g.runs == 1 { "" } else { "s" },
                );
                // One run: its spread is over its test episodes, not over runs.
                let test = match g.runs {
                    1 => format!(
                        "{} (over episodes)",
                        row.runs
                            .iter()
                            .find(|r| r.averaged())
                            .and_then(|r| r.test)
                            .map_or("-".into(), pm)
                    ),
                    _ => pm(g.test),
                };
                let train = match (g.max_train_avg, g.runs) {
                    (Some(v), 1) => format!("{:+.2}", v[0]),
                    (Some(v), _) => pm(v),
                    (None, _) => "-".into(),
                };
                let _ = writeln!(
                    md,
                    "| {model} | {} | {pt} | {pe} | {runs} | {train} | {test} |",
                    row.input
                );
            }
            None if row.runs.is_empty() => {
                let _ = writeln!(
                    md,
                    "| {model} | {} | {pt} | {pe} | none | - | - |",
                    row.input
                );
            }
            None => {
                let _ = writeln!(
                    md,
                    "| {model} | {} | {pt} | {pe} | none finished and tested | - | - |",
                    row.input
                );
            }
        }
        for r in row.runs.iter().filter(|r| !r.averaged()) {
            let steps = if r.finished {
                steps_name(r.steps)
            } else {
                format!(
                    "{} of its {} plan",
                    steps_name(r.steps),
                    steps_name(r.planned_steps)
                )
            };
            let _ = writeln!(
                md,
                "| {model}, seed {} **({})** | {} | - | - | 1 run, {steps} | {} | {} |",
                r.seed,
                r.status(),
                row.input,
                r.max_train_avg.map_or("-".into(), |v| format!("{v:+.2}")),
                r.test.map_or("not tested".into(), |t| format!(
                    "{} (over episodes)",
                    pm(t)
                )),
            );
        }
    }
    md += "\ngbac's figures: the mean +- std over the row's finished, tested runs (those that trained their whole plan and were tested; a single run's spread is over its test episodes); any other run is a row of its own, marked unfinished or not tested, never averaged in. Max train avg.: the best 100-episode training average; test: 100 episodes of that checkpoint. Trained on: the CPU that trained each span of steps, from the run's `starts.jsonl` (a run repeats exactly only on one kind of CPU; `-` where the run predates the file).\n\n";
    md += "| run | row | seed | steps / plan | max train avg. | test | checkpoint | steps/s | pixels / step | parameters | trained on |\n";
    md += "|---|---|---:|---|---:|---:|---|---:|---:|---:|---|\n";
    for row in &t.rows {
        let title = row_title(row);
        for r in &row.runs {
            let name = r
                .dir
                .file_name()
                .map_or("?".into(), |n| n.to_string_lossy());
            let _ = writeln!(
                md,
                "| `{name}` | {title} | {} | {} / {}{} | {} | {} | {} | {:.0} | {} | {} | {} |",
                r.seed,
                steps_name(r.steps),
                steps_name(r.planned_steps),
                if r.finished { "" } else { " (unfinished)" },
                r.max_train_avg.map_or("-".into(), |v| format!("{v:+.2}")),
                r.test.map_or("not tested".into(), pm),
                r.checkpoint.as_deref().unwrap_or("-"),
                r.steps_per_s,
                r.pixels_per_step,
                r.parameters.map_or("-".into(), |p| p.to_string()),
                if r.trained_on.is_empty() {
                    "-".into()
                } else {
                    super::starts::describe(&r.trained_on)
                }
            );
        }
    }
    md += "\n";
    for row in &t.rows {
        if let Some(curve) = &row.curve {
            let _ = writeln!(md, "### {}\n\n![learning curve]({curve})\n", row_title(row));
            for picture in &row.pictures {
                let what = if picture.ends_with(".gif") {
                    "test episode"
                } else {
                    "glimpse heatmap"
                };
                let _ = writeln!(md, "![{what}, seed {}]({picture})\n", row.runs[0].seed);
            }
        }
    }
    md
}

/// A row's curve: the mean 100-episode average over its finished, tested runs against steps
/// (over the runs that reached each step), their min-max band, each other run as a thin
/// line, and the paper's final test figure as a dashed line.
fn row_curve(title: &str, row: &TableRow, out: &Path) -> Result<()> {
    font()?;
    struct Curve<'a> {
        run: &'a RunRow,
        average: Vec<(f64, f64)>,
    }
    let averages: Vec<Curve> = row
        .runs
        .iter()
        .map(|r| Curve {
            run: r,
            average: moving_average(&read_episodes(&r.dir).unwrap_or_default()),
        })
        .collect();
    let x_max = row
        .runs
        .iter()
        .map(|r| r.steps.max(r.planned_steps))
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let finished: Vec<_> = averages.iter().filter(|a| a.run.averaged()).collect();
    const POINTS: usize = 200;
    let mut band = Vec::new();
    for k in 0..=POINTS {
        let x = x_max * k as f64 / POINTS as f64;
        let values: Vec<f64> = finished
            .iter()
            .filter(|a| x <= a.run.steps as f64)
            .filter_map(|a| {
                a.average
                    .iter()
                    .take_while(|p| p.0 <= x)
                    .last()
                    .map(|p| p.1)
            })
            .collect();
        if !values.is_empty() {
            let mean = values.iter().sum::<f64>() / values.len() as f64;
            let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            band.push((x, mean, lo, hi));
        }
    }
    let mut ys: Vec<f64> = band.iter().flat_map(|b| [b.2, b.3]).collect();
    ys.extend(
        averages
            .iter()
            .filter(|a| !a.run.averaged())
            .flat_map(|a| a.average.iter().map(|p| p.1)),
    );
    if let Some(p) = &row.paper {
        ys.push(p.test[0]);
    }
    let y_range = ys
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
            (lo.min(*y), hi.max(*y))
        });
    let root = BitMapBackend::new(out, (900, 540)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| pe(out, e))?;
    let mut chart = return_chart(
        &root,
        out,
        (title, 18),
        x_max,
        y_range,
        0.5,
        "100-episode average return",
    )?;
    let blue = RGBColor(31, 119, 180);
    if !band.is_empty() {
        let mut outline: Vec<(f64, f64)> = band.iter().map(|b| (b.0, b.3)).collect();
        outline.extend(band.iter().rev().map(|b| (b.0, b.2)));
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline,
                blue.mix(0.2).filled(),
            )))
            .map_err(|e| pe(out, e))?
            .label(format!(
                "min-max of {} finished, tested run{}",
                finished.len(),
                if finished.len() == 1 { "" } else { "s" }
            ))
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 20, y + 5)], blue.mix(0.2).filled())
            });
        chart
            .draw_series(LineSeries::new(
                band.iter().map(|b| (b.0, b.1)),
                blue.stroke_width(2),
            ))
            .map_err(|e| pe(out, e))?
            .label("mean over the runs that reached the step")
            .legend(move |(x, y)| line_key(x, y, blue.to_rgba(), 2));
    }
    for (k, a) in averages.iter().filter(|a| !a.run.averaged()).enumerate() {
        let color = Palette99::pick(k + 3).to_rgba();
        chart
            .draw_series(LineSeries::new(
                a.average.iter().copied(),
                color.stroke_width(1),
            ))
            .map_err(|e| pe(out, e))?
            .label(format!(
                "seed {} ({}, {})",
                a.run.seed,
                a.run.status(),
                format_steps(a.run.steps as f64)
            ))
            .legend(move |(x, y)| line_key(x, y, color, 1));
    }
    if let Some(p) = &row.paper {
        let red = RGBColor(200, 30, 30);
        let y = p.test[0];
        let dashes = (0..60).step_by(2).map(move |i| {
            let (a, b) = (x_max * i as f64 / 60.0, x_max * (i + 1) as f64 / 60.0);
            PathElement::new(vec![(a, y), (b, y)], red.stroke_width(2))
        });
        chart
            .draw_series(dashes)
            .map_err(|e| pe(out, e))?
            .label(format!("the paper's test avg. {:.2}", p.test[0]))
            .legend(move |(x, y)| line_key(x, y, red.to_rgba(), 2));
    }
    draw_legend(&mut chart, out, 14, SeriesLabelPosition::LowerRight)?;
    root.present().map_err(|e| pe(out, e))?;
    Ok(())
}

/// Writes `report.md`, `report.json` and a curve figure per row with runs into `out` from
/// the run directories `dirs` (each with `experiment.json`, and `results.json` once tested,
/// else a checkpoint): one table per game in the paper's layout, the paper's figures beside
/// gbac's (mean +- std over each row's finished, tested runs), other runs marked in rows of
/// their own, then every run with its steps, plan and speed. Returns the markdown's path.
///
/// # Errors
/// No run among `dirs`; file or drawing errors.
pub fn write_report(dirs: &[PathBuf], out: &Path) -> Result<PathBuf> {
    std::fs::create_dir_all(out).map_err(|e| format!("cannot create {}: {e}", out.display()))?;
    let mut report = build_report(dirs)?;
    let mut md = String::from("# gbac report\n\n");
    for t in &mut report.games {
        for row in &mut t.rows {
            if row.runs.is_empty() {
                continue;
            }
            let file = format!("{}-{}-{}-curve.png", t.game, row.algo, row.slug);
            let title = format!("{}: {}", t.game, row_title(row));
            row_curve(&title, row, &out.join(&file))?;
            row.curve = Some(file);
            let first = &row.runs[0];
            for picture in ["heatmap.png", "episode.gif"] {
                let src = first.dir.join(picture);
                if src.is_file() {
                    let name = format!(
                        "{}-{}-{}-s{}-{picture}",
                        t.game, row.algo, row.slug, first.seed
                    );
                    std::fs::copy(&src, out.join(&name))
                        .map_err(|e| format!("{}: {e}", src.display()))?;
                    row.pictures.push(name);
                }
            }
        }
        md += &game_markdown(t);
    }
    if !report.skipped.is_empty() {
        md += "## Skipped\n\n";
        for s in &report.skipped {
            let _ = writeln!(md, "- {s}");
        }
        md += "\n";
    }
    let json = out.join("report.json");
    std::fs::write(&json, serde_json::to_vec_pretty(&report)?)
        .map_err(|e| format!("cannot write {}: {e}", json.display()))?;
    let path = out.join("report.md");
    std::fs::write(&path, md).map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    Ok(path)
}

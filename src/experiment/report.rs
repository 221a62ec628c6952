//! Pictures and tables of runs: learning curves, glimpse heatmaps, test-episode GIFs with
//! the patch boxes, and a Markdown report over many run directories.

use std::path::Path;
use std::sync::OnceLock;

use gbac_glimpse::{FrameShape, Retina, RetinaConfig};
use gbac_ppo::{EpisodeRecord, Metrics, RunDir};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;

use super::{Experiment, Result};

/// What a test episode showed: env 0's frames (its newest gray plane) and where it looked.
#[derive(Debug, Clone)]
pub struct Recording {
    frame: FrameShape,
    channels: usize,
    frames: Vec<u8>,
    locations: Vec<Option<[f32; 2]>>,
}

impl Recording {
    /// An empty recording of `frame`-shaped frames taken from observations of `channels`
    /// channels (stacked frames keep their newest).
    pub fn new(frame: FrameShape, channels: usize) -> Self {
        Self {
            frame,
            channels,
            frames: Vec::new(),
            locations: Vec::new(),
        }
    }

    /// Adds one step: the observation and where it was glimpsed.
    pub fn push(&mut self, observation: &[u8], location: Option<[f32; 2]>) {
        let keep = self.frame.len();
        let start = observation.len() - keep.min(observation.len());
        debug_assert_eq!(
            observation.len(),
            self.channels * self.frame.height * self.frame.width
        );
        self.frames.extend_from_slice(&observation[start..]);
        self.locations.push(location);
    }

    /// Steps recorded.
    pub fn len(&self) -> usize {
        self.locations.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.locations.is_empty()
    }

    fn frame_at(&self, t: usize) -> &[u8] {
        let len = self.frame.len();
        &self.frames[t * len..(t + 1) * len]
    }
}

pub(super) fn font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            include_bytes!("../../assets/fonts/DejaVuSans.ttf"),
        )
        .map_err(|_| "the embedded font does not load".to_owned())
    })
    .clone()?;
    Ok(())
}

pub(super) fn pe(path: &Path, e: impl std::fmt::Debug) -> super::Error {
    format!("cannot draw {}: {e:?}", path.display()).into()
}

/// Reads a run's `episodes.jsonl`; lines that do not parse (a line a crash cut short) are
/// skipped, and a warning on stderr says how many.
pub fn read_episodes(dir: &Path) -> Result<Vec<EpisodeRecord>> {
    read_lines(&RunDir::new(dir).episodes())
}

/// The records of a JSON-lines file, those that do not parse skipped with a warning.
fn read_lines<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let (records, skipped) =
        gbac_ppo::read_json_lines(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if skipped > 0 {
        eprintln!(
            "warning: {}: skipped {skipped} unreadable line{}",
            path.display(),
            if skipped == 1 { "" } else { "s" }
        );
    }
    Ok(records)
}

/// `(step, mean of the last 100 returns)` after each episode.
pub fn moving_average(episodes: &[EpisodeRecord]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(episodes.len());
    let mut sum = 0.0;
    for (i, e) in episodes.iter().enumerate() {
        sum += e.episodic_return;
        if i >= 100 {
            sum -= episodes[i - 100].episodic_return;
        }
        out.push((e.global_step as f64, sum / (i + 1).min(100) as f64));
    }
    out
}

/// Reads a run's `metrics.jsonl` (one line per update); lines that do not parse are
/// skipped, and a warning on stderr says how many.
pub fn read_metrics(dir: &Path) -> Result<Vec<Metrics>> {
    read_lines(&RunDir::new(dir).metrics())
}

/// One panel of [`update_diagnostics`]: what it shows and how it reads a metrics line
/// (`None` where the line has no finite value).
struct Panel {
    title: &'static str,
    y_desc: &'static str,
    min_pad: f64,
    value: fn(&Metrics) -> Option<f64>,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The smallest approximate KL drawn: its panel is `log10`, and an update can read 0.
const KL_FLOOR: f64 = 1e-6;

const PANELS: [Panel; 4] = [
    Panel {
        title: "action entropy (a Gaussian's falls with its log-std)",
        y_desc: "entropy (nats)",
        min_pad: 0.1,
        value: |m| finite(m.action_entropy),
    },
    Panel {
        title: "action approximate KL, (r - 1) - ln r",
        y_desc: "log10 KL",
        min_pad: 0.1,
        value: |m| finite(m.action_approx_kl).map(|k| k.max(KL_FLOOR).log10()),
    },
    Panel {
        title: "fraction of action ratios clipped",
        y_desc: "fraction",
        min_pad: 0.02,
        value: |m| finite(m.action_clipfrac),
    },
    Panel {
        title: "explained variance of the value function",
        y_desc: "explained variance",
        min_pad: 0.05,
        value: |m| finite(m.explained_variance),
    },
];

/// The PPO update's health over training, as one PNG of four panels against environment
/// steps under the title "the PPO update over training: `about`", one colour per run: the action policy's entropy (for a Gaussian policy `d/2 (1 +
/// ln 2 pi) + sum log-std`, so a collapsing log-std shows as a falling line), its
/// approximate KL on a `log10` axis (values under 1e-6 drawn at 1e-6), the fraction of
/// clipped ratios, and the value function's explained variance. Each run's figures are the
/// update means of its `metrics.jsonl` ([`read_metrics`]); updates without a finite value
/// are left out of their panel.
///
/// ```
/// let dir = tempfile::tempdir().unwrap();
/// let line = |update: u64, kl: f64| {
///     serde_json::json!({
///         "update": update, "global_step": update * 256,
///         "charts/episodic_return": null, "charts/episodic_length": null,
///         "charts/avg_return_last_100": null, "charts/SPS": 900.0,
///         "charts/learning_rate": 3e-4, "losses/value_loss": 0.5,
///         "losses/policy_loss": 0.0, "losses/loc_loss": 0.0,
///         "losses/action_entropy": 4.0 - update as f64, "losses/loc_entropy": 0.0,
///         "losses/action_approx_kl": kl, "losses/loc_approx_kl": 0.0,
///         "losses/action_clipfrac": 0.1, "losses/loc_clipfrac": 0.0,
///         "losses/explained_variance": null, "losses/grad_norm": 0.1,
///         "perf/env_s": 0.1, "perf/inference_s": 0.1, "perf/update_s": 0.1,
///     })
/// };
/// let metrics: Vec<gbac_ppo::Metrics> = [line(1, 0.0), line(2, 0.02), line(3, 2.5)]
///     .into_iter()
///     .map(|l| serde_json::from_value(l).unwrap())
///     .collect();
/// let out = dir.path().join("diagnostics.png");
/// gbac::experiment::report::update_diagnostics(&[("run".into(), metrics)], "a run", &out)
///     .unwrap();
/// assert!(out.metadata().unwrap().len() > 0);
/// ```
///
/// # Errors
/// Drawing or file errors.
pub fn update_diagnostics(runs: &[(String, Vec<Metrics>)], about: &str, out: &Path) -> Result<()> {
    font()?;
    let root = BitMapBackend::new(out, (1200, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| pe(out, e))?;
    let (top, body) = root.split_vertically(40);
    top.draw(&Text::new(
        format!("the PPO update over training: {about}"),
        (15, 10),
        ("sans-serif", 20).into_font(),
    ))
    .map_err(|e| pe(out, e))?;
    let x_max = runs
        .iter()
        .flat_map(|(_, m)| m)
        .map(|m| m.global_step as f64)
        .fold(1.0f64, f64::max);
    for (panel, area) in PANELS.iter().zip(body.split_evenly((2, 2))) {
        let points: Vec<Vec<(f64, f64)>> = runs
            .iter()
            .map(|(_, metrics)| {
                metrics
                    .iter()
                    .filter_map(|m| (panel.value)(m).map(|v| (m.global_step as f64, v)))
                    .collect()
            })
            .collect();
        let (y_min, y_max) = points
            .iter()
            .flatten()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
                (lo.min(y), hi.max(y))
            });
        let mut chart = return_chart(
            &area,
            out,
            (panel.title, 16),
            x_max,
            (y_min, y_max),
            panel.min_pad,
            panel.y_desc,
        )?;
        for (k, ((name, _), line)) in runs.iter().zip(points).enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(line, color.stroke_width(2)))
                .map_err(|e| pe(out, e))?
                .label(name.clone())
                .legend(move |(x, y)| line_key(x, y, color, 2));
        }
        draw_legend(&mut chart, out, 13, SeriesLabelPosition::UpperRight)?;
    }
    root.present().map_err(|e| pe(out, e))?;
    Ok(())
}

/// A chart against environment steps, as [`return_chart`] makes it.
pub(super) type StepChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A legend's key for a line of `color`, `width` pixels wide.
pub(super) fn line_key(x: i32, y: i32, color: RGBAColor, width: u32) -> PathElement<(i32, i32)> {
    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(width))
}

/// Draws `chart`'s legend at `position` in `size`-point type, on a light box.
pub(super) fn draw_legend<'a, 'b: 'a>(
    chart: &mut StepChart<'a, 'b>,
    out: &Path,
    size: u32,
    position: SeriesLabelPosition,
) -> Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", size))
        .position(position)
        .draw()
        .map_err(|e| pe(out, e))?;
    Ok(())
}

/// A chart against environment steps on `root`: the caption `(title, size)`, x from 0 to
/// `x_max`, y over `[y_min, y_max]` padded by 5% (at least `min_pad`; `[-1, 1]` when there
/// is no value), the mesh labelled `y_desc`. The learning curves, the report's curves and
/// the update diagnostics share it.
pub(super) fn return_chart<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    out: &Path,
    (title, size): (&str, u32),
    x_max: f64,
    (mut y_min, mut y_max): (f64, f64),
    min_pad: f64,
    y_desc: &str,
) -> Result<StepChart<'a, 'b>> {
    if !y_min.is_finite() {
        (y_min, y_max) = (-1.0, 1.0);
    }
    let pad = ((y_max - y_min) * 0.05).max(min_pad);
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", size))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, (y_min - pad)..(y_max + pad))
        .map_err(|e| pe(out, e))?;
    chart
        .configure_mesh()
        .x_desc("environment steps")
        .y_desc(y_desc)
        .x_label_formatter(&|x| format_steps(*x))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| pe(out, e))?;
    Ok(chart)
}

/// A learning-curve PNG: each run's episode returns (faint) and 100-episode average.
///
/// # Errors
/// Drawing or file errors.
pub fn learning_curves(
    runs: &[(String, Vec<EpisodeRecord>)],
    title: &str,
    out: &Path,
) -> Result<()> {
    font()?;
    let root = BitMapBackend::new(out, (900, 540)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| pe(out, e))?;
    let all = runs.iter().flat_map(|(_, e)| e);
    let (mut x_max, mut y_min, mut y_max) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for e in all {
        x_max = x_max.max(e.global_step as f64);
        y_min = y_min.min(e.episodic_return);
        y_max = y_max.max(e.episodic_return);
    }
    // The largest caption size up to 22 at which the title fits the picture's width.
    let (width, _) = root.dim_in_pixel();
    let size = (10..=22)
        .rev()
        .find(|&size| {
            root.estimate_text_size(title, &("sans-serif", size).into_text_style(&root))
                .is_ok_and(|(w, _)| w + 30 <= width)
        })
        .unwrap_or(10);
    let mut chart = return_chart(
        &root,
        out,
        (title, size),
        x_max,
        (y_min, y_max),
        0.5,
        "episode return",
    )?;
    for (k, (name, episodes)) in runs.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        chart
            .draw_series(episodes.iter().map(|e| {
                Circle::new(
                    (e.global_step as f64, e.episodic_return),
                    2,
                    color.mix(0.25).filled(),
                )
            }))
            .map_err(|e| pe(out, e))?;
        chart
            .draw_series(LineSeries::new(
                moving_average(episodes),
                color.stroke_width(2),
            ))
            .map_err(|e| pe(out, e))?
            .label(format!("{name} (100-episode average)"))
            .legend(move |(x, y)| line_key(x, y, color, 2));
    }
    draw_legend(&mut chart, out, 14, SeriesLabelPosition::LowerRight)?;
    root.present().map_err(|e| pe(out, e))?;
    Ok(())
}

pub(super) fn format_steps(x: f64) -> String {
    if x >= 1e6 {
        format!("{:.1}M", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.0}k", x / 1e3)
    } else {
        format!("{x:.0}")
    }
}

/// Side of a heatmap cell, in frame pixels.
const CELL: usize = 6;

/// A heatmap PNG of where the glimpses were centred over a test episode, over the
/// episode's mean frame, with a colour scale of the glimpse counts.
///
/// # Errors
/// Drawing or file errors; a recording without glimpses.
pub fn heatmap(recording: &Recording, retina: &Retina, title: &str, out: &Path) -> Result<()> {
    font()?;
    let FrameShape {
        height: h,
        width: w,
        ..
    } = recording.frame;
    let cols = w.div_ceil(CELL);
    let counts = glimpse_counts(recording, retina);
    let max = counts.iter().copied().max().unwrap_or(0).max(1);
    let mean = mean_frame(recording);
    let scale = (480.0 / h as f64).max(1.0);
    let (pw, ph) = ((w as f64 * scale) as u32, (h as f64 * scale) as u32);
    let left_w = (pw + 90).max(560);
    let root = BitMapBackend::new(out, (left_w + 100, ph + 110)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| pe(out, e))?;
    let (left, right) = root.split_horizontally(left_w);
    let mut chart = ChartBuilder::on(&left)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..w as f64, h as f64..0.0)
        .map_err(|e| pe(out, e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("column (pixels)")
        .y_desc("row (pixels)")
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| pe(out, e))?;
    chart
        .draw_series((0..h).flat_map(|r| {
            let mean = &mean;
            (0..w).map(move |c| {
                let v = mean[r * w + c] as u8;
                Rectangle::new(
                    [(c as f64, r as f64), (c as f64 + 1.0, r as f64 + 1.0)],
                    RGBColor(v, v, v).filled(),
                )
            })
        }))
        .map_err(|e| pe(out, e))?;
    chart
        .draw_series(
            counts
                .iter()
                .enumerate()
                .filter(|(_, k)| **k > 0)
                .map(|(i, &k)| {
                    let (r, c) = ((i / cols * CELL) as f64, (i % cols * CELL) as f64);
                    let color = ViridisRGB.get_color(f64::from(k) / f64::from(max));
                    Rectangle::new(
                        [(c, r), (c + CELL as f64, r + CELL as f64)],
                        color.mix(0.8).filled(),
                    )
                }),
        )
        .map_err(|e| pe(out, e))?;
    colour_bar(&right, max, out)?;
    root.present().map_err(|e| pe(out, e))?;
    Ok(())
}

/// Glimpse centres per `CELL x CELL` cell of the frame (the first patch's centre),
/// row-major over `ceil(H / CELL) x ceil(W / CELL)` cells.
fn glimpse_counts(recording: &Recording, retina: &Retina) -> Vec<u32> {
    let (h, w) = (recording.frame.height, recording.frame.width);
    let (rows, cols) = (h.div_ceil(CELL), w.div_ceil(CELL));
    let mut counts = vec![0u32; rows * cols];
    for location in recording.locations.iter().flatten() {
        let [r0, c0, r1, c1] = retina.boxes(*location)[0];
        let (r, c) = ((r0 + r1) / 2, (c0 + c1) / 2);
        counts[(r / CELL).min(rows - 1) * cols + (c / CELL).min(cols - 1)] += 1;
    }
    counts
}

/// The recording's mean frame (first channel), `H * W` values in `0..=255`.
fn mean_frame(recording: &Recording) -> Vec<f64> {
    let (h, w) = (recording.frame.height, recording.frame.width);
    let mut mean = vec![0f64; h * w];
    for t in 0..recording.len() {
        for (m, &v) in mean.iter_mut().zip(&recording.frame_at(t)[..h * w]) {
            *m += f64::from(v);
        }
    }
    let n = recording.len().max(1) as f64;
    mean.iter_mut().for_each(|m| *m /= n);
    mean
}

/// The heatmap's colour scale, 0 to `max` glimpses, on `area`.
fn colour_bar(area: &DrawingArea<BitMapBackend<'_>, Shift>, max: u32, out: &Path) -> Result<()> {
    let mut bar = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(45)
        .margin_right(50)
        .y_label_area_size(45)
        .caption("glimpses", ("sans-serif", 14))
        .build_cartesian_2d(0.0..1.0, 0.0..f64::from(max))
        .map_err(|e| pe(out, e))?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| pe(out, e))?;
    let steps = 100;
    bar.draw_series((0..steps).map(|i| {
        let (a, b) = (
            f64::from(i) / f64::from(steps),
            f64::from(i + 1) / f64::from(steps),
        );
        Rectangle::new(
            [(0.0, a * f64::from(max)), (1.0, b * f64::from(max))],
            ViridisRGB.get_color(a).filled(),
        )
    }))
    .map_err(|e| pe(out, e))?;
    Ok(())
}

/// Colours of the patch boxes, smallest patch first.
const BOX_COLORS: [RGBColor; 4] = [
    RGBColor(255, 60, 60),
    RGBColor(255, 200, 0),
    RGBColor(60, 200, 255),
    RGBColor(200, 90, 255),
];

/// An animated GIF of the recorded test episode with each step's patch boxes drawn on the
/// frame (every `stride`-th step, at most `max_frames`).
///
/// # Errors
/// Drawing or file errors.
pub fn episode_gif(
    recording: &Recording,
    retina: Option<&Retina>,
    out: &Path,
    max_frames: usize,
) -> Result<()> {
    let FrameShape {
        height: h,
        width: w,
        ..
    } = recording.frame;
    let scale = frame_scale(h);
    let stride = recording.len().div_ceil(max_frames.max(1)).max(1);
    let root = BitMapBackend::gif(out, (w as u32 * scale as u32, h as u32 * scale as u32), 60)
        .map_err(|e| pe(out, e))?
        .into_drawing_area();
    for t in (0..recording.len()).step_by(stride) {
        draw_step(&root, recording, retina, t, scale, out)?;
        root.present().map_err(|e| pe(out, e))?;
    }
    Ok(())
}

/// How much a frame of height `h` is enlarged in pictures: to about 420 pixels high.
fn frame_scale(h: usize) -> i32 {
    (420 / h).max(1) as i32
}

/// Draws step `t` of `recording` onto `root`, enlarged `scale` times, with its patch boxes.
fn draw_step(
    root: &DrawingArea<BitMapBackend<'_>, Shift>,
    recording: &Recording,
    retina: Option<&Retina>,
    t: usize,
    scale: i32,
    out: &Path,
) -> Result<()> {
    let FrameShape {
        height: h,
        width: w,
        ..
    } = recording.frame;
    let frame = recording.frame_at(t);
    for r in 0..h {
        for c in 0..w {
            let v = frame[r * w + c];
            let (x, y) = (c as i32 * scale, r as i32 * scale);
            root.draw(&Rectangle::new(
                [(x, y), (x + scale, y + scale)],
                RGBColor(v, v, v).filled(),
            ))
            .map_err(|e| pe(out, e))?;
        }
    }
    if let (Some(retina), Some(location)) = (retina, recording.locations[t]) {
        for (k, [r0, c0, r1, c1]) in retina.boxes(location).into_iter().enumerate() {
            let color = BOX_COLORS[k % BOX_COLORS.len()];
            let (x0, y0) = (c0 as i32 * scale, r0 as i32 * scale);
            let (x1, y1) = (c1 as i32 * scale - 1, r1 as i32 * scale - 1);
            root.draw(&Rectangle::new([(x0, y0), (x1, y1)], color.stroke_width(2)))
                .map_err(|e| pe(out, e))?;
        }
    }
    Ok(())
}

/// One step of the recorded test episode as a PNG, with its patch boxes for models with
/// glimpses (what `eval --frame T` writes).
///
/// # Errors
/// `t` past the recording's end (the message gives its length), drawing or file errors.
pub fn episode_frame(recording: &Recording, exp: &Experiment, t: usize, out: &Path) -> Result<()> {
    if t >= recording.len() {
        return Err(format!(
            "--frame {t}: the recorded test episode has {} steps (0 to {}); the results and \
             the other pictures are written",
            recording.len(),
            recording.len().saturating_sub(1)
        )
        .into());
    }
    let retina = test_retina(exp, recording)?;
    let FrameShape {
        height: h,
        width: w,
        ..
    } = recording.frame;
    let scale = frame_scale(h);
    let root = BitMapBackend::new(out, (w as u32 * scale as u32, h as u32 * scale as u32))
        .into_drawing_area();
    draw_step(&root, recording, retina.as_ref(), t, scale, out)?;
    root.present().map_err(|e| pe(out, e))?;
    Ok(())
}

/// The retina of `exp`'s glimpses on the recorded frames (models with glimpses).
fn test_retina(exp: &Experiment, recording: &Recording) -> Result<Option<Retina>> {
    Ok(exp
        .algo
        .has_glimpse()
        .then(|| {
            Retina::new(
                &RetinaConfig::new(exp.glimpse, exp.patches),
                recording.frame,
            )
        })
        .transpose()?)
}

/// The run's pictures, into `out`: `learning_curve.png` from `dir`'s training episodes
/// (skipped, with a line that says so, where `dir` has none), `update_diagnostics.png` from
/// its `metrics.jsonl` (where it has one), for models with glimpses `heatmap.png`;
/// `episode.gif` for all. An exported agent's directory, with neither file, gets one line
/// that says so instead of two about what is missing.
pub(super) fn run_images(
    exp: &Experiment,
    dir: &Path,
    out: &Path,
    recording: &Recording,
) -> Result<()> {
    let run = RunDir::new(dir);
    if !run.episodes().exists() && !run.metrics().exists() {
        // An exported agent: a checkpoint and its settings, no training record.
        println!(
            "{} holds no training record (episodes.jsonl, metrics.jsonl): the test's pictures only",
            dir.display()
        );
    } else {
        run_record_images(exp, dir, out)?;
    }
    let retina = test_retina(exp, recording)?;
    if let Some(retina) = &retina
        && !recording.is_empty()
    {
        heatmap(
            recording,
            retina,
            &format!("glimpse centres, one test episode ({})", exp.run_name()),
            &out.join("heatmap.png"),
        )?;
    }
    if !recording.is_empty() {
        episode_gif(recording, retina.as_ref(), &out.join("episode.gif"), 250)?;
    }
    Ok(())
}

/// `learning_curve.png` and `update_diagnostics.png` of a run with a training record (a line
/// for each one its record is too short for).
fn run_record_images(exp: &Experiment, dir: &Path, out: &Path) -> Result<()> {
    let episodes = read_episodes(dir).unwrap_or_default();
    if episodes.is_empty() {
        println!(
            "no training episodes in {}: learning_curve.png not drawn",
            RunDir::new(dir).episodes().display()
        );
    } else {
        learning_curves(
            &[(exp.run_name(), episodes)],
            &exp.summary_line(),
            &out.join("learning_curve.png"),
        )?;
    }
    let metrics = read_metrics(dir).unwrap_or_default();
    if metrics.is_empty() {
        println!(
            "no updates in {}: update_diagnostics.png not drawn",
            RunDir::new(dir).metrics().display()
        );
    } else {
        update_diagnostics(
            &[(exp.run_name(), metrics)],
            &exp.summary_line(),
            &out.join("update_diagnostics.png"),
        )?;
    }
    Ok(())
}

pub use super::table::{
    GameTable, OverRuns, PaperGame, PaperRow, Report, RunRow, TableRow, build_report, paper_tables,
    write_report,
};

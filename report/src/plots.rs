//! PNG and SVG figures drawn with plotters: curves with shaded intervals, and bars of
//! connections per input neuron.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Once;

/// Figure size in pixels (PNG) and SVG user units.
pub const SIZE: (u32, u32) = (900, 560);

/// A figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("plot {path}: {message}")]
pub struct PlotError {
    /// The file.
    pub path: PathBuf,
    /// The drawing backend's error.
    pub message: String,
}

/// One point of a curve: x, the mean and its interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// x.
    pub x: f64,
    /// Mean over seeds.
    pub mean: f64,
    /// Lower end of the 95% interval.
    pub low: f64,
    /// Upper end.
    pub high: f64,
}

/// One labelled curve.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Points by x.
    pub points: Vec<Point>,
    /// Colour index (two series of one quantity pair share it).
    pub colour: usize,
    /// Dashed (the second of such a pair).
    pub dashed: bool,
    /// Points of a published curve to draw beside it as crosses, in its colour, with their
    /// legend text.
    pub readings: Option<(String, Vec<(f64, f64)>)>,
}

/// A chart of curves with shaded intervals.
#[derive(Debug, Clone)]
pub struct LineChart {
    /// Caption.
    pub title: String,
    /// x axis label.
    pub x_label: String,
    /// y axis label.
    pub y_label: String,
    /// Curves.
    pub series: Vec<Series>,
    /// A labelled horizontal reference line (for example the initial connectivity).
    pub reference: Option<(f64, String)>,
    /// x positions to mark with vertical lines (PENE permutations).
    pub marks: Vec<f64>,
}

/// Panels of bars, one bar per input neuron, the original features in another colour.
#[derive(Debug, Clone)]
pub struct InputBars {
    /// Caption.
    pub title: String,
    /// (panel caption, connections per input, positions of the original features).
    pub panels: Vec<(String, Vec<u32>, Vec<usize>)>,
}

/// The font is compiled in (DejaVu Sans, fonts/DejaVuSans-LICENSE) so that figures look
/// the same on every machine and need no system font on a cluster node.
fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../fonts/DejaVuSans.ttf");
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .unwrap_or_else(|_| panic!("the compiled-in DejaVu Sans is a valid font"));
    });
}

/// Writes `base.png` and `base.svg`.
pub fn line_chart(base: &Path, chart: &LineChart) -> Result<(), PlotError> {
    register_font();
    let png = with_suffix(base, "png");
    draw_lines(BitMapBackend::new(&png, SIZE).into_drawing_area(), chart)
        .map_err(|message| PlotError { path: png.clone(), message })?;
    let svg = with_suffix(base, "svg");
    draw_lines(SVGBackend::new(&svg, SIZE).into_drawing_area(), chart)
        .map_err(|message| PlotError { path: svg.clone(), message })
}

/// Writes `base.png` and `base.svg`.
pub fn input_bars(base: &Path, bars: &InputBars) -> Result<(), PlotError> {
    register_font();
    let png = with_suffix(base, "png");
    draw_bars(BitMapBackend::new(&png, SIZE).into_drawing_area(), bars)
        .map_err(|message| PlotError { path: png.clone(), message })?;
    let svg = with_suffix(base, "svg");
    draw_bars(SVGBackend::new(&svg, SIZE).into_drawing_area(), bars)
        .map_err(|message| PlotError { path: svg.clone(), message })
}

/// `base` + `.ext` (not `with_extension`, which would eat a dot in `n-f-0.98`).
fn with_suffix(base: &Path, ext: &str) -> PathBuf {
    let mut name = base.as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

/// Axis numbers without needless decimals ("25000", not "25000.0").
fn axis_text(value: f64, span: f64) -> String {
    if span >= 20.0 {
        format!("{value:.0}")
    } else if span >= 2.0 {
        format!("{value:.1}")
    } else {
        format!("{value:.3}")
    }
}

fn colour(index: usize) -> RGBColor {
    const COLOURS: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(255, 127, 14),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    COLOURS[index % COLOURS.len()]
}

/// Axis ranges that hold every point, reading, interval and reference line, with a margin.
fn ranges(chart: &LineChart) -> ((f64, f64), (f64, f64)) {
    let points = chart.series.iter().flat_map(|s| &s.points);
    let readings = chart.series.iter().flat_map(|s| s.readings.iter().flat_map(|r| &r.1));
    let xs = points.clone().map(|p| p.x).chain(readings.clone().map(|r| r.0)).chain(chart.marks.iter().copied());
    let ys = points
        .flat_map(|p| [p.low, p.high, p.mean])
        .chain(readings.map(|r| r.1))
        .chain(chart.reference.iter().map(|r| r.0));
    let span = |values: Vec<f64>| {
        let finite: Vec<f64> = values.into_iter().filter(|v| v.is_finite()).collect();
        let low = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let high = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if !low.is_finite() {
            return (0.0, 1.0);
        }
        let margin = if high > low { 0.05 * (high - low) } else { 1.0 };
        (low - margin, high + margin)
    };
    (span(xs.collect()), span(ys.collect()))
}

fn draw_lines<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, chart: &LineChart) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(text)?;
    let ((x0, x1), (y0, y1)) = ranges(chart);
    let mut context = ChartBuilder::on(&root)
        .caption(&chart.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(text)?;
    context
        .configure_mesh()
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .x_label_formatter(&|v| axis_text(*v, x1 - x0))
        .y_label_formatter(&|v| axis_text(*v, y1 - y0))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(text)?;
    for series in &chart.series {
        let c = colour(series.colour);
        let band: Vec<(f64, f64)> = series
            .points
            .iter()
            .map(|p| (p.x, p.high))
            .chain(series.points.iter().rev().map(|p| (p.x, p.low)))
            .collect();
        context.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled()))).map_err(text)?;
        let line: Vec<(f64, f64)> = series.points.iter().map(|p| (p.x, p.mean)).collect();
        let style = c.stroke_width(2);
        let drawn = if series.dashed {
            context.draw_series(DashedLineSeries::new(line, 6, 4, style))
        } else {
            context.draw_series(LineSeries::new(line, style))
        };
        drawn
            .map_err(text)?
            .label(&series.label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        if let Some((label, readings)) = &series.readings {
            context
                .draw_series(readings.iter().map(|&(x, y)| Cross::new((x, y), 6, c.stroke_width(2))))
                .map_err(text)?
                .label(label)
                .legend(move |(x, y)| Cross::new((x + 9, y), 5, c.stroke_width(2)));
        }
    }
    if let Some((level, label)) = &chart.reference {
        context
            .draw_series(DashedLineSeries::new([(x0, *level), (x1, *level)], 3, 3, BLACK.stroke_width(1)))
            .map_err(text)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(1)));
    }
    for &x in &chart.marks {
        context
            .draw_series(std::iter::once(PathElement::new(vec![(x, y0), (x, y1)], BLACK.mix(0.5).stroke_width(1))))
            .map_err(text)?;
    }
    context
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(text)?;
    root.present().map_err(text)
}

fn draw_bars<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, bars: &InputBars) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(text)?;
    let root = root.titled(&bars.title, ("sans-serif", 20)).map_err(text)?;
    let top = bars.panels.iter().flat_map(|p| &p.1).copied().max().unwrap_or(1).max(1) as f64 * 1.05;
    let areas = root.split_evenly((bars.panels.len().max(1), 1));
    for ((caption, per_input, originals), area) in bars.panels.iter().zip(areas) {
        let mut context = ChartBuilder::on(&area)
            .caption(caption, ("sans-serif", 14))
            .margin(6)
            .x_label_area_size(24)
            .y_label_area_size(48)
            .build_cartesian_2d(0.0..per_input.len() as f64, 0.0..top)
            .map_err(text)?;
        let inputs = per_input.len() as f64;
        context
            .configure_mesh()
            .disable_x_mesh()
            .x_label_formatter(&|v| axis_text(*v, inputs))
            .y_label_formatter(&|v| axis_text(*v, top))
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(text)?;
        let is_original: Vec<bool> = {
            let mut flags = vec![false; per_input.len()];
            for &i in originals {
                if let Some(flag) = flags.get_mut(i) {
                    *flag = true;
                }
            }
            flags
        };
        let bar = |i: usize, count: u32, style: ShapeStyle| {
            Rectangle::new([(i as f64, 0.0), (i as f64 + 1.0, count as f64)], style)
        };
        // Noise first, originals on top, so that thin original bars stay visible.
        context
            .draw_series(
                per_input
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| !is_original[*i])
                    .map(|(i, &c)| bar(i, c, RGBColor(150, 150, 150).filled())),
            )
            .map_err(text)?;
        context
            .draw_series(
                per_input
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| is_original[*i])
                    .map(|(i, &c)| bar(i, c, RGBColor(214, 39, 40).filled())),
            )
            .map_err(text)?;
    }
    root.present().map_err(text)
}

/// Panels per row of a [`FeatureFigure`].
pub const FEATURE_COLUMNS: usize = 5;

/// The size of a [`FeatureFigure`] of `panels` panels.
pub fn feature_figure_size(panels: usize) -> (u32, u32) {
    let rows = panels.div_ceil(FEATURE_COLUMNS).max(1) as u32;
    (1500, 80 + 210 * rows)
}

/// One policy's histogram of one feature: its bin edges and masses.
pub type Bins = (Vec<f64>, Vec<f64>);

/// A task's recorded features: one panel per feature, every policy's histogram in it.
#[derive(Debug, Clone)]
pub struct FeatureFigure {
    /// Caption.
    pub title: String,
    /// Legend text and colour index of each policy, in the order of the panels' histograms.
    pub policies: Vec<(String, usize)>,
    /// (panel caption, one histogram per policy).
    pub panels: Vec<(String, Vec<Bins>)>,
}

/// Writes `base.png` and `base.svg`.
pub fn feature_histograms(base: &Path, figure: &FeatureFigure) -> Result<(), PlotError> {
    register_font();
    let size = feature_figure_size(figure.panels.len());
    let png = with_suffix(base, "png");
    draw_features(BitMapBackend::new(&png, size).into_drawing_area(), figure)
        .map_err(|message| PlotError { path: png.clone(), message })?;
    let svg = with_suffix(base, "svg");
    draw_features(SVGBackend::new(&svg, size).into_drawing_area(), figure)
        .map_err(|message| PlotError { path: svg.clone(), message })
}

fn draw_features<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, figure: &FeatureFigure) -> Result<(), String> {
    let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(text)?;
    let legend: Vec<String> = figure.policies.iter().map(|(label, _)| label.clone()).collect();
    let title = format!("{} ({})", figure.title, legend.join(" against "));
    let root = root.titled(&title, ("sans-serif", 20)).map_err(text)?;
    let rows = figure.panels.len().div_ceil(FEATURE_COLUMNS).max(1);
    for ((caption, histograms), area) in figure.panels.iter().zip(root.split_evenly((rows, FEATURE_COLUMNS))) {
        // Probability density (mass over width), so that histograms of other bins compare.
        let bars: Vec<Vec<(f64, f64, f64)>> = histograms
            .iter()
            .map(|(edges, mass)| edges.windows(2).zip(mass).map(|(e, m)| (e[0], e[1], m / (e[1] - e[0]))).collect())
            .collect();
        let all = bars.iter().flatten();
        let x0 = all.clone().map(|b| b.0).fold(f64::INFINITY, f64::min);
        let x1 = all.clone().map(|b| b.1).fold(f64::NEG_INFINITY, f64::max);
        let top = all.map(|b| b.2).fold(0.0, f64::max);
        let (x0, x1) = if x0 < x1 { (x0, x1) } else { (-0.5, 0.5) };
        let top = if top > 0.0 { top * 1.05 } else { 1.0 };
        let mut context = ChartBuilder::on(&area)
            .caption(caption, ("sans-serif", 13))
            .margin(6)
            .x_label_area_size(22)
            .y_label_area_size(44)
            .build_cartesian_2d(x0..x1, 0.0..top)
            .map_err(text)?;
        context
            .configure_mesh()
            .disable_mesh()
            .x_labels(4)
            .y_labels(3)
            .x_label_formatter(&|v| axis_text(*v, x1 - x0))
            .y_label_formatter(&|v| axis_text(*v, top))
            .label_style(("sans-serif", 10))
            .draw()
            .map_err(text)?;
        for (bars, (_, colour_index)) in bars.iter().zip(&figure.policies) {
            let c = colour(*colour_index);
            context
                .draw_series(
                    bars.iter().map(|&(low, high, density)| {
                        Rectangle::new([(low, 0.0), (high, density)], c.mix(0.5).filled())
                    }),
                )
                .map_err(text)?;
        }
    }
    root.present().map_err(text)
}

//! PNG plots with plotters, for the places where people would rather look than read.
//!
//! Every legend sits in a strip below the chart, never over the data, and integer-valued axes
//! (steps, task indices) are labelled as integers.

pub mod action_box;
pub mod bands;

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

/// How a legend entry is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// A filled square (bars, training targets).
    Square,
    /// A line (series, paths).
    Line,
    /// A filled dot (test targets).
    Dot,
    /// An open ring (a commanded target).
    Ring,
    /// A cross (an end point).
    Cross,
}

/// Legend entries per row: columns as wide as the longest label (about 8 px a character at
/// the legend's 16 px font, plus the mark).
fn per_row(width: u32, max_chars: usize) -> usize {
    (width as usize / (max_chars * 8 + 48)).max(1)
}

/// Height in pixels of a legend strip of `entries` entries whose longest label has `max_chars`
/// characters, in a `width`-pixel image.
pub fn legend_height(entries: usize, max_chars: usize, width: u32) -> u32 {
    (entries.div_ceil(per_row(width, max_chars)) as u32) * 24 + 12
}

/// The `max_chars` of [`legend_height`] for these labels.
pub fn longest(labels: impl IntoIterator<Item = impl AsRef<str>>) -> usize {
    labels.into_iter().map(|l| l.as_ref().chars().count()).max().unwrap_or(0)
}

/// Draws `entries` left to right (wrapping) in `area`, a strip of its own below the chart.
pub fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, RGBAColor, Mark)],
) -> anyhow::Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, _) = area.dim_in_pixel();
    let per_row = per_row(w, longest(entries.iter().map(|e| &e.0)));
    let col = (w as usize / per_row) as i32;
    let font = ("sans-serif", 16).into_font();
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("drawing the legend: {e}");
    for (i, (label, color, mark)) in entries.iter().enumerate() {
        let (x, y) = (16 + (i % per_row) as i32 * col, 14 + (i / per_row) as i32 * 24);
        let c = *color;
        match mark {
            Mark::Square => {
                area.draw(&Rectangle::new([(x, y - 6), (x + 12, y + 6)], c.filled())).map_err(e)?
            }
            Mark::Line => {
                area.draw(&PathElement::new(vec![(x - 4, y), (x + 18, y)], c.stroke_width(3))).map_err(e)?
            }
            Mark::Dot => area.draw(&Circle::new((x + 6, y), 6, c.filled())).map_err(e)?,
            Mark::Ring => area.draw(&Circle::new((x + 6, y), 7, c.stroke_width(2))).map_err(e)?,
            Mark::Cross => area.draw(&Cross::new((x + 6, y), 6, c.stroke_width(2))).map_err(e)?,
        }
        area.draw(&Text::new(label.clone(), (x + 26, y - 8), font.clone())).map_err(e)?;
    }
    Ok(())
}

/// The chart both category plots draw on: one slot `[i, i + 1)` per category on x, labelled at
/// its centre, `y` on the y axis described by `y_label` (in a `desc_size`-point font where given,
/// plotters' default otherwise).
fn category_chart<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    title: &str,
    y_label: &str,
    categories: &[String],
    y: std::ops::Range<f64>,
    desc_size: Option<u32>,
) -> anyhow::Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>> {
    let n = categories.len();
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..n as f64, y)?;
    let label = |x: &f64| category_label(categories, *x);
    let mut mesh = chart.configure_mesh();
    mesh.disable_x_mesh().x_labels(n * 2 + 1).x_label_formatter(&label).y_desc(y_label);
    if let Some(size) = desc_size {
        mesh.axis_desc_style(("sans-serif", size));
    }
    mesh.draw()?;
    Ok(chart)
}

/// The name of the category whose slot `[i, i + 1)` has its centre at `x`, and nothing elsewhere:
/// category charts put one tick label in the middle of each slot.
fn category_label(categories: &[String], x: f64) -> String {
    let i = x.floor() as usize;
    match categories.get(i) {
        Some(name) if (x - x.floor() - 0.5).abs() < 1e-6 => name.clone(),
        _ => String::new(),
    }
}

/// An axis label for `x` when the axis counts things: the integer, or nothing between integers.
pub fn integer_label(x: f64) -> String {
    if (x - x.round()).abs() < 1e-9 {
        format!("{}", x.round() as i64)
    } else {
        String::new()
    }
}

/// One named line of `(x, y)` points.
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// The points.
    pub points: Vec<(f64, f64)>,
}

/// Draws line series on one chart and writes it as a PNG. When every x is an integer the x
/// axis is labelled with integers only.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> anyhow::Result<()> {
    let pts = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts.clone() {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        anyhow::bail!("nothing to plot for {}", path.display());
    }
    let integer_x = pts.clone().all(|&(x, _)| x.fract() == 0.0);
    let pad = ((y1 - y0) * 0.05).max(1e-9);
    let (width, height) = (900, 540);
    let strip = legend_height(series.len(), longest(series.iter().map(|s| s.label)), width);
    let root = BitMapBackend::new(path, (width, height + strip)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(height);
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))?;
    let span = x1 - x0;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_label).y_desc(y_label);
    if integer_x {
        // Integer ticks: no more labels than integers in the range.
        mesh.x_labels((span as usize + 1).min(10)).x_label_formatter(&|x| integer_label(*x));
    }
    mesh.draw()?;
    let mut entries = Vec::new();
    for (i, s) in series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart.draw_series(LineSeries::new(s.points.iter().copied(), color.stroke_width(2)))?;
        entries.push((s.label.to_string(), color, Mark::Line));
    }
    legend_strip(&bottom, &entries)?;
    root.present()?;
    Ok(())
}

/// One series of a grouped bar chart: a value per category and, optionally, the spread to
/// draw as an error bar (± that much, e.g. the standard deviation across seeds).
pub struct Bars<'a> {
    /// Legend label.
    pub label: &'a str,
    /// One value per category.
    pub values: Vec<f64>,
    /// One half-width per category, or none.
    pub errors: Option<Vec<f64>>,
}

/// A grouped bar chart: one group per category, one bar per series, error bars where given.
pub fn grouped_bars(
    path: &Path,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[Bars<'_>],
) -> anyhow::Result<()> {
    grouped_bars_with_error_label(path, title, y_label, categories, series, "± sd")
}

/// [`grouped_bars`] whose error bars are described in the legend as `error_label` (e.g. a
/// 95 % interval's half-width instead of a standard deviation).
pub fn grouped_bars_with_error_label(
    path: &Path,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[Bars<'_>],
    error_label: &str,
) -> anyhow::Result<()> {
    let (width, height) = (1000, 540);
    let label = |s: &Bars<'_>| match &s.errors {
        Some(_) => format!("{} (error bar: {error_label})", s.label),
        None => s.label.to_string(),
    };
    let strip = legend_height(series.len(), longest(series.iter().map(label)), width);
    let root = BitMapBackend::new(path, (width, height + strip)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(height);
    let (mut lo, mut hi) = (0.0f64, f64::MIN);
    for s in series {
        for (i, &v) in s.values.iter().enumerate() {
            let e = s.errors.as_ref().and_then(|e| e.get(i)).copied().unwrap_or(0.0);
            lo = lo.min(v - e);
            hi = hi.max(v + e);
        }
    }
    if hi == f64::MIN {
        anyhow::bail!("nothing to plot for {}", path.display());
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    let mut chart = category_chart(&top, title, y_label, categories, (lo.min(0.0) - pad)..(hi + pad), None)?;
    let width = 0.8 / series.len().max(1) as f64;
    let mut entries = Vec::new();
    for (si, s) in series.iter().enumerate() {
        let color = Palette99::pick(si).to_rgba();
        let x_of = |i: usize| i as f64 + 0.1 + si as f64 * width;
        chart.draw_series(
            s.values
                .iter()
                .enumerate()
                .map(|(i, &y)| Rectangle::new([(x_of(i), 0.0), (x_of(i) + width * 0.95, y)], color.filled())),
        )?;
        if let Some(errors) = &s.errors {
            chart.draw_series(s.values.iter().zip(errors).enumerate().map(|(i, (&y, &e))| {
                ErrorBar::new_vertical(x_of(i) + width * 0.475, y - e, y, y + e, BLACK.stroke_width(2), 8)
            }))?;
        }
        entries.push((label(s), color, Mark::Square));
    }
    legend_strip(&bottom, &entries)?;
    root.present()?;
    Ok(())
}

/// A reference level per category, drawn as a horizontal line across the category's width
/// (e.g. what a random policy and a per-task DQN score on each task).
pub struct Reference<'a> {
    /// Legend label.
    pub label: &'a str,
    /// One value per category.
    pub values: Vec<f64>,
    /// Line colour.
    pub color: RGBColor,
}

/// One dot per category and series, side by side within the category, against `references`
/// drawn as lines across each category. Dots carry no baseline at zero, so the y axis spans
/// only the data and the references: a difference of one return point is visible, and no bar
/// length suggests a ratio.
pub fn dots_with_references(
    path: &Path,
    title: &str,
    y_label: &str,
    categories: &[String],
    series: &[Bars<'_>],
    references: &[Reference<'_>],
) -> anyhow::Result<()> {
    let (width, height) = (1000, 540);
    let labels: Vec<String> = series
        .iter()
        .map(|s| s.label.to_string())
        .chain(references.iter().map(|r| r.label.to_string()))
        .collect();
    let strip = legend_height(labels.len(), longest(&labels), width);
    let values =
        series.iter().flat_map(|s| s.values.iter()).chain(references.iter().flat_map(|r| r.values.iter()));
    let (lo, hi) = values.fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
    if lo > hi {
        anyhow::bail!("nothing to plot for {}", path.display());
    }
    let root = BitMapBackend::new(path, (width, height + strip)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(height);
    let pad = ((hi - lo) * 0.06).max(0.5);
    let mut chart =
        category_chart(&top, title, y_label, categories, (lo - pad).floor()..(hi + pad).ceil(), Some(16))?;
    let mut entries = Vec::new();
    for r in references {
        chart.draw_series(r.values.iter().enumerate().map(|(i, &y)| {
            PathElement::new(vec![(i as f64 + 0.08, y), (i as f64 + 0.92, y)], r.color.stroke_width(3))
        }))?;
    }
    let step = 0.7 / series.len().max(1) as f64;
    for (si, s) in series.iter().enumerate() {
        let color = Palette99::pick(si).to_rgba();
        let x_of = |i: usize| i as f64 + 0.15 + step * (si as f64 + 0.5);
        chart.draw_series(
            s.values.iter().enumerate().map(|(i, &y)| Circle::new((x_of(i), y), 6, color.filled())),
        )?;
        entries.push((s.label.to_string(), color, Mark::Dot));
    }
    for r in references {
        entries.push((r.label.to_string(), r.color.to_rgba(), Mark::Line));
    }
    legend_strip(&bottom, &entries)?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counting_axes_are_labelled_with_integers_only() {
        assert_eq!(integer_label(350000.0), "350000");
        assert_eq!(integer_label(2.0), "2");
        assert_eq!(integer_label(2.5), "");
        assert_eq!(integer_label(-3.0), "-3");
    }

    #[test]
    fn the_legend_strip_grows_with_its_entries() {
        assert!(legend_height(8, 20, 900) > legend_height(2, 20, 900));
        assert_eq!(legend_height(3, 20, 1000), legend_height(1, 20, 1000));
        // Long labels take more rows than short ones.
        assert!(legend_height(3, 40, 1000) > legend_height(3, 10, 1000));
    }

    #[test]
    fn charts_are_written_and_empty_ones_refused() {
        let dir = std::env::temp_dir().join(format!("sf-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_default();
        let bars = dir.join("bars.png");
        let cats: Vec<String> = (0..3).map(|k| format!("target {k}")).collect();
        grouped_bars(
            &bars,
            "t",
            "y",
            &cats,
            &[Bars { label: "a", values: vec![0.5, 0.9, 1.0], errors: Some(vec![0.1, 0.05, 0.0]) }],
        )
        .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(std::fs::read(&bars).map(|b| b[..4].to_vec()).unwrap_or_default(), b"\x89PNG");
        let empty: Vec<(f64, f64)> = Vec::new();
        assert!(
            line_chart(&dir.join("l.png"), "t", "x", "y", &[Series { label: "s", points: empty }]).is_err()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}

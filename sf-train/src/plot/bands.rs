//! Learning curves with confidence bands, one small panel per task, as Barreto et al. (2017)
//! draw theirs (Fig. 3): the mean return against environment steps, its interval shaded.

use std::path::Path;

use plotters::prelude::*;

use super::{legend_height, legend_strip, longest, Mark};

/// One curve: points `(x, mean, low, high)`.
pub struct Band<'a> {
    /// Legend label (the same label in every panel draws in the same colour).
    pub label: &'a str,
    /// The points, in x order.
    pub points: Vec<(f64, f64, f64, f64)>,
    /// Drawn dashed and without a band (a reference level).
    pub dashed: bool,
}

/// One panel: its title and curves.
pub struct Panel<'a> {
    /// Title.
    pub title: String,
    /// Curves.
    pub bands: Vec<Band<'a>>,
}

/// Draws `panels` in a grid of `columns`, with one legend for all, into a PNG at `path`.
pub fn band_panels(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    panels: &[Panel<'_>],
    columns: usize,
) -> anyhow::Result<()> {
    let labels: Vec<&str> = {
        let mut v: Vec<&str> = Vec::new();
        for b in panels.iter().flat_map(|p| p.bands.iter()) {
            if !v.contains(&b.label) {
                v.push(b.label);
            }
        }
        v
    };
    let colour = |label: &str| {
        let i = labels.iter().position(|l| *l == label).unwrap_or(0);
        Palette99::pick(i).to_rgba()
    };
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns).max(1);
    let (cell_w, cell_h) = (420u32, 300u32);
    let width = cell_w * columns as u32;
    let strip = legend_height(labels.len(), longest(labels.iter()), width);
    let root = BitMapBackend::new(path, (width, cell_h * rows as u32 + 40 + strip)).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, rest) = root.split_vertically(40);
    head.titled(title, ("sans-serif", 22))?;
    let (grid, bottom) = rest.split_vertically(cell_h * rows as u32);
    for (panel, area) in panels.iter().zip(grid.split_evenly((rows, columns))) {
        let pts = panel.bands.iter().flat_map(|b| b.points.iter());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, _, lo, hi) in pts {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(lo);
            y1 = y1.max(hi);
        }
        if x0 > x1 {
            anyhow::bail!("panel {:?} has nothing to plot", panel.title);
        }
        let pad = ((y1 - y0) * 0.05).max(1e-9);
        let mut chart = ChartBuilder::on(&area)
            .caption(&panel.title, ("sans-serif", 16))
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(44)
            .build_cartesian_2d(x0..x1.max(x0 + 1e-9), (y0 - pad)..(y1 + pad))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .x_labels(5)
            .x_label_formatter(&|x| format!("{}k", (x / 1000.0).round()))
            .draw()?;
        for b in &panel.bands {
            let c = colour(b.label);
            if b.dashed {
                let line: Vec<(f64, f64)> = b.points.iter().map(|p| (p.0, p.1)).collect();
                chart.draw_series(DashedLineSeries::new(line, 6, 4, c.stroke_width(2)))?;
                continue;
            }
            let mut outline: Vec<(f64, f64)> = b.points.iter().map(|p| (p.0, p.3)).collect();
            outline.extend(b.points.iter().rev().map(|p| (p.0, p.2)));
            chart.draw_series(std::iter::once(Polygon::new(outline, c.mix(0.2).filled())))?;
            chart.draw_series(LineSeries::new(b.points.iter().map(|p| (p.0, p.1)), c.stroke_width(2)))?;
        }
    }
    let entries: Vec<(String, RGBAColor, Mark)> =
        labels.iter().map(|l| (l.to_string(), colour(l), Mark::Line)).collect();
    legend_strip(&bottom, &entries)?;
    root.present()?;
    Ok(())
}

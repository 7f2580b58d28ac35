//! `report.png`: each method's IQM with its 95 % interval, one panel per scale (by DQN on the
//! left, by the oracle on the right), methods down the y axis as rliable draws them.

use std::path::Path;

use plotters::prelude::*;

use super::summary::Aggregate;
use super::{Method, Report};

/// One scale's aggregates of a method.
type Pick = fn(&Method) -> &Aggregate;

/// Draws `path` from the report.
pub fn draw(path: &Path, r: &Report) -> anyhow::Result<()> {
    let n = r.methods.len();
    anyhow::ensure!(n > 0, "nothing to plot for {}", path.display());
    let names: Vec<String> = r.methods.iter().map(|m| m.name.clone()).collect();
    let longest = crate::plot::longest(&names) as u32;
    let (width, height) = (1200u32, 120 + 44 * n as u32);
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, body) = root.split_vertically(40);
    title.draw_text(
        "Reacher transfer: IQM with 95 % stratified-bootstrap interval",
        &("sans-serif", 22).into_font().color(&BLACK),
        (16, 10),
    )?;
    let (left, right) = body.split_horizontally(width / 2 + longest * 4);
    let panels: [(&str, Pick, _, u32); 2] = [
        ("normalized by DQN (random 0, DQN 1)", |m| &m.by_dqn, left, 60 + longest * 8),
        ("normalized by the MPC oracle (random 0, oracle 1)", |m| &m.by_oracle, right, 20),
    ];
    for (si, (label, pick, area, label_space)) in panels.into_iter().enumerate() {
        let ends = r.methods.iter().flat_map(|m| {
            let i = pick(m).iqm;
            [i.point, i.lo, i.hi]
        });
        let (lo, hi) =
            ends.filter(|v| v.is_finite()).fold((1.0f64, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
        let pad = ((hi - lo) * 0.06).max(0.01);
        let names = names.clone();
        let y_label = move |y: &f64| {
            let i = (n as f64 - 0.5 - y).round();
            let on_slot = (n as f64 - 0.5 - y - i).abs() < 1e-6;
            match (si, on_slot, names.get(i as usize)) {
                (0, true, Some(name)) => name.clone(),
                _ => String::new(),
            }
        };
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(label_space)
            .build_cartesian_2d((lo - pad)..(hi + pad), 0.0..n as f64)?;
        chart
            .configure_mesh()
            .disable_y_mesh()
            .y_labels(2 * n + 1)
            .y_label_formatter(&y_label)
            .x_desc(label)
            .axis_desc_style(("sans-serif", 16))
            .draw()?;
        // Reference lines at 0 (random) and 1 (the scale's top).
        for x in [0.0, 1.0] {
            if (lo - pad..=hi + pad).contains(&x) {
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(x, 0.0), (x, n as f64)],
                    RGBColor(170, 170, 170).stroke_width(1),
                )))?;
            }
        }
        for (i, m) in r.methods.iter().enumerate() {
            let y = n as f64 - 0.5 - i as f64;
            let a = pick(m).iqm;
            let color = Palette99::pick(i).to_rgba();
            if a.lo.is_finite() && a.hi.is_finite() {
                chart.draw_series(std::iter::once(ErrorBar::new_horizontal(
                    y,
                    a.lo,
                    a.point,
                    a.hi,
                    color.stroke_width(3),
                    10,
                )))?;
            }
            chart.draw_series(std::iter::once(Circle::new((a.point, y), 6, color.filled())))?;
        }
    }
    root.present()?;
    Ok(())
}

//! A picture of an episode: the targets, the arm at several instants, and the tip's path.

use std::path::Path;

use plotters::prelude::*;

use super::analytic::tip;
use super::rollout::Rollout;

/// Draws `r` to a PNG at `path`.
pub fn render_png(r: &Rollout, path: &Path, title: &str) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (720, 760)).into_drawing_area();
    root.fill(&WHITE)?;
    let lim = 0.25;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(14)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(-lim..lim, -lim..lim)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").light_line_style(WHITE.mix(0.0)).draw()?;
    let c = &r.constants;
    // Reach circle.
    let reach = c.link_lengths[0] + c.link_lengths[1];
    chart.draw_series(LineSeries::new(
        (0..=180).map(|i| {
            let a = i as f64 / 180.0 * std::f64::consts::TAU;
            (reach * a.cos(), reach * a.sin())
        }),
        BLACK.mix(0.25),
    ))?;
    let train = RGBColor(31, 119, 180);
    let test = RGBColor(255, 127, 14);
    chart
        .draw_series(
            c.train_targets.iter().map(|&k| Rectangle::new(square(c.targets[k], 0.006), train.filled())),
        )?
        .label("train targets")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 10, y + 5)], train.filled()));
    chart
        .draw_series(
            c.test_targets.iter().map(|&k| Circle::new((c.targets[k][0], c.targets[k][1]), 6, test.filled())),
        )?
        .label("test targets")
        .legend(move |(x, y)| Circle::new((x + 5, y), 5, test.filled()));
    // Tip path.
    let path_pts: Vec<(f64, f64)> =
        std::iter::once(r.initial_tip).chain(r.steps.iter().map(|s| s.tip)).map(|p| (p[0], p[1])).collect();
    chart
        .draw_series(LineSeries::new(path_pts, RGBColor(44, 160, 44).stroke_width(2)))?
        .label("tip path")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(44, 160, 44).stroke_width(2)));
    // The arm at evenly spaced instants, darker later; the last pose solid.
    let states: Vec<[f64; 4]> =
        std::iter::once(r.initial_state).chain(r.steps.iter().map(|s| s.state)).collect();
    let n = states.len();
    let shown = 6.min(n);
    for i in 0..shown {
        let k = if shown == 1 { 0 } else { i * (n - 1) / (shown - 1) };
        let s = states[k];
        let elbow = (c.link_lengths[0] * s[0].cos(), c.link_lengths[0] * s[0].sin());
        let t = tip(c.link_lengths, s[0], s[1]);
        let alpha = 0.2 + 0.8 * (i as f64 + 1.0) / shown as f64;
        let style = BLACK.mix(alpha).stroke_width(if i + 1 == shown { 5 } else { 3 });
        chart.draw_series(LineSeries::new([(0.0, 0.0), elbow, (t[0], t[1])], style))?;
        chart.draw_series([Circle::new(elbow, 3, BLACK.mix(alpha).filled())])?;
    }
    chart.draw_series([Circle::new((0.0, 0.0), 5, BLACK.filled())])?;
    crate::plot::draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present()?;
    Ok(())
}

fn square(c: [f64; 2], h: f64) -> [(f64, f64); 2] {
    [(c[0] - h, c[1] - h), (c[0] + h, c[1] + h)]
}

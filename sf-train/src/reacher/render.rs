//! A picture of an episode: the targets (numbered), the arm at several instants, the tip's
//! path and end point, and the commanded target ringed.

use std::path::Path;

use plotters::prelude::*;

use super::analytic::tip;
use super::rollout::Rollout;
use crate::plot::{legend_height, legend_strip, Mark};

/// The distance from the episode's last tip position to target `k` (m); infinite for an unknown
/// target.
pub fn final_distance(r: &Rollout, k: usize) -> f64 {
    let tip = r.steps.last().map_or(r.initial_tip, |s| s.tip);
    r.constants.targets.get(k).map_or(f64::INFINITY, |t| (tip[0] - t[0]).hypot(tip[1] - t[1]))
}

/// Draws `r` to a PNG at `path`; `commanded` (a target index) is ringed and joined to the tip's
/// end point, so the picture shows how close the episode got.
pub fn render_png(r: &Rollout, path: &Path, title: &str, commanded: Option<usize>) -> anyhow::Result<()> {
    let (width, height) = (720, 760);
    let strip = legend_height(6, 20, width);
    let root = BitMapBackend::new(path, (width, height + strip)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(height);
    let lim = 0.25;
    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 18))
        .margin(14)
        .x_label_area_size(36)
        .y_label_area_size(48)
        .build_cartesian_2d(-lim..lim, -lim..lim)?;
    chart.configure_mesh().x_desc("x (m)").y_desc("y (m)").light_line_style(WHITE.mix(0.0)).draw()?;
    let c = &r.constants;
    let mut legend: Vec<(String, RGBAColor, Mark)> = Vec::new();
    // Reach circle.
    let reach = c.link_lengths[0] + c.link_lengths[1];
    chart.draw_series(LineSeries::new(
        (0..=180).map(|i| {
            let a = i as f64 / 180.0 * std::f64::consts::TAU;
            (reach * a.cos(), reach * a.sin())
        }),
        BLACK.mix(0.25),
    ))?;
    legend.push((format!("reach ({reach:.2} m)"), BLACK.mix(0.25), Mark::Line));
    let train = RGBColor(31, 119, 180);
    let test = RGBColor(255, 127, 14);
    chart.draw_series(
        c.train_targets.iter().map(|&k| Rectangle::new(square(c.targets[k], 0.006), train.filled())),
    )?;
    legend.push(("train targets".into(), train.to_rgba(), Mark::Square));
    chart.draw_series(
        c.test_targets.iter().map(|&k| Circle::new((c.targets[k][0], c.targets[k][1]), 6, test.filled())),
    )?;
    legend.push(("test targets".into(), test.to_rgba(), Mark::Dot));
    // Every target numbered, so an index in the title can be found.
    chart.draw_series(c.targets.iter().enumerate().map(|(k, t)| {
        Text::new(format!("{k}"), (t[0] + 0.008, t[1] + 0.016), ("sans-serif", 15).into_font())
    }))?;
    // Tip path.
    let green = RGBColor(44, 160, 44);
    let path_pts: Vec<(f64, f64)> =
        std::iter::once(r.initial_tip).chain(r.steps.iter().map(|s| s.tip)).map(|p| (p[0], p[1])).collect();
    chart.draw_series(LineSeries::new(path_pts, green.stroke_width(2)))?;
    legend.push(("tip path".into(), green.to_rgba(), Mark::Line));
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
    let end = r.steps.last().map_or(r.initial_tip, |s| s.tip);
    let red = RGBColor(214, 39, 40);
    if let Some((k, t)) = commanded.and_then(|k| c.targets.get(k).map(|t| (k, t))) {
        chart.draw_series([Circle::new((t[0], t[1]), 13, red.stroke_width(3))])?;
        chart.draw_series([PathElement::new(vec![(end[0], end[1]), (t[0], t[1])], red.mix(0.7))])?;
        legend.push((format!("commanded target {k}"), red.to_rgba(), Mark::Ring));
    }
    chart.draw_series([Cross::new((end[0], end[1]), 7, red.stroke_width(3))])?;
    legend.push(("tip at the end".into(), red.to_rgba(), Mark::Cross));
    legend_strip(&bottom, &legend)?;
    root.present()?;
    Ok(())
}

fn square(c: [f64; 2], h: f64) -> [(f64, f64); 2] {
    [(c[0] - h, c[1] - h), (c[0] + h, c[1] + h)]
}

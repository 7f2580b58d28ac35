//! `Q_w(s, ·)` over the action box of a continuous model, at a few states: what the greedy step
//! sees. Each panel is a heat map of `max_j Q_j(s, a)` over `a ∈ [−1, 1]²` from the blob's own
//! integers (the coefficients `sf-infer` computes, evaluated exactly), with the action the device
//! chooses and each policy's own box maximum marked.

use std::path::Path;

use plotters::prelude::*;
use plotters::style::colors::colormaps::ViridisRGB;
use sf_infer::action_box::{maximize, COEFFICIENTS, ONE};
use sf_infer::{Input, Model};

use super::{legend_height, legend_strip, Mark};
use crate::quant::report::{HostFolded, HostScratch};

/// One panel: the Q surface at one state, and the points marked on it.
#[derive(Debug, Clone)]
pub struct BoxPanel {
    /// Title, e.g. the step of the episode.
    pub title: String,
    /// `n × n` values of `max_j Q_j(s, a)` in real units, row-major with `a2` ascending over
    /// rows and `a1` ascending within a row, on the grid `−1 + 2i/(n − 1)`.
    pub q: Vec<f64>,
    /// The grid's points per side.
    pub n: usize,
    /// The decision's action.
    pub chosen: [f64; 2],
    /// Each policy's box maximum, by policy index.
    pub policy_maxima: Vec<[f64; 2]>,
}

/// The panel of `model` (continuous) for the folded task at the observation `obs`.
pub fn panel(
    model: &Model<'_>,
    folded: &HostFolded,
    obs: &[i16],
    n: usize,
    title: String,
) -> anyhow::Result<BoxPanel> {
    anyhow::ensure!(n >= 2, "a grid needs at least 2 points per side");
    let mut scratch = HostScratch::new();
    let input = Input::Observation(obs);
    let d = model.decide_continuous_folded(input, folded, &mut scratch).map_err(anyhow::Error::msg)?;
    let lsb = 2f64.powi(-i32::from(model.q_frac_bits()));
    let one = f64::from(ONE);
    let mut coefficients = Vec::new();
    let mut policy_maxima = Vec::new();
    for j in 0..model.policies() {
        let mut c = [0i64; COEFFICIENTS];
        model.q_values_folded(j, input, folded, &mut scratch, &mut c).map_err(anyhow::Error::msg)?;
        let m = maximize(&c).map_err(anyhow::Error::msg)?;
        policy_maxima.push([f64::from(m.action[0]) / one, f64::from(m.action[1]) / one]);
        coefficients.push(c.map(|k| k as f64 * lsb));
    }
    let at = |i: usize| -1.0 + 2.0 * i as f64 / (n - 1) as f64;
    let q = (0..n * n)
        .map(|k| {
            let (x, y) = (at(k % n), at(k / n));
            coefficients
                .iter()
                .map(|c| c[0] + c[1] * x + c[2] * y + c[3] * x * x + c[4] * x * y + c[5] * y * y)
                .fold(f64::NEG_INFINITY, f64::max)
        })
        .collect();
    let chosen = [f64::from(d.action[0]) / one, f64::from(d.action[1]) / one];
    Ok(BoxPanel { title, q, n, chosen, policy_maxima })
}

/// Draws `panels` side by side, each on its own colour scale (its range in its title), with one
/// legend strip below.
pub fn draw(path: &Path, title: &str, panels: &[BoxPanel]) -> anyhow::Result<()> {
    anyhow::ensure!(!panels.is_empty(), "no states to plot");
    let side = 360u32;
    let width = side * panels.len() as u32;
    let policies = panels.iter().map(|p| p.policy_maxima.len()).max().unwrap_or(0);
    let mut entries =
        vec![("the device's action (GPI over the box)".to_string(), BLACK.to_rgba(), Mark::Cross)];
    for j in 0..policies {
        entries.push((format!("policy {j}'s box maximum"), Palette99::pick(j).to_rgba(), Mark::Ring));
    }
    let strip = legend_height(entries.len(), super::longest(entries.iter().map(|e| &e.0)), width);
    let root = BitMapBackend::new(path, (width, side + 40 + strip)).into_drawing_area();
    root.fill(&WHITE)?;
    let (head, rest) = root.split_vertically(40);
    head.titled(title, ("sans-serif", 20))?;
    let (body, legend) = rest.split_vertically(side);
    for (area, p) in body.split_evenly((1, panels.len())).iter().zip(panels) {
        let (lo, hi) = p.q.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{}: Q {lo:.3} to {hi:.3}", p.title), ("sans-serif", 14))
            .margin(8)
            .x_label_area_size(30)
            .y_label_area_size(36)
            .build_cartesian_2d(-1.0..1.0, -1.0..1.0)?;
        chart.configure_mesh().disable_mesh().x_desc("shoulder torque a1").y_desc("elbow a2").draw()?;
        let cell = 2.0 / (p.n - 1) as f64;
        let span = (hi - lo).max(f64::MIN_POSITIVE);
        chart.draw_series(p.q.iter().enumerate().map(|(k, &v)| {
            let (x, y) = (-1.0 + cell * (k % p.n) as f64, -1.0 + cell * (k / p.n) as f64);
            let color = ViridisRGB.get_color(((v - lo) / span) as f32);
            Rectangle::new(
                [(x - cell / 2.0, y - cell / 2.0), (x + cell / 2.0, y + cell / 2.0)],
                color.filled(),
            )
        }))?;
        for (j, a) in p.policy_maxima.iter().enumerate() {
            chart.draw_series(std::iter::once(Circle::new(
                (a[0], a[1]),
                9,
                Palette99::pick(j).stroke_width(3),
            )))?;
        }
        chart.draw_series(std::iter::once(Cross::new(
            (p.chosen[0], p.chosen[1]),
            8,
            BLACK.stroke_width(3),
        )))?;
    }
    legend_strip(&legend, &entries)?;
    root.present()?;
    Ok(())
}

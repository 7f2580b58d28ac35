//! `sf-train reacher q-box`: `Q_w(s, ·)` over the action box of a continuous blob, at a few
//! states of one episode the blob drives, as a picture.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use sf_infer::{Input, Model, ModelKind};
use sf_train::deep::eval::eval_seed;
use sf_train::env::Env;
use sf_train::plot::action_box::{draw, panel};
use sf_train::quant::report::HostFolded;
use sf_train::quant::{obs_fixed, w_fixed};
use sf_train::reacher::config::{ReacherConfig, FEATURES, TARGETS};
use sf_train::reacher::env::Reacher;

/// `sf-train reacher q-box`.
#[derive(clap::Args)]
pub struct QBoxCli {
    /// A continuous blob (kind 4), e.g. from `sf-train reacher export` of a continuous run.
    #[arg(long)]
    pub blob: PathBuf,
    /// The task: target k's one-hot w (0..=11).
    #[arg(long, value_parser = clap::value_parser!(u8).range(0..12))]
    pub target: u8,
    /// States to plot, evenly spaced over the episode.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u8).range(1..=8))]
    pub states: u8,
    /// Episode seed, as `reacher eval`'s first episode of this seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Grid points per side of the box.
    #[arg(long, default_value_t = 61, value_parser = clap::value_parser!(u16).range(2..=401))]
    pub grid: u16,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn q_box(a: &QBoxCli) -> anyhow::Result<ExitCode> {
    sf_train::outfile::check(&a.out, "--out")?;
    let bytes = std::fs::read(&a.blob).with_context(|| format!("--blob {}", a.blob.display()))?;
    let model = Model::from_bytes(&bytes).map_err(|e| anyhow::anyhow!("--blob {}: {e}", a.blob.display()))?;
    anyhow::ensure!(
        model.kind() == ModelKind::Continuous,
        "--blob {} is a {:?} model; q-box plots a continuous one (kind 4)",
        a.blob.display(),
        model.kind()
    );
    anyhow::ensure!(model.features() == FEATURES, "--blob {} is not a reacher model", a.blob.display());
    let frac = model.obs_frac_bits().context("a continuous model takes observations")?;
    let k = usize::from(a.target);
    let w: Vec<f64> = (0..FEATURES).map(|i| if i == k { 1.0 } else { 0.0 }).collect();
    let task = model.task(&w_fixed(&w, model.w_frac_bits())?).map_err(anyhow::Error::msg)?;
    let mut folded = Box::new(HostFolded::new());
    model.fold_task(&task, &mut *folded).map_err(anyhow::Error::msg)?;
    // One episode driven by the blob; the plotted states are evenly spaced along it.
    let mut env = Reacher::new(ReacherConfig::default()).map_err(anyhow::Error::msg)?;
    let mut obs = env.reset(eval_seed(a.seed, 0));
    let steps = env.config().episode_steps;
    let every = (steps / usize::from(a.states)).max(1);
    let mut panels = Vec::new();
    let mut phi = [0.0; FEATURES];
    let mut scratch = sf_train::quant::report::HostScratch::new();
    for t in 0..steps {
        let x = obs_fixed(&obs, frac)?;
        if t % every == 0 && panels.len() < usize::from(a.states) {
            let title = format!("step {t}, tip {:.1} cm off target", 100.0 * distance(env.tip(), TARGETS[k]));
            panels.push(panel(&model, &folded, &x, usize::from(a.grid), title)?);
        }
        let d = model
            .decide_continuous_folded(Input::Observation(&x), &*folded, &mut scratch)
            .map_err(anyhow::Error::msg)?;
        let one = f64::from(sf_infer::action_box::ONE);
        let act = [f64::from(d.action[0]) / one, f64::from(d.action[1]) / one];
        let (next, done) = env.step_continuous(act, &mut phi)?;
        if done {
            break;
        }
        obs = next;
    }
    let name =
        a.blob.file_name().map_or_else(|| a.blob.display().to_string(), |n| n.to_string_lossy().into_owned());
    let title = format!("Q_w(s, a) over the torque box, task {k}: {name}");
    draw(&a.out, &title, &panels)?;
    eprintln!("wrote {} ({} states)", a.out.display(), panels.len());
    Ok(ExitCode::SUCCESS)
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

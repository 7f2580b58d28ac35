//! Adaptation to a new task: a finished transfer run learns task w, starting from GPI zero-shot
//! (the seed's "further learning and adapting the successor features toward the optimal policy
//! in the new environment"; Barreto et al. 2017, Fig. 3).
//!
//! The adapted run is an ordinary run with one more task: `tasks ++ [w]`, its clock at the start
//! of that task (`step = P · N` for P old tasks and N = `--steps`), so the loop, its learning
//! curve, checkpoints, `--resume`, the NaN stop and the progress output are `train`'s own.
//!
//! - **SF-DQN** (SFDQN's way): a new ψ̂_{P}(s, a) for w, one more head on the shared trunk,
//!   trained with ε-greedy GPI over the old policies and itself as the behaviour, while every
//!   old head keeps its own targets. The new head starts as a copy of the old head that GPI
//!   picks most often at w on the replay's states, so a duplicated candidate changes no
//!   maximum: at step 0 the behaviour *is* zero-shot GPI, and the curve starts at its return.
//! - **USFA** (fine-tuned at z = w): the same network, w added to the candidates and to D_z's
//!   training share, so its updates now train ψ̂(·, ·, w) on targets at z = w.
//!
//! The replay buffer of the source run comes along (the old policies' SFs keep training on
//! their data, and the new task's SFs learn off-policy from it too).

use std::collections::HashMap;
use std::path::Path;

use candle_core::Tensor;

use super::{episode_seed, Trainer};
use crate::deep::checkpoint::{self, EvalPoint};
use crate::deep::method::Objective;
use crate::deep::policy::SfPolicy;
use crate::deep::replay::Replay;
use crate::env::Env;

/// What `reacher adapt` changes in the source run's configuration.
#[derive(Debug, Clone)]
pub struct AdaptSettings {
    /// The new task (12 weights).
    pub w: Vec<f64>,
    /// Environment steps of adaptation.
    pub steps: usize,
    /// The run's seed (its stream, its episodes and its evaluation episodes); default: the
    /// source run's.
    pub seed: Option<u64>,
    /// Steps between two points of the learning curve.
    pub eval_every: usize,
    /// Episodes per point.
    pub eval_episodes: usize,
}

impl Trainer {
    /// A run that adapts the finished run `source` to `settings.w`, writing to `out`.
    pub fn adapt(
        source: &Path,
        settings: &AdaptSettings,
        out: &Path,
        command: String,
    ) -> anyhow::Result<Trainer> {
        let dir = checkpoint::resolve(source)?;
        let meta = checkpoint::read_meta(&dir)?;
        anyhow::ensure!(
            meta.kind == "sfdqn" || meta.kind == "usfa",
            "--checkpoint {}: a {} run has no successor features to adapt; give an SF-DQN or USFA run",
            source.display(),
            meta.kind
        );
        anyhow::ensure!(
            meta.shape.action_space.is_discrete(),
            "--checkpoint {}: adaptation is built for discrete actions; this run is continuous",
            source.display()
        );
        anyhow::ensure!(
            meta.step >= meta.total_steps(),
            "--checkpoint {}: the run stopped at step {} of {}; finish it first (`reacher train --resume`)",
            source.display(),
            meta.step,
            meta.total_steps()
        );
        anyhow::ensure!(settings.steps > 0, "--steps 0: give at least 1");
        anyhow::ensure!(settings.eval_every > 0, "--eval-every 0: give at least 1");
        anyhow::ensure!(settings.eval_episodes > 0, "--eval-episodes 0: give at least 1");
        let replay_path = dir.join(checkpoint::REPLAY_FILE);
        anyhow::ensure!(
            replay_path.exists(),
            "--checkpoint {} has no {}: adaptation continues the run's replay buffer; give the run's newest checkpoint",
            dir.display(),
            checkpoint::REPLAY_FILE
        );
        let old = meta.tasks.len();
        let mut cfg = meta.config.clone();
        cfg.steps_per_task = settings.steps;
        cfg.seed = settings.seed.unwrap_or(cfg.seed);
        cfg.eval_every = settings.eval_every;
        cfg.eval_episodes = settings.eval_episodes;
        // Each checkpoint writes the replay buffer (60 MB after a 400k-step run), so an
        // adaptation keeps at most a few: every 25 000 steps, or the source's period if longer.
        cfg.checkpoint_every = cfg.checkpoint_every.max(25_000).min(settings.steps);
        // A universal network adapts by acting on w itself (GPI over its candidates at w).
        if let Some(u) = cfg.usfa.as_mut() {
            u.behaviour = crate::deep::usfa::behaviour::Behaviour::Train;
        }
        let mut tasks = meta.tasks.clone();
        tasks.push(settings.w.clone());
        let mut t = Trainer::new(cfg, Objective::Sf(tasks), out, command)?;
        let load = |name: &str| -> anyhow::Result<HashMap<String, Tensor>> {
            Ok(candle_core::safetensors::load(dir.join(name), &candle_core::Device::Cpu)?)
        };
        let (mut online, mut target) = (load("online.safetensors")?, load("target.safetensors")?);
        let shape = &t.method.spec().shape;
        t.replay = Replay::load(&replay_path, t.cfg.replay, shape.features, shape.action_space)?;
        if meta.kind == "sfdqn" {
            let policy = SfPolicy::from_vars(&vars_of(&online, &meta.shape)?, &meta.shape)?;
            let j = most_chosen_source(&policy, &meta.tasks, &t.replay, &settings.w);
            let per_policy = meta.shape.layout == crate::deep::config::Layout::PerPolicy;
            for map in [&mut online, &mut target] {
                copy_head(map, j, old, per_policy)?;
            }
        }
        t.method.learner_mut().set_weights(&online, &target)?;
        t.step = old * settings.steps;
        t.updates = meta.updates;
        t.obs = t.env.reset(episode_seed(t.cfg.seed, t.step as u64));
        // The curve's first point: zero-shot GPI (the new candidate changes no maximum yet).
        let r = t.method.evaluate(old)?;
        t.history.push(EvalPoint { step: t.step, task: old, eval_return: r, loss: f64::NAN });
        Ok(t)
    }
}

/// The weights of `map` as a `VarMap` of `shape`, to read them as a policy.
fn vars_of(
    map: &HashMap<String, Tensor>,
    shape: &crate::deep::net::NetShape,
) -> anyhow::Result<candle_nn::VarMap> {
    let vars = candle_nn::VarMap::new();
    let _net = crate::deep::net::SfNet::new(&vars, shape.clone())?;
    for (name, var) in vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?.iter() {
        let t = map.get(name).ok_or_else(|| anyhow::anyhow!("the checkpoint has no tensor {name}"))?;
        var.set(t)?;
    }
    Ok(vars)
}

/// The old head `j` whose `max_a ψ̂_j(s, a)ᵀw` is largest most often over (about 4096 of) the
/// replay's (next) states: the source that zero-shot GPI leans on at w. Ties go to the lower index.
fn most_chosen_source(policy: &SfPolicy, tasks: &[Vec<f64>], replay: &Replay, w: &[f64]) -> usize {
    let (p, a, d) = (tasks.len(), policy.shape.actions, policy.shape.features);
    let obs_dim = policy.shape.obs_inputs();
    let obs = replay.next_observations();
    let n = obs.len() / obs_dim;
    let stride = (n / 4096).max(1);
    let mut wins = vec![0usize; p];
    for s in (0..n).step_by(stride) {
        let x: Vec<f64> = obs[s * obs_dim..(s + 1) * obs_dim].iter().map(|&v| f64::from(v)).collect();
        let psi = policy.psi(&x);
        let value = |j: usize| {
            (0..a)
                .map(|k| (0..d).map(|f| f64::from(psi[(j * a + k) * d + f]) * w[f]).sum::<f64>())
                .fold(f64::NEG_INFINITY, f64::max)
        };
        let best = (0..p).fold(0, |b, j| if value(j) > value(b) { j } else { b });
        wins[best] += 1;
    }
    (0..p).fold(0, |b, j| if wins[j] > wins[b] { j } else { b })
}

/// Adds policy `to` to `map` as a copy of policy `from`: its head, its dueling value head if
/// any, and with one trunk per policy its trunk.
fn copy_head(
    map: &mut HashMap<String, Tensor>,
    from: usize,
    to: usize,
    per_policy: bool,
) -> anyhow::Result<()> {
    let mut prefixes = vec![format!("head{from}."), format!("value{from}.")];
    if per_policy {
        prefixes.push(format!("trunk{from}."));
    }
    let names: Vec<String> =
        map.keys().filter(|k| prefixes.iter().any(|p| k.starts_with(p.as_str()))).cloned().collect();
    anyhow::ensure!(!names.is_empty(), "the checkpoint has no head{from}");
    for name in names {
        let (kind, rest) = name.split_once('.').unwrap_or((&name, ""));
        let new = format!("{}{to}.{rest}", kind.trim_end_matches(|c: char| c.is_ascii_digit()));
        let t = map[&name].copy()?;
        map.insert(new, t);
    }
    Ok(())
}

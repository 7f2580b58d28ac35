//! Universal successor features (USFA, Borsa et al. 2019): one network ψ̂(s, a, z) for every
//! task vector z, trained on task vectors drawn from D_z ([`dz`]).
//!
//! The network is SF-DQN's shared trunk with one plain head, its input the observation with z
//! appended (`[s; z]`, 6 + 12 inputs). Concatenation is chosen because it quantizes as well as
//! the observation does: z is constant for a task, so its first-layer contribution `W_z z + b`
//! is a per-candidate bias that the device folds at `SetTask` in integer arithmetic, and every
//! candidate costs one trunk pass over the 6 observation inputs — no multiplicative
//! conditioning whose product would need a second quantization scale.
//!
//! Each update draws `z_per_sample` task vectors for every sampled transition and regresses
//! `ψ̂(s, a, z)` on `φ + γ ψ̂⁻(s', a'_z, z)`, `a'_z = argmax_a ψ̂⁻(s', a, z)ᵀ z`: for each z an
//! off-policy SF-DQN target of the policy greedy for z. By default data are collected exactly as
//! SF-DQN collects them, ε-greedy GPI over the training tasks; `usfa.behaviour` makes a share of
//! the episodes act on a z of their own ([`behaviour`]).
//!
//! As a [`Method`] it shares everything with SF-DQN but its shape, its targets and its
//! evaluation, which are all in this file: its behaviour and evaluation run the network at the
//! candidates `w_0 … w_i` (the training tasks so far) and take GPI over them, as SF-DQN takes it
//! over its policies, so the two are compared on equal terms. It has no fixed source policies,
//! hence no settling.

pub mod behaviour;
pub mod dz;

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub use dz::{max_test_cosine, UsfaConfig};

use super::config::TrainConfig;
use super::eval::mean_return;
use super::fastmlp::Bootstrap;
use super::learner::{bootstrap, Learner};
use super::method::{Action, Method, Objective, Spec, Update};
use super::net::NetShape;
use super::policy::gpi_argmax;
use super::replay::Batch;
use super::sfdqn::Settling;
use crate::reacher::config::{ACTIONS, FEATURES, OBS_DIM};
use crate::reacher::env::Observation;

/// A universal network ψ̂(s, a, z) and its D_z.
pub struct Usfa {
    spec: Spec,
    cfg: TrainConfig,
    dz: UsfaConfig,
    pub(crate) learner: Learner,
    /// The behaviour task of the episode in progress, when it is not the training task.
    episode_z: Option<Vec<f64>>,
}

impl Usfa {
    /// A universal network for the tasks of `Objective::Sf` (the candidates of its GPI, and
    /// D_z's training share); a DQN baseline is refused.
    pub fn new(cfg: &TrainConfig, objective: Objective) -> anyhow::Result<Usfa> {
        let tasks = match objective {
            Objective::Sf(ws) => ws,
            Objective::Dqn(_) => anyhow::bail!("a DQN baseline is not a universal network"),
        };
        // One head on `[observation; z]`.
        let shape = NetShape {
            inputs: OBS_DIM + FEATURES,
            hidden: cfg.hidden.clone(),
            policies: 1,
            actions: ACTIONS,
            features: FEATURES,
            layout: cfg.layout,
            head: cfg.head,
            task_inputs: FEATURES,
            action_space: Default::default(),
        };
        let learner = Learner::new(cfg, shape.clone(), &tasks)?;
        Ok(Usfa {
            spec: Spec { kind: "usfa", shape, tasks, dqn_task: None },
            cfg: cfg.clone(),
            dz: cfg.usfa.clone().unwrap_or_default(),
            learner,
            episode_z: None,
        })
    }

    /// `z_per_sample` task vectors from D_z for each transition of a minibatch of `b`.
    pub(crate) fn draw(&self, b: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
        (0..b * self.dz.z_per_sample).map(|_| self.dz.sample(&self.spec.tasks, rng)).collect()
    }
}

impl Method for Usfa {
    fn spec(&self) -> &Spec {
        &self.spec
    }

    fn random_action(&self, rng: &mut ChaCha8Rng) -> Action {
        Action::Index(rng.random_range(0..ACTIONS))
    }

    fn begin_episode(&mut self, task: usize, rng: &mut ChaCha8Rng) {
        self.episode_z = self.dz.behaviour_task(&self.spec.tasks[task], rng);
    }

    /// ε-greedy GPI over the candidates `w_0 … w_i`, evaluated at `w_i`: the network at
    /// `[obs; w_j]`, one block each. In an episode with its own behaviour task z, GPI over
    /// `{z} ∪ {w_0 … w_i}` evaluated at z.
    fn act(&self, obs: &Observation, i: usize, epsilon: f64, rng: &mut ChaCha8Rng) -> anyhow::Result<Action> {
        if rng.random::<f64>() < epsilon {
            return Ok(self.random_action(rng));
        }
        let trained = &self.spec.tasks[..=i];
        let (at, own) = match &self.episode_z {
            Some(z) => (z, Some(z)),
            None => (&self.spec.tasks[i], None),
        };
        let mut psi = Vec::new();
        for z in own.into_iter().chain(trained) {
            let x: Vec<f32> = obs.iter().map(|&v| v as f32).chain(z.iter().map(|&v| v as f32)).collect();
            psi.extend(self.learner.psi(x, 0)?);
        }
        let (d, n) = (self.spec.shape.features, trained.len() + usize::from(own.is_some()));
        Ok(Action::Index(gpi_argmax(&psi, ACTIONS, d, at, 0..n).1))
    }

    /// Every transition of `batch` with `z_per_sample` task vectors from D_z, each bootstrapped
    /// greedily for its own z.
    fn update(&mut self, batch: Batch, u: Update<'_>) -> anyhow::Result<f64> {
        let zs = self.draw(batch.action.len(), u.rng);
        let (rows, z) = expand(&batch, &zs);
        if self.learner.is_fast() {
            return self.learner.descend_fast(&rows, 1, Bootstrap::PerRow(&z), &u);
        }
        let n = rows.action.len();
        let next = Tensor::from_slice(&rows.next_obs, (n, self.spec.shape.inputs), &Device::Cpu)?;
        let next_psi = self.learner.target_psi(&next)?;
        let w = Tensor::from_vec(z, (n, 1, 1, self.spec.shape.features), &Device::Cpu)?;
        let boot = bootstrap(&next_psi, &next_psi, &w)?;
        self.learner.descend(&rows, &boot, 1, &u)
    }

    /// GPI over the training tasks so far as candidates, as the behaviour acts.
    fn evaluate(&self, i: usize) -> anyhow::Result<f64> {
        let policy = self.learner.policy()?.with_candidates(&self.spec.tasks[..=i])?;
        let (tasks, d) = (&self.spec.tasks, self.spec.shape.features);
        let choose = |psi: &[f32]| gpi_argmax(psi, ACTIONS, d, &tasks[i], 0..=i).1;
        let cfg = &self.cfg;
        Ok(mean_return(
            &policy,
            &cfg.reacher,
            &tasks[i],
            cfg.eval_episodes,
            cfg.seed,
            cfg.epsilon_test,
            choose,
        ))
    }

    fn learner(&self) -> &Learner {
        &self.learner
    }

    fn learner_mut(&mut self) -> &mut Learner {
        &mut self.learner
    }

    fn settling(&mut self) -> Result<&mut dyn Settling, &'static str> {
        Err("settling fits the SFs of fixed source policies; a universal network has no fixed ones")
    }
}

/// The minibatch a universal network trains on: each transition of `batch` once per task
/// vector, transition `r` with `zs[r·K .. (r+1)·K]` (K = `zs.len() / B`), z appended to both
/// observations; and the task vectors as `[B·K][d]` for [`Bootstrap::PerRow`].
///
/// [`Bootstrap::PerRow`]: crate::deep::fastmlp::Bootstrap::PerRow
pub fn expand(batch: &Batch, zs: &[Vec<f64>]) -> (Batch, Vec<f32>) {
    let b = batch.action.len();
    let per = zs.len() / b.max(1);
    let (obs_dim, d) = (batch.obs.len() / b.max(1), batch.phi.len() / b.max(1));
    let rows = b * per;
    let mut out = Batch {
        obs: Vec::with_capacity(rows * (obs_dim + FEATURES)),
        action: Vec::with_capacity(rows),
        action_box: Vec::new(),
        phi: Vec::with_capacity(rows * d),
        next_obs: Vec::with_capacity(rows * (obs_dim + FEATURES)),
    };
    let mut z_rows = Vec::with_capacity(rows * FEATURES);
    for (i, z) in zs.iter().enumerate() {
        let r = i / per;
        let z32: Vec<f32> = z.iter().map(|&v| v as f32).collect();
        out.obs.extend_from_slice(&batch.obs[r * obs_dim..(r + 1) * obs_dim]);
        out.obs.extend_from_slice(&z32);
        out.next_obs.extend_from_slice(&batch.next_obs[r * obs_dim..(r + 1) * obs_dim]);
        out.next_obs.extend_from_slice(&z32);
        out.action.push(batch.action[r]);
        out.phi.extend_from_slice(&batch.phi[r * d..(r + 1) * d]);
        z_rows.extend_from_slice(&z32);
    }
    (out, z_rows)
}

/// The candidate set C = {w} ∪ {w_j} of USFA-GPI, w first.
pub fn candidates(w: &[f64], sources: &[Vec<f64>]) -> Vec<Vec<f64>> {
    std::iter::once(w.to_vec()).chain(sources.iter().cloned()).collect()
}

#[cfg(test)]
mod tests;

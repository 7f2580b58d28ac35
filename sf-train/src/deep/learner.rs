//! The networks every method trains: online and target SF networks, Adam, and the fast update.
//!
//! SF-DQN and USFA differ in their targets, not in how a target becomes a step: both regress
//! `ψ̂(s, a)` on `φ + γ·boot` with one semi-gradient Adam step, sync the target network hard on
//! a period, and run either on candle's autograd (the reference) or on `fastmlp` (the same math,
//! several times faster). That shared half lives here, once, so a method supplies only `boot`
//! (or, on the fast path, a [`Bootstrap`] rule) and the two backends stay interchangeable.
//!
//! The weights' names in `online`/`target` are the checkpoint's; with the fast update in use
//! it owns the weights, and the var maps are brought up to date ([`Learner::sync_vars`]) only
//! where something reads them by name: checkpoints, export, evaluation.

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};

use super::config::{ActionSpace, Backend, TrainConfig};
use super::fastmlp::{self, Bootstrap, FastSf};
use super::method::{NotFinite, Update};
use super::net::{all_finite, copy_vars, seeded_init, NetShape, SfNet};
use super::policy::SfPolicy;
use super::replay::Batch;
use crate::reacher::config::OBS_DIM;

/// Online and target networks, their optimizer, and the fast update when it applies.
pub struct Learner {
    /// The network's shape.
    pub shape: NetShape,
    /// Task weights per policy (the fast update folds them into its greedy target).
    tasks: Vec<Vec<f64>>,
    gamma: f64,
    target_sync: usize,
    pub(crate) online: VarMap,
    pub(crate) net: SfNet,
    pub(crate) target: VarMap,
    pub(crate) target_net: SfNet,
    opt: AdamW,
    /// The fast update, when the network is one it implements; then it owns the weights and
    /// `online`/`target` are brought up to date (`sync_vars`) only where they are read.
    pub(crate) fast: Option<FastSf>,
}

impl Learner {
    /// Fresh networks of `shape` seeded by `cfg.seed`, the target a copy of the online one.
    pub fn new(cfg: &TrainConfig, shape: NetShape, tasks: &[Vec<f64>]) -> anyhow::Result<Learner> {
        let online = VarMap::new();
        let net = SfNet::new(&online, shape.clone())?;
        seeded_init(&online, cfg.seed)?;
        let target = VarMap::new();
        let target_net = SfNet::new(&target, shape.clone())?;
        copy_vars(&online, &target)?;
        let opt = AdamW::new(
            online.all_vars(),
            ParamsAdamW { lr: cfg.lr, weight_decay: 0.0, ..ParamsAdamW::default() },
        )?;
        let fast = match (cfg.backend, fastmlp::unsupported(&shape, cfg.double_target)) {
            (Backend::Fast, None) => Some(FastSf::from_vars(&shape, tasks, &online, &target)?),
            _ => None,
        };
        Ok(Learner {
            shape,
            tasks: tasks.to_vec(),
            gamma: cfg.gamma,
            target_sync: cfg.target_sync,
            online,
            net,
            target,
            target_net,
            opt,
            fast,
        })
    }

    /// Loads a checkpoint directory's `online.safetensors` and `target.safetensors`. Adam's
    /// moments are not in a checkpoint (candle's `AdamW` does not expose them): they restart.
    pub fn load(&mut self, dir: &std::path::Path) -> anyhow::Result<()> {
        self.online.load(dir.join("online.safetensors"))?;
        self.target.load(dir.join("target.safetensors"))?;
        if self.fast.is_some() {
            self.fast = Some(FastSf::from_vars(&self.shape, &self.tasks, &self.online, &self.target)?);
        }
        Ok(())
    }

    /// Sets the online and target weights from tensors by checkpoint name; every variable of
    /// the network must be among them (extra tensors are an error too, so nothing is dropped
    /// unseen). Adam's moments restart, as after [`Learner::load`].
    pub fn set_weights(
        &mut self,
        online: &std::collections::HashMap<String, Tensor>,
        target: &std::collections::HashMap<String, Tensor>,
    ) -> anyhow::Result<()> {
        for (vars, map) in [(&self.online, online), (&self.target, target)] {
            let data = vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
            anyhow::ensure!(
                data.len() == map.len(),
                "{} tensors for a network of {} variables",
                map.len(),
                data.len()
            );
            for (name, var) in data.iter() {
                let t = map.get(name).ok_or_else(|| anyhow::anyhow!("no tensor {name} for the network"))?;
                var.set(t)?;
            }
        }
        if self.fast.is_some() {
            self.fast = Some(FastSf::from_vars(&self.shape, &self.tasks, &self.online, &self.target)?);
        }
        Ok(())
    }

    /// ψ̂ of the online network at one input row `x` (`shape.inputs` long), flattened
    /// `(j·A + a)·d + k`; the fast update computes only policies `0..=last`.
    pub fn psi(&self, x: Vec<f32>, last: usize) -> anyhow::Result<Vec<f32>> {
        Ok(match &self.fast {
            Some(f) => f.psi(&x, last),
            None => self
                .net
                .forward(&Tensor::from_vec(x, (1, self.shape.inputs), &Device::Cpu)?)?
                .flatten_all()?
                .to_vec1()?,
        })
    }

    /// One semi-gradient step on `(ψ̂_j(s, a) − φ − γ boot_j)²` over the first `active`
    /// policies, `boot` being `[B, P, d]`; syncs the target network on its period.
    pub fn descend(
        &mut self,
        batch: &Batch,
        boot: &Tensor,
        active: usize,
        u: &Update,
    ) -> anyhow::Result<f64> {
        let mut loss = self.candle_loss(batch, boot, active)?;
        if u.poison {
            loss = (loss * f64::NAN)?;
        }
        let value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
        if !value.is_finite() {
            return Err(NotFinite("loss").into());
        }
        self.opt.set_learning_rate(u.lr);
        self.opt.backward_step(&loss)?;
        if (u.index + 1).is_multiple_of(self.target_sync) {
            copy_vars(&self.online, &self.target)?;
        }
        Ok(value)
    }

    /// The loss of [`Learner::descend`] as a candle graph over the online variables.
    pub(crate) fn candle_loss(
        &self,
        batch: &Batch,
        boot: &Tensor,
        active: usize,
    ) -> candle_core::Result<Tensor> {
        let (b, p, d) = (batch.next_obs.len() / self.shape.inputs, self.shape.policies, self.shape.features);
        let dev = Device::Cpu;
        let obs = Tensor::from_slice(&batch.obs, (b, self.shape.inputs), &dev)?;
        let phi = Tensor::from_slice(&batch.phi, (b, 1, d), &dev)?;
        let pred = self.at_actions(&self.net.forward(&obs)?, batch)?;
        let y = phi.broadcast_add(&(boot * self.gamma)?)?;
        let mask: Vec<f32> = (0..p).map(|j| if j < active { 1.0 } else { 0.0 }).collect();
        let mask = Tensor::from_vec(mask, (1, p, 1), &dev)?;
        let err = (pred - y)?.sqr()?.broadcast_mul(&mask)?;
        err.sum_all()? / (b * active * d) as f64
    }

    /// ψ̂(s, a) at each sample's stored action, `[B, P, d]`, from a network output `out` of
    /// `[B, P, A, d]`: the row of the action's index; for a continuous network the head's
    /// coefficients contracted with the quadratic basis of the stored torque,
    /// `ψ̂_j(s, a)_f = Σ_k C_j,kf(s)·B_k(a)` ([`super::continuous::basis`]).
    pub(crate) fn at_actions(&self, out: &Tensor, batch: &Batch) -> candle_core::Result<Tensor> {
        let (b, p, a, d) = out.dims4()?;
        match self.shape.action_space {
            ActionSpace::Discrete => {
                let act = Tensor::from_slice(&batch.action, (b, 1, 1, 1), &Device::Cpu)?
                    .broadcast_as((b, p, 1, d))?;
                out.gather(&act.contiguous()?, 2)?.squeeze(2)
            }
            ActionSpace::Continuous => {
                let basis: Vec<f32> = batch
                    .action_box
                    .chunks_exact(2)
                    .flat_map(|x| {
                        super::continuous::basis([f64::from(x[0]), f64::from(x[1])]).map(|v| v as f32)
                    })
                    .collect();
                let basis = Tensor::from_vec(basis, (b, 1, a, 1), &Device::Cpu)?;
                out.broadcast_mul(&basis)?.sum(2)
            }
        }
    }

    /// [`Learner::descend`] by the fast update, the bootstrap action chosen by `boot`.
    pub fn descend_fast(
        &mut self,
        batch: &Batch,
        active: usize,
        boot: Bootstrap,
        u: &Update,
    ) -> anyhow::Result<f64> {
        let Some(f) = self.fast.as_mut() else { anyhow::bail!("the fast update is not in use") };
        let mut value = f64::from(f.loss(batch, active, self.gamma, boot));
        if u.poison {
            value *= f64::NAN;
        }
        if !value.is_finite() {
            return Err(NotFinite("loss").into());
        }
        f.descend(u.lr);
        if (u.index + 1).is_multiple_of(self.target_sync) {
            f.sync_target();
        }
        Ok(value)
    }

    /// The target network's ψ̂ at `inputs`, `[B, P, A, d]`, cut from the graph.
    pub fn target_psi(&self, inputs: &Tensor) -> candle_core::Result<Tensor> {
        Ok(self.target_net.forward(inputs)?.detach())
    }

    /// The online network's ψ̂ at `inputs`, `[B, P, A, d]`, cut from the graph.
    pub fn online_psi(&self, inputs: &Tensor) -> candle_core::Result<Tensor> {
        Ok(self.net.forward(inputs)?.detach())
    }

    /// True when the fast update is in use.
    pub fn is_fast(&self) -> bool {
        self.fast.is_some()
    }

    /// The fast update, when in use.
    pub(crate) fn fast_mut(&mut self) -> Option<&mut FastSf> {
        self.fast.as_mut()
    }

    /// Which update is in use: "fast" or "candle" (configured, or the fallback).
    pub fn backend(&self) -> &'static str {
        if self.fast.is_some() {
            "fast"
        } else {
            "candle"
        }
    }

    /// Brings the candle `VarMap`s up to date with the fast update's weights (a no-op without
    /// it): everything that reads or writes weights by name goes through them.
    pub fn sync_vars(&self) -> anyhow::Result<()> {
        match &self.fast {
            Some(f) => f.write_vars(&self.online, &self.target),
            None => Ok(()),
        }
    }

    /// The online and target weights by checkpoint name, brought up to date.
    pub fn vars(&self) -> anyhow::Result<(&VarMap, &VarMap)> {
        self.sync_vars()?;
        Ok((&self.online, &self.target))
    }

    /// True if every online weight is finite.
    pub fn weights_finite(&self) -> anyhow::Result<bool> {
        match &self.fast {
            Some(f) => Ok(f.all_finite()),
            None => Ok(all_finite(&self.online)?),
        }
    }

    /// Test hook: makes one online weight NaN.
    pub fn poison(&mut self) -> anyhow::Result<()> {
        match self.fast.as_mut() {
            Some(f) => f.poison(),
            None => {
                if let Some(v) = self.online.all_vars().first() {
                    v.set(&(v.as_tensor() * f64::NAN)?)?;
                }
            }
        }
        Ok(())
    }

    /// The online network as f32 arrays.
    pub fn policy(&self) -> anyhow::Result<SfPolicy> {
        self.sync_vars()?;
        SfPolicy::from_vars(&self.online, &self.shape)
    }
}

/// Observation rows `[n, OBS_DIM]` as a tensor.
pub fn obs_tensor(rows: &[f32]) -> candle_core::Result<Tensor> {
    Tensor::from_slice(rows, (rows.len() / OBS_DIM, OBS_DIM), &Device::Cpu)
}

/// The bootstrapped SFs `ψ_eval[b, j, a'_j]` with `a'_j = argmax_a ψ_select[b, j, a]ᵀ w_j`.
/// `select` and `eval` are `[B, P, A, d]`, `w` is `[1, P, 1, d]` (or `[B, P, 1, d]`, a task
/// per row); the result is `[B, P, d]`. SFDQN passes the target network's ψ as both; double
/// targets select with the online one.
pub fn bootstrap(select: &Tensor, eval: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    let (b, p, _, d) = eval.dims4()?;
    let greedy = greedy(select, w)?.broadcast_as((b, p, 1, d))?.contiguous()?;
    eval.gather(&greedy, 2)?.squeeze(2)
}

/// `argmax_a psi[b, j, a]ᵀ w_j` as `[B, P, 1, 1]` (u32); `psi` is `[B, P, A, d]`, `w` `[1, P, 1, d]`.
pub fn greedy(psi: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    psi.broadcast_mul(w)?.sum_keepdim(3)?.argmax_keepdim(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bootstrap_reads_eval_at_the_action_select_prefers() {
        let dev = Device::Cpu;
        // One sample, two policies, three actions, two features; w_0 = [1, 0], w_1 = [0, 1].
        let w = Tensor::new(&[[[[1f32, 0.]], [[0., 1.]]]], &dev).unwrap();
        // `select` prefers action 2 for policy 0 (first feature) and action 0 for policy 1.
        let select =
            Tensor::new(&[[[[0f32, 5.], [1., 0.], [3., 0.]], [[0., 2.], [9., 1.], [0., 0.]]]], &dev).unwrap();
        // `eval` alone would prefer action 0 for policy 0 and action 1 for policy 1.
        let eval =
            Tensor::new(&[[[[7f32, 1.], [2., 2.], [4., 3.]], [[5., 6.], [1., 8.], [0., 0.]]]], &dev).unwrap();
        let double = bootstrap(&select, &eval, &w).unwrap().to_vec3::<f32>().unwrap();
        assert_eq!(double, vec![vec![vec![4., 3.], vec![5., 6.]]]);
        let single = bootstrap(&eval, &eval, &w).unwrap().to_vec3::<f32>().unwrap();
        assert_eq!(single, vec![vec![vec![7., 1.], vec![1., 8.]]]);
    }
}

//! SF-DQN (Barreto et al. 2017, as in the seed) and, as its special case, DQN.
//!
//! Loss: `L = E[(φ + γ ψ̂_j(s', π_j(s'); θ⁻) − ψ̂_j(s, a; θ))²]` with `π_j(s') = argmax_a
//! ψ̂_j(s', a; θ⁻)ᵀ w_j`, semi-gradient, a replay buffer, a target network θ⁻ synced hard every
//! `target_sync` updates, and ε-greedy behaviour. The training tasks come in sequence; on task i
//! every update trains the SFs of every policy learned so far (j ≤ i) on the same minibatch, and
//! the behaviour is GPI over them: `a = argmax_a max_{j≤i} ψ̂_j(s, a)ᵀ w_i`.
//!
//! DQN is the same machine with one policy, one feature `φ' = φᵀw` and `w' = [1]`: then ψ̂ is Q.
//!
//! A finished run can be settled ([`Trainer::settle`]): its policies frozen, their SFs fitted to
//! them on the replay buffer with no further environment steps.

use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::checkpoint::{self, EvalPoint, Meta};
use super::config::{Backend, Method, TrainConfig};
use super::eval::mean_return;
use super::fastmlp::{self, Bootstrap, FastSf};
use super::net::{all_finite, copy_vars, seeded_init, NetShape, SfNet};
use super::policy::{gpi_argmax, SfPolicy};
use super::replay::{Batch, Replay};
use super::usfa::{self, UsfaConfig};
use crate::env::Env;
use crate::reacher::config::{ACTIONS, FEATURES, OBS_DIM, TARGETS, TRAIN_TARGETS};
use crate::reacher::env::{Observation, Reacher};

/// What is being learned.
#[derive(Debug, Clone)]
pub enum Objective {
    /// SFs for these 12-feature tasks, in sequence.
    Sf(Vec<Vec<f64>>),
    /// DQN for the reward `φᵀw` of one 12-feature task.
    Dqn(Vec<f64>),
}

impl Objective {
    /// SF-DQN on the four training targets (one-hot w).
    pub fn train_targets() -> Objective {
        Objective::Sf(TRAIN_TARGETS.iter().map(|&k| one_hot(k)).collect())
    }
}

/// The one-hot task for target `k`.
pub fn one_hot(k: usize) -> Vec<f64> {
    let mut w = vec![0.0; TARGETS.len()];
    w[k] = 1.0;
    w
}

/// The bootstrap policies of [`Trainer::settle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Settle {
    /// Each `π_j` frozen at the start: policy evaluation.
    Frozen,
    /// Greedy by the target network, as in training (the ablation).
    Moving,
}

/// Training stopped on a NaN or infinity.
#[derive(Debug, thiserror::Error)]
#[error("non-finite {what} at environment step {step} (update {update}); training stopped, the last good checkpoint is kept{}", .kept.as_ref().map(|p| format!(" at {}", p.display())).unwrap_or_default())]
pub struct NonFinite {
    /// What was not finite: "loss", "weights" or "features".
    pub what: &'static str,
    /// Environment step.
    pub step: usize,
    /// Gradient update.
    pub update: usize,
    /// The newest checkpoint on disk.
    pub kept: Option<PathBuf>,
}

/// Progress reported to the caller after every environment step.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Environment steps done.
    pub step: usize,
    /// Total environment steps.
    pub total: usize,
    /// Current training task.
    pub task: usize,
    /// Running mean of the loss.
    pub loss: f64,
    /// Current ε.
    pub epsilon: f64,
    /// Latest evaluation return, if any.
    pub eval_return: Option<f64>,
}

/// The trainer's whole state.
pub struct Trainer {
    /// The configuration.
    pub cfg: TrainConfig,
    kind: &'static str,
    /// Task weights per policy in the network's feature space.
    tasks: Vec<Vec<f64>>,
    dqn_task: Option<Vec<f64>>,
    /// The task distribution of a universal network (`method = "usfa"`).
    usfa: Option<UsfaConfig>,
    shape: NetShape,
    online: VarMap,
    net: SfNet,
    target: VarMap,
    target_net: SfNet,
    opt: AdamW,
    /// The fast update, when the network is one it implements; then it owns the weights and
    /// `online`/`target` are brought up to date (`sync_vars`) only where they are read.
    fast: Option<FastSf>,
    replay: Replay,
    rng: ChaCha8Rng,
    env: Reacher,
    obs: Observation,
    /// Environment steps taken.
    pub step: usize,
    /// Updates taken.
    pub updates: usize,
    /// The learning curve.
    pub history: Vec<EvalPoint>,
    wall_before: f64,
    run: PathBuf,
    command: String,
    last_checkpoint: Option<PathBuf>,
    loss_sum: f64,
    loss_n: usize,
    loss_ema: f64,
    /// Test hook: poison the loss at this update, to exercise the NaN path.
    pub poison_at_update: Option<usize>,
    /// Test hook: make φ NaN at this environment step, to exercise the features check.
    pub poison_features_at_step: Option<usize>,
    /// Test hook: make one weight NaN after the updates of this step, to exercise the weights
    /// check (which runs every 1000 steps).
    pub poison_weights_at_step: Option<usize>,
}

impl Trainer {
    /// A fresh trainer writing to `run`.
    pub fn new(
        cfg: TrainConfig,
        objective: Objective,
        run: &Path,
        command: String,
    ) -> anyhow::Result<Trainer> {
        cfg.validate().map_err(anyhow::Error::msg)?;
        let universal = cfg.method == Method::Usfa;
        let (kind, tasks, dqn_task, features) = match objective {
            Objective::Sf(ws) if universal => ("usfa", ws, None, FEATURES),
            Objective::Sf(ws) => ("sfdqn", ws, None, FEATURES),
            Objective::Dqn(_) if universal => anyhow::bail!("a DQN baseline is not a universal network"),
            Objective::Dqn(w) => ("dqn", vec![vec![1.0]], Some(w), 1),
        };
        // A universal network: one head on `[observation; z]`.
        let task_inputs = if universal { FEATURES } else { 0 };
        let shape = NetShape {
            inputs: OBS_DIM + task_inputs,
            hidden: cfg.hidden.clone(),
            policies: if universal { 1 } else { tasks.len() },
            actions: ACTIONS,
            features,
            layout: cfg.layout,
            head: cfg.head,
            task_inputs,
            action_space: Default::default(),
        };
        let usfa = universal.then(|| cfg.usfa.clone().unwrap_or_default());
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
            (Backend::Fast, None) => Some(FastSf::from_vars(&shape, &tasks, &online, &target)?),
            _ => None,
        };
        let mut env = Reacher::new(cfg.reacher.clone()).map_err(anyhow::Error::msg)?;
        let obs = env.reset(episode_seed(cfg.seed, 0));
        Ok(Trainer {
            fast,
            replay: Replay::new(cfg.replay, features),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            cfg,
            kind,
            tasks,
            dqn_task,
            usfa,
            shape,
            online,
            net,
            target,
            target_net,
            opt,
            env,
            obs,
            step: 0,
            updates: 0,
            history: Vec::new(),
            wall_before: 0.0,
            run: run.to_path_buf(),
            command,
            last_checkpoint: None,
            loss_sum: 0.0,
            loss_n: 0,
            loss_ema: f64::NAN,
            poison_at_update: None,
            poison_features_at_step: None,
            poison_weights_at_step: None,
        })
    }

    /// Resumes from the newest checkpoint of `run`: weights, target weights, replay buffer,
    /// counters, RNG position and learning curve. Adam's moments are not saved (candle's `AdamW`
    /// does not expose them), so they restart from zero with fresh bias correction; the episode
    /// in progress restarts. A checkpoint without a replay file (written before it was saved)
    /// resumes with an empty buffer and a fresh warm-up of `warmup` steps, and says so on stderr.
    pub fn resume(run: &Path, command: String) -> anyhow::Result<Trainer> {
        let dir = checkpoint::resolve(run)?;
        let meta = checkpoint::read_meta(&dir)?;
        let objective = match &meta.dqn_task {
            Some(w) => Objective::Dqn(w.clone()),
            None => Objective::Sf(meta.tasks.clone()),
        };
        anyhow::ensure!(
            dir.join("target.safetensors").exists(),
            "{} has no target.safetensors, so it cannot be resumed (an average written by \
             `sf-train reacher average` holds none: it is for evaluation and export only)",
            dir.display()
        );
        let mut t = Trainer::new(meta.config.clone(), objective, run, command)?;
        t.online.load(dir.join("online.safetensors"))?;
        t.target.load(dir.join("target.safetensors"))?;
        if t.fast.is_some() {
            t.fast = Some(FastSf::from_vars(&t.shape, &t.tasks, &t.online, &t.target)?);
        }
        let replay = dir.join(checkpoint::REPLAY_FILE);
        if replay.exists() {
            t.replay = Replay::load(&replay, t.cfg.replay, t.shape.features)?;
        } else {
            eprintln!(
                "warning: {} has no {}; resuming with an empty replay buffer (only new transitions \
                 will train the SFs of earlier policies)",
                dir.display(),
                checkpoint::REPLAY_FILE
            );
        }
        t.step = meta.step;
        t.updates = meta.updates;
        t.history = meta.history.clone();
        t.wall_before = meta.wall_seconds;
        t.rng.set_word_pos(meta.rng_word_pos.parse::<u128>()?);
        t.obs = t.env.reset(episode_seed(t.cfg.seed, t.step as u64));
        t.last_checkpoint = Some(dir);
        Ok(t)
    }

    /// Transitions in the replay buffer.
    pub fn replay_len(&self) -> usize {
        self.replay.len()
    }

    /// Total environment steps of the whole run.
    pub fn total_steps(&self) -> usize {
        self.tasks.len() * self.cfg.steps_per_task
    }

    fn task(&self) -> usize {
        (self.step / self.cfg.steps_per_task).min(self.tasks.len() - 1)
    }

    /// ψ̂ at `obs` of every policy up to `last`: a universal network's at the candidates
    /// `w_0 … w_last`, one block each.
    fn psi_now(&self, obs: &[f32], last: usize) -> anyhow::Result<Vec<f32>> {
        if self.shape.is_universal() {
            let mut out = Vec::new();
            for z in &self.tasks[..=last] {
                let x: Vec<f32> = obs.iter().copied().chain(z.iter().map(|&v| v as f32)).collect();
                out.extend(match &self.fast {
                    Some(f) => f.psi(&x, 0),
                    None => self
                        .net
                        .forward(&Tensor::from_vec(x, (1, self.shape.inputs), &Device::Cpu)?)?
                        .flatten_all()?
                        .to_vec1()?,
                });
            }
            return Ok(out);
        }
        Ok(match &self.fast {
            Some(f) => f.psi(obs, last),
            None => self
                .net
                .forward(&Tensor::from_vec(obs.to_vec(), (1, OBS_DIM), &Device::Cpu)?)?
                .flatten_all()?
                .to_vec1()?,
        })
    }

    /// Maps the environment's 12 features to the network's feature space.
    fn features(&self, phi: &[f64; FEATURES]) -> Vec<f64> {
        match &self.dqn_task {
            None => phi.to_vec(),
            Some(w) => vec![phi.iter().zip(w).map(|(a, b)| a * b).sum()],
        }
    }

    fn act(&mut self) -> anyhow::Result<usize> {
        if self.rng.random::<f64>() < self.cfg.epsilon_train {
            return Ok(self.rng.random_range(0..ACTIONS));
        }
        let i = self.task();
        let obs: Vec<f32> = self.obs.iter().map(|&v| v as f32).collect();
        let psi = self.psi_now(&obs, i)?;
        Ok(gpi_argmax(&psi, ACTIONS, self.shape.features, &self.tasks[i], 0..=i).1)
    }

    fn update(&mut self, task: usize) -> anyhow::Result<f64> {
        let batch = self.replay.sample(self.cfg.batch, &mut self.rng);
        if let Some(u) = &self.usfa {
            return self.update_universal(batch, &u.clone());
        }
        if self.fast.is_some() {
            return self.descend_fast(&batch, task + 1, Bootstrap::Greedy, self.cfg.lr_at(self.step));
        }
        let next = obs_tensor(&batch.next_obs)?;
        let next_psi = self.target_net.forward(&next)?.detach();
        let boot = self.training_bootstrap(&next, &next_psi)?;
        self.descend(&batch, &boot, task + 1, self.cfg.lr_at(self.step))
    }

    /// A universal network's update: every transition of `batch` with `z_per_sample` task vectors
    /// from D_z (see [`crate::deep::usfa`]), each bootstrapped greedily for its own z.
    fn update_universal(&mut self, batch: Batch, u: &UsfaConfig) -> anyhow::Result<f64> {
        let zs: Vec<Vec<f64>> =
            (0..batch.action.len() * u.z_per_sample).map(|_| u.sample(&self.tasks, &mut self.rng)).collect();
        let (rows, z) = usfa::expand(&batch, &zs);
        let lr = self.cfg.lr_at(self.step);
        if self.fast.is_some() {
            return self.descend_fast(&rows, 1, Bootstrap::PerRow(&z), lr);
        }
        let n = rows.action.len();
        let next = Tensor::from_slice(&rows.next_obs, (n, self.shape.inputs), &Device::Cpu)?;
        let next_psi = self.target_net.forward(&next)?.detach();
        let w = Tensor::from_vec(z, (n, 1, 1, self.shape.features), &Device::Cpu)?;
        let boot = bootstrap(&next_psi, &next_psi, &w)?;
        self.descend(&rows, &boot, 1, lr)
    }

    /// Training's bootstrap `ψ⁻_j(s', a'_j)`, `a'_j` greedy for `w_j` by the target network, or
    /// by the online one with double targets (see `bootstrap`). `next_psi` is the target
    /// network's ψ at `next`.
    fn training_bootstrap(&self, next: &Tensor, next_psi: &Tensor) -> candle_core::Result<Tensor> {
        let select = if self.cfg.double_target { self.net.forward(next)?.detach() } else { next_psi.clone() };
        bootstrap(&select, next_psi, &self.task_weights()?)
    }

    /// `w_j` of every policy as `[1, P, 1, d]`.
    fn task_weights(&self) -> candle_core::Result<Tensor> {
        let w: Vec<f32> = self.tasks.iter().flatten().map(|&x| x as f32).collect();
        Tensor::from_vec(w, (1, self.shape.policies, 1, self.shape.features), &Device::Cpu)
    }

    /// One semi-gradient step on `(ψ̂_j(s, a) − φ − γ boot_j)²` over the first `active`
    /// policies, `boot` being `[B, P, d]`; syncs the target network on its period.
    fn descend(&mut self, batch: &Batch, boot: &Tensor, active: usize, lr: f64) -> anyhow::Result<f64> {
        let mut loss = self.candle_loss(batch, boot, active)?;
        if self.poison_at_update == Some(self.updates) {
            loss = (loss * f64::NAN)?;
        }
        let value = loss.to_dtype(DType::F64)?.to_scalar::<f64>()?;
        if !value.is_finite() {
            return Err(self.non_finite("loss").into());
        }
        self.opt.set_learning_rate(lr);
        self.opt.backward_step(&loss)?;
        self.updates += 1;
        if self.updates.is_multiple_of(self.cfg.target_sync) {
            copy_vars(&self.online, &self.target)?;
        }
        Ok(value)
    }

    /// The loss of [`Trainer::descend`] as a candle graph over the online variables.
    fn candle_loss(&self, batch: &Batch, boot: &Tensor, active: usize) -> candle_core::Result<Tensor> {
        let (b, p, d) = (batch.action.len(), self.shape.policies, self.shape.features);
        let dev = Device::Cpu;
        let obs = Tensor::from_slice(&batch.obs, (b, self.shape.inputs), &dev)?;
        let phi = Tensor::from_slice(&batch.phi, (b, 1, d), &dev)?;
        let act = Tensor::from_slice(&batch.action, (b, 1, 1, 1), &dev)?
            .broadcast_as((b, p, 1, d))?
            .contiguous()?;
        let pred = self.net.forward(&obs)?.gather(&act, 2)?.squeeze(2)?;
        let y = phi.broadcast_add(&(boot * self.cfg.gamma)?)?;
        let mask: Vec<f32> = (0..p).map(|j| if j < active { 1.0 } else { 0.0 }).collect();
        let mask = Tensor::from_vec(mask, (1, p, 1), &dev)?;
        let err = (pred - y)?.sqr()?.broadcast_mul(&mask)?;
        err.sum_all()? / (b * active * d) as f64
    }

    /// [`Trainer::descend`] by the fast update; `frozen` fixes the bootstrap actions (`[B][P]`).
    fn descend_fast(
        &mut self,
        batch: &Batch,
        active: usize,
        boot: Bootstrap,
        lr: f64,
    ) -> anyhow::Result<f64> {
        let poison = self.poison_at_update == Some(self.updates);
        let Some(f) = self.fast.as_mut() else { anyhow::bail!("the fast update is not in use") };
        let mut value = f64::from(f.loss(batch, active, self.cfg.gamma, boot));
        if poison {
            value *= f64::NAN;
        }
        if !value.is_finite() {
            return Err(self.non_finite("loss").into());
        }
        f.descend(lr);
        self.updates += 1;
        if self.updates.is_multiple_of(self.cfg.target_sync) {
            f.sync_target();
        }
        Ok(value)
    }

    /// Brings the candle `VarMap`s up to date with the fast update's weights (a no-op without
    /// it): everything that reads or writes weights by name goes through them.
    fn sync_vars(&self) -> anyhow::Result<()> {
        match &self.fast {
            Some(f) => f.write_vars(&self.online, &self.target),
            None => Ok(()),
        }
    }

    fn weights_finite(&self) -> anyhow::Result<bool> {
        match &self.fast {
            Some(f) => Ok(f.all_finite()),
            None => Ok(all_finite(&self.online)?),
        }
    }

    /// Settling: policy evaluation of the finished run's policies. With [`Settle::Frozen`] each
    /// `π_j(s') = argmax_a ψ̂_j(s', a)ᵀ w_j` is frozen, by the online network now, for every
    /// next state in the replay buffer; then `updates` more semi-gradient steps fit ψ̂ to those
    /// fixed policies, every policy on every step, the rate falling linearly from `lr` to 0. No
    /// environment step is taken. During training each `π_j` moves with ψ̂ itself, so the SFs of
    /// its non-own features chase a moving policy; GPI's guarantee needs the SFs of fixed ones.
    /// [`Settle::Moving`] is the ablation: the same updates with training's own targets.
    /// `progress` gets the count of settling updates done and the loss.
    pub fn settle(
        &mut self,
        updates: usize,
        targets: Settle,
        mut progress: impl FnMut(usize, f64),
    ) -> anyhow::Result<()> {
        anyhow::ensure!(
            !self.shape.is_universal(),
            "settling fits the SFs of fixed source policies; a universal network has no fixed ones"
        );
        anyhow::ensure!(
            self.step == self.total_steps(),
            "settling follows a finished run; this one is at environment step {} of {}",
            self.step,
            self.total_steps()
        );
        anyhow::ensure!(
            self.replay.len() >= self.cfg.batch,
            "the replay buffer holds {} transitions, fewer than a batch of {}",
            self.replay.len(),
            self.cfg.batch
        );
        let (b, p, d) = (self.cfg.batch, self.shape.policies, self.shape.features);
        self.sync_vars()?;
        let frozen = match targets {
            Settle::Frozen => self.greedy_next_actions()?,
            Settle::Moving => Vec::new(),
        };
        for u in 0..updates {
            let idx = self.replay.sample_indices(b, &mut self.rng);
            let batch = self.replay.gather(&idx);
            let lr = self.cfg.lr * (1.0 - u as f64 / updates as f64);
            if self.fast.is_some() {
                let a: Option<Vec<u32>> = match targets {
                    Settle::Frozen => {
                        Some(idx.iter().flat_map(|&i| frozen[i * p..(i + 1) * p].iter().copied()).collect())
                    }
                    Settle::Moving => None,
                };
                let boot = match &a {
                    Some(a) => Bootstrap::Frozen(a),
                    None => Bootstrap::Greedy,
                };
                let l = self.descend_fast(&batch, p, boot, lr)?;
                progress(u + 1, l);
                continue;
            }
            let next = obs_tensor(&batch.next_obs)?;
            let next_psi = self.target_net.forward(&next)?.detach();
            let boot = match targets {
                Settle::Frozen => {
                    let a: Vec<u32> =
                        idx.iter().flat_map(|&i| frozen[i * p..(i + 1) * p].iter().copied()).collect();
                    let a = Tensor::from_vec(a, (b, p, 1, 1), &Device::Cpu)?
                        .broadcast_as((b, p, 1, d))?
                        .contiguous()?;
                    next_psi.gather(&a, 2)?.squeeze(2)?
                }
                Settle::Moving => self.training_bootstrap(&next, &next_psi)?,
            };
            let l = self.descend(&batch, &boot, p, lr)?;
            progress(u + 1, l);
        }
        if !self.weights_finite()? {
            return Err(self.non_finite("weights").into());
        }
        Ok(())
    }

    /// `argmax_a ψ̂_j(s', a)ᵀ w_j` by the online network for every next state of the replay
    /// buffer, `[len, P]` row-major.
    fn greedy_next_actions(&self) -> anyhow::Result<Vec<u32>> {
        self.sync_vars()?;
        let w = self.task_weights()?;
        let mut out = Vec::with_capacity(self.replay.len() * self.shape.policies);
        for rows in self.replay.next_observations().chunks(4096 * OBS_DIM) {
            let psi = self.net.forward(&obs_tensor(rows)?)?;
            out.extend(greedy(&psi, &w)?.flatten_all()?.to_vec1::<u32>()?);
        }
        Ok(out)
    }

    /// Which update is in use: "fast" or "candle" (configured, or the fallback).
    pub fn backend(&self) -> &'static str {
        if self.fast.is_some() {
            "fast"
        } else {
            "candle"
        }
    }

    /// Adds `n` transitions of uniformly random actions to the replay buffer, with no updates
    /// (for benchmarks and tests: a buffer to sample from without training).
    pub fn prefill_random(&mut self, n: usize) -> anyhow::Result<()> {
        let mut phi = [0.0; FEATURES];
        for _ in 0..n {
            let a = self.rng.random_range(0..ACTIONS);
            let (next, done) = self.env.step(a, &mut phi);
            anyhow::ensure!(
                phi.iter().chain(&next).all(|x| x.is_finite()),
                "the reacher gave a non-finite step"
            );
            let f = self.features(&phi);
            self.replay.push(&self.obs, a, &f, &next);
            self.obs = if done {
                self.env.reset(episode_seed(self.cfg.seed, self.replay.len() as u64))
            } else {
                next
            };
        }
        Ok(())
    }

    /// One gradient update exactly as training takes it on task `task` (policies `0..=task`
    /// trained), returning the loss.
    pub fn update_once(&mut self, task: usize) -> anyhow::Result<f64> {
        anyhow::ensure!(task < self.tasks.len(), "task {task}: this run has {} tasks", self.tasks.len());
        anyhow::ensure!(
            self.replay.len() >= self.cfg.batch,
            "the replay buffer holds {} transitions, fewer than a batch of {}",
            self.replay.len(),
            self.cfg.batch
        );
        self.update(task)
    }

    /// One minibatch with the weights before and after one update on task `task`, the loss, the
    /// gradient and Adam's moments before the step, all in the checkpoint's names and `[out][in]` layouts, as JSON: the input of
    /// `bench/torch_sfdqn.py --check`, which recomputes them with PyTorch.
    pub fn update_record(&mut self, task: usize) -> anyhow::Result<serde_json::Value> {
        anyhow::ensure!(task < self.tasks.len(), "task {task}: this run has {} tasks", self.tasks.len());
        anyhow::ensure!(!self.shape.is_universal(), "the update record is written for SF-DQN networks");
        let active = task + 1;
        let weights = |vars: &VarMap| -> anyhow::Result<serde_json::Value> {
            let data = vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
            let mut m = serde_json::Map::new();
            for (name, var) in data.iter() {
                let t = var.as_tensor();
                m.insert(
                    name.clone(),
                    serde_json::json!({"shape": t.dims(), "data": t.flatten_all()?.to_vec1::<f32>()?}),
                );
            }
            Ok(serde_json::Value::Object(m))
        };
        self.sync_vars()?;
        let (online, target) = (weights(&self.online)?, weights(&self.target)?);
        let batch = self.replay.sample(self.cfg.batch, &mut self.rng);
        let lr = self.cfg.lr_at(self.step);
        let named = |v: Vec<(String, Vec<f32>)>| -> serde_json::Value {
            serde_json::Value::Object(v.into_iter().map(|(n, g)| (n, serde_json::json!(g))).collect())
        };
        let adam = match &self.fast {
            Some(f) => {
                let (m, v, t) = f.moments();
                serde_json::json!({"step": t, "m": named(m), "v": named(v)})
            }
            None => serde_json::Value::Null,
        };
        let (loss, grad) = match self.fast.as_mut() {
            Some(f) => {
                let loss = f.loss(&batch, active, self.cfg.gamma, Bootstrap::Greedy);
                (f64::from(loss), named(f.gradient()))
            }
            None => anyhow::bail!("the update record is written by the fast update (backend = \"fast\")"),
        };
        self.descend_fast(&batch, active, Bootstrap::Greedy, lr)?;
        self.sync_vars()?;
        let after = weights(&self.online)?;
        Ok(serde_json::json!({
            "shape": self.shape,
            "gamma": self.cfg.gamma,
            "lr": lr,
            "active": active,
            "tasks": self.tasks,
            "batch": {"obs": batch.obs, "action": batch.action, "phi": batch.phi, "next_obs": batch.next_obs},
            "online": online,
            "target": target,
            "loss": loss,
            "grad": grad,
            "adam": adam,
            "online_after": after,
        }))
    }

    /// Writes later checkpoints into `run` instead of the directory the trainer came from.
    pub fn relocate(&mut self, run: &Path) {
        self.run = run.to_path_buf();
    }

    fn non_finite(&self, what: &'static str) -> NonFinite {
        NonFinite { what, step: self.step, update: self.updates, kept: self.last_checkpoint.clone() }
    }

    /// The current network as f32 arrays.
    pub fn policy(&self) -> anyhow::Result<SfPolicy> {
        self.sync_vars()?;
        SfPolicy::from_vars(&self.online, &self.shape)
    }

    /// GPI over the policies learned so far (0..=i) on training task i.
    fn evaluate(&self, i: usize) -> anyhow::Result<f64> {
        let mut policy = self.policy()?;
        if self.shape.is_universal() {
            // GPI over the training tasks so far, as the behaviour acts.
            policy = policy.with_candidates(&self.tasks[..=i])?;
        }
        let w12 = match &self.dqn_task {
            Some(w) => w.clone(),
            None => self.tasks[i].clone(),
        };
        let tasks = &self.tasks;
        let d = self.shape.features;
        let choose = |psi: &[f32]| gpi_argmax(psi, ACTIONS, d, &tasks[i], 0..=i).1;
        Ok(mean_return(
            &policy,
            &self.cfg.reacher,
            &w12,
            self.cfg.eval_episodes,
            self.cfg.seed,
            self.cfg.epsilon_test,
            choose,
        ))
    }

    /// Writes a checkpoint now.
    pub fn checkpoint(&mut self, started: Instant) -> anyhow::Result<PathBuf> {
        self.sync_vars()?;
        let meta = Meta {
            kind: self.kind.into(),
            shape: self.shape.clone(),
            config: self.cfg.clone(),
            tasks: self.tasks.clone(),
            dqn_task: self.dqn_task.clone(),
            step: self.step,
            updates: self.updates,
            rng_word_pos: self.rng.get_word_pos().to_string(),
            history: self.history.clone(),
            wall_seconds: self.wall_before + started.elapsed().as_secs_f64(),
            command: self.command.clone(),
        };
        let dir = checkpoint::save(&self.run, &self.online, &self.target, &self.replay, &meta)?;
        self.last_checkpoint = Some(dir.clone());
        Ok(dir)
    }

    /// Trains to the end of the run (or until `stop_at` steps), checkpointing and evaluating on
    /// the configured periods. Returns the last checkpoint.
    pub fn train(
        &mut self,
        stop_at: Option<usize>,
        mut progress: impl FnMut(Progress),
    ) -> anyhow::Result<PathBuf> {
        let started = Instant::now();
        let total = self.total_steps();
        let end = stop_at.unwrap_or(total).min(total);
        let mut phi = [0.0; FEATURES];
        let mut last_eval = self.history.last().map(|h| h.eval_return);
        while self.step < end {
            // The task of this step; the counters below advance after it.
            let task = self.task();
            let a = self.act()?;
            let (next, done) = self.env.step(a, &mut phi);
            if self.poison_features_at_step == Some(self.step) {
                phi[0] = f64::NAN;
            }
            if phi.iter().any(|x| !x.is_finite()) || next.iter().any(|x| !x.is_finite()) {
                return Err(self.non_finite("features").into());
            }
            let f = self.features(&phi);
            self.replay.push(&self.obs, a, &f, &next);
            self.obs =
                if done { self.env.reset(episode_seed(self.cfg.seed, self.step as u64 + 1)) } else { next };
            self.step += 1;
            // Updates start once the replay holds `warmup` transitions (again after resuming from a
            // checkpoint without a saved buffer).
            if self.replay.len() >= self.cfg.warmup.max(self.cfg.batch) {
                for _ in 0..self.cfg.updates_per_step {
                    let l = self.update(task)?;
                    self.loss_sum += l;
                    self.loss_n += 1;
                    self.loss_ema =
                        if self.loss_ema.is_finite() { 0.99 * self.loss_ema + 0.01 * l } else { l };
                }
            }
            if self.poison_weights_at_step == Some(self.step) {
                match self.fast.as_mut() {
                    Some(f) => f.poison(),
                    None => {
                        if let Some(v) = self.online.all_vars().first() {
                            v.set(&(v.as_tensor() * f64::NAN)?)?;
                        }
                    }
                }
            }
            if self.step.is_multiple_of(1000) && !self.weights_finite()? {
                return Err(self.non_finite("weights").into());
            }
            if self.step.is_multiple_of(self.cfg.eval_every) || self.step == total {
                let r = self.evaluate(task)?;
                let loss = if self.loss_n > 0 { self.loss_sum / self.loss_n as f64 } else { f64::NAN };
                self.history.push(EvalPoint { step: self.step, task, eval_return: r, loss });
                self.loss_sum = 0.0;
                self.loss_n = 0;
                last_eval = Some(r);
            }
            if self.step.is_multiple_of(self.cfg.checkpoint_every) || self.step == end {
                self.checkpoint(started)?;
            }
            progress(Progress {
                step: self.step,
                total,
                task,
                loss: self.loss_ema,
                epsilon: self.cfg.epsilon_train,
                eval_return: last_eval,
            });
        }
        match &self.last_checkpoint {
            Some(p) => Ok(p.clone()),
            None => self.checkpoint(started),
        }
    }
}

/// Observation rows `[n, OBS_DIM]` as a tensor.
fn obs_tensor(rows: &[f32]) -> candle_core::Result<Tensor> {
    Tensor::from_slice(rows, (rows.len() / OBS_DIM, OBS_DIM), &Device::Cpu)
}

/// The seed of the episode that starts after `step` environment steps of a run.
pub fn episode_seed(seed: u64, step: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step
}

/// The bootstrapped SFs `ψ_eval[b, j, a'_j]` with `a'_j = argmax_a ψ_select[b, j, a]ᵀ w_j`.
/// `select` and `eval` are `[B, P, A, d]`, `w` is `[1, P, 1, d]`; the result is `[B, P, d]`.
/// SFDQN passes the target network's ψ as both; double targets select with the online one.
fn bootstrap(select: &Tensor, eval: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
    let (b, p, _, d) = eval.dims4()?;
    let greedy = greedy(select, w)?.broadcast_as((b, p, 1, d))?.contiguous()?;
    eval.gather(&greedy, 2)?.squeeze(2)
}

/// `argmax_a psi[b, j, a]ᵀ w_j` as `[B, P, 1, 1]` (u32); `psi` is `[B, P, A, d]`, `w` `[1, P, 1, d]`.
fn greedy(psi: &Tensor, w: &Tensor) -> candle_core::Result<Tensor> {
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

    fn trainer(backend: Backend, layout: crate::deep::config::Layout, name: &str) -> (Trainer, PathBuf) {
        let objective =
            if name.starts_with("dqn") { Objective::Dqn(one_hot(7)) } else { Objective::train_targets() };
        let cfg = TrainConfig { target_sync: 100, backend, layout, ..TrainConfig::default() };
        let dir = std::env::temp_dir().join(format!("sf-fast-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut t = Trainer::new(cfg, objective, &dir, "test".into()).unwrap();
        t.prefill_random(3000).unwrap();
        (t, dir)
    }

    fn vars_of(vars: &VarMap) -> std::collections::BTreeMap<String, Vec<f32>> {
        let data = vars.data().lock().unwrap();
        data.iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().flatten_all().unwrap().to_vec1().unwrap()))
            .collect()
    }

    fn max_abs_diff(a: &VarMap, b: &VarMap) -> f32 {
        let (a, b) = (vars_of(a), vars_of(b));
        assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
        a.iter().flat_map(|(n, x)| x.iter().zip(&b[n]).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max)
    }

    /// The fast update against the candle one from the same seed: same batches (the replay and
    /// the RNG are shared code), 200 updates on task 0, 200 on task 1 and 600 on task 3, target
    /// syncs every 100. Returns the largest weight difference and the largest loss difference.
    fn fast_against_candle(layout: crate::deep::config::Layout, name: &str) -> (f32, f64) {
        let (mut c, dc) = trainer(Backend::Candle, layout, &format!("{name}-c"));
        let (mut f, df) = trainer(Backend::Fast, layout, &format!("{name}-f"));
        assert_eq!((c.backend(), f.backend()), ("candle", "fast"));
        assert_eq!(max_abs_diff(&c.online, &f.online), 0.0, "the two start from different weights");
        let mut loss_diff = 0.0f64;
        let tasks = c.tasks.len() - 1;
        for (task, n) in [(0, 200), (1.min(tasks), 200), (3.min(tasks), 600)] {
            for _ in 0..n {
                let (lc, lf) = (c.update_once(task).unwrap(), f.update_once(task).unwrap());
                loss_diff = loss_diff.max((lc - lf).abs() / lc.abs().max(1e-6));
            }
        }
        f.sync_vars().unwrap();
        let w = max_abs_diff(&c.online, &f.online).max(max_abs_diff(&c.target, &f.target));
        // The weights did move: the comparison is not between two untouched networks.
        let (fresh, dn) = trainer(Backend::Candle, layout, &format!("{name}-n"));
        let moved = max_abs_diff(&c.online, &fresh.online);
        assert!(moved > 0.05, "1000 updates moved the weights by only {moved}");
        for d in [dc, df, dn] {
            let _ = std::fs::remove_dir_all(d);
        }
        (w, loss_diff)
    }

    #[test]
    fn the_fast_update_follows_the_candle_update_for_1000_updates_shared_trunk() {
        let (w, l) = fast_against_candle(crate::deep::config::Layout::Shared, "shared");
        eprintln!("shared: max |Δθ| = {w:.3e}, max relative |Δloss| = {l:.3e}");
        // Measured: 2e-6 and 7e-7; a real difference in the math shows at 1e-3 and more.
        assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
        assert!(l < 1e-5, "losses differ by {l} (relative)");
    }

    #[test]
    fn the_fast_update_follows_the_candle_update_for_1000_updates_per_policy_trunks() {
        let (w, l) = fast_against_candle(crate::deep::config::Layout::PerPolicy, "perpolicy");
        eprintln!("per-policy: max |Δθ| = {w:.3e}, max relative |Δloss| = {l:.3e}");
        // Measured: 2e-6 and 7e-7; a real difference in the math shows at 1e-3 and more.
        assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
        assert!(l < 1e-5, "losses differ by {l} (relative)");
    }

    #[test]
    fn the_fast_update_follows_the_candle_update_for_1000_updates_dqn() {
        let (w, l) = fast_against_candle(crate::deep::config::Layout::Shared, "dqn");
        eprintln!("dqn: max |Δθ| = {w:.3e}, max relative |Δloss| = {l:.3e}");
        // Measured: 1.6e-6 and 1.4e-5 (DQN's one-feature losses are small, so their relative
        // rounding is larger).
        assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
        assert!(l < 1e-4, "losses differ by {l} (relative)");
    }

    #[test]
    fn the_fast_gradient_equals_candles_autograd_with_and_without_fma() {
        for layout in [crate::deep::config::Layout::Shared, crate::deep::config::Layout::PerPolicy] {
            let (mut c, dir) = trainer(Backend::Candle, layout, "grad");
            // Move the weights off their initial values, and the target network off the online one.
            for _ in 0..150 {
                c.update_once(1).unwrap();
            }
            let batch = c.replay.sample(c.cfg.batch, &mut c.rng);
            for active in [1, 2, 4] {
                let next = obs_tensor(&batch.next_obs).unwrap();
                let next_psi = c.target_net.forward(&next).unwrap().detach();
                let boot = c.training_bootstrap(&next, &next_psi).unwrap();
                let loss = c.candle_loss(&batch, &boot, active).unwrap();
                let grads = loss.backward().unwrap();
                let want_loss = loss.to_scalar::<f32>().unwrap();
                let data = c.online.data().lock().unwrap().clone();
                for fma in [true, false] {
                    let mut f = FastSf::from_vars(&c.shape, &c.tasks, &c.online, &c.target).unwrap();
                    if !fma {
                        f = f.without_fma();
                    }
                    let got_loss = f.loss(&batch, active, c.cfg.gamma, Bootstrap::Greedy);
                    assert!(
                        (got_loss - want_loss).abs() <= 1e-6 * want_loss.abs(),
                        "loss {got_loss} vs {want_loss}"
                    );
                    let mut gmax = 0.0f32;
                    let mut worst = 0.0f32;
                    for (name, g) in f.gradient() {
                        let want: Vec<f32> = match grads.get(data[&name].as_tensor()) {
                            Some(t) => t.flatten_all().unwrap().to_vec1().unwrap(),
                            None => vec![0.0; g.len()],
                        };
                        for (x, y) in g.iter().zip(&want) {
                            gmax = gmax.max(y.abs());
                            worst = worst.max((x - y).abs());
                        }
                    }
                    assert!(gmax > 0.0);
                    assert!(
                        worst <= 1e-5 * gmax,
                        "{layout:?}, {active} policies, fma {fma}: |Δg| {worst} of {gmax}"
                    );
                }
            }
            let _ = std::fs::remove_dir_all(dir);
        }
    }

    fn usfa_trainer(backend: Backend, name: &str, p_train: f64) -> (Trainer, PathBuf) {
        let cfg = TrainConfig {
            target_sync: 100,
            backend,
            method: Method::Usfa,
            usfa: Some(UsfaConfig { z_per_sample: 3, p_train, ..UsfaConfig::default() }),
            ..TrainConfig::default()
        };
        let dir = std::env::temp_dir().join(format!("sf-usfa-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
        t.prefill_random(3000).unwrap();
        (t, dir)
    }

    /// The universal network's fast loss and gradient against candle's autograd on one expanded
    /// minibatch of the headline D_z (per-row z, each bootstrapped greedily for its own z), at
    /// weights moved off their start and a target network off the online one.
    #[test]
    fn the_fast_usfa_gradient_equals_candles_autograd() {
        let (mut c, dc) = usfa_trainer(Backend::Candle, "grad", 0.5);
        assert_eq!((c.shape.inputs, c.shape.policies, c.shape.task_inputs), (18, 1, 12));
        for _ in 0..150 {
            c.update_once(0).unwrap();
        }
        let batch = c.replay.sample(c.cfg.batch, &mut c.rng);
        let u = c.usfa.clone().unwrap();
        let zs: Vec<Vec<f64>> =
            (0..batch.action.len() * u.z_per_sample).map(|_| u.sample(&c.tasks, &mut c.rng)).collect();
        let (rows, z) = usfa::expand(&batch, &zs);
        let n = rows.action.len();
        let next = Tensor::from_slice(&rows.next_obs, (n, 18), &Device::Cpu).unwrap();
        let next_psi = c.target_net.forward(&next).unwrap().detach();
        let wz = Tensor::from_vec(z.clone(), (n, 1, 1, 12), &Device::Cpu).unwrap();
        let boot = bootstrap(&next_psi, &next_psi, &wz).unwrap();
        let loss = c.candle_loss(&rows, &boot, 1).unwrap();
        let grads = loss.backward().unwrap();
        let want_loss = loss.to_scalar::<f32>().unwrap();
        let data = c.online.data().lock().unwrap().clone();
        for fma in [true, false] {
            let mut fast = FastSf::from_vars(&c.shape, &c.tasks, &c.online, &c.target).unwrap();
            if !fma {
                fast = fast.without_fma();
            }
            let got_loss = fast.loss(&rows, 1, c.cfg.gamma, Bootstrap::PerRow(&z));
            assert!((got_loss - want_loss).abs() <= 1e-6 * want_loss.abs(), "loss {got_loss} vs {want_loss}");
            let (mut gmax, mut worst) = (0.0f32, 0.0f32);
            for (name, g) in fast.gradient() {
                let want: Vec<f32> =
                    grads.get(data[&name].as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
                for (x, y) in g.iter().zip(&want) {
                    gmax = gmax.max(y.abs());
                    worst = worst.max((x - y).abs());
                }
            }
            assert!(gmax > 0.0 && worst <= 1e-5 * gmax, "fma {fma}: |Δg| {worst} of {gmax}");
        }
        let _ = std::fs::remove_dir_all(dc);
    }

    /// 1000 fast updates against 1000 candle updates, target syncs every 100, with z drawn from
    /// the training one-hots only: their greedy scores are exact copies of ψ̂ entries in both,
    /// so the two runs take the same bootstrap actions and agree to rounding. (With the
    /// continuous half of D_z a near-tie's argmax flips under rounding now and then and the two
    /// trajectories part, as any chaotic training does: measured 8e-4 after 1000 updates. The
    /// per-update math is what the gradient test above pins.)
    #[test]
    fn the_fast_usfa_update_follows_the_candle_update_for_1000_updates() {
        let (mut c, dc) = usfa_trainer(Backend::Candle, "c", 1.0);
        let (mut f, df) = usfa_trainer(Backend::Fast, "f", 1.0);
        assert_eq!((c.backend(), f.backend()), ("candle", "fast"));
        let mut loss_diff = 0.0f64;
        for _ in 0..1000 {
            let (lc, lf) = (c.update_once(0).unwrap(), f.update_once(0).unwrap());
            loss_diff = loss_diff.max((lc - lf).abs() / lc.abs().max(1e-6));
        }
        f.sync_vars().unwrap();
        let w = max_abs_diff(&c.online, &f.online).max(max_abs_diff(&c.target, &f.target));
        let (fresh, dn) = usfa_trainer(Backend::Candle, "n", 1.0);
        let moved = max_abs_diff(&c.online, &fresh.online);
        eprintln!("usfa: max |Δθ| = {w:.3e} (moved {moved:.3}), max relative |Δloss| = {loss_diff:.3e}");
        assert!(moved > 0.05, "1000 updates moved the weights by only {moved}");
        assert!(w < 2e-5, "weights differ by {w} after 1000 updates");
        assert!(loss_diff < 1e-5, "losses differ by {loss_diff} (relative)");
        for d in [dc, df, dn] {
            let _ = std::fs::remove_dir_all(d);
        }
    }

    #[test]
    fn dueling_heads_and_double_targets_fall_back_to_candle() {
        for cfg in [
            TrainConfig { head: crate::deep::config::Head::Dueling, ..TrainConfig::default() },
            TrainConfig { double_target: true, ..TrainConfig::default() },
        ] {
            let dir = std::env::temp_dir().join(format!("sf-fallback-{}", std::process::id()));
            let t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
            assert_eq!(t.backend(), "candle");
        }
    }

    #[test]
    fn the_frozen_actions_are_each_policys_own_greedy_action_by_the_f32_policy() {
        let cfg = TrainConfig {
            steps_per_task: 150,
            warmup: 50,
            hidden: vec![8, 8],
            eval_every: 150,
            eval_episodes: 1,
            checkpoint_every: 600,
            ..TrainConfig::default()
        };
        let dir = std::env::temp_dir().join(format!("sf-frozen-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut t = Trainer::new(cfg, Objective::train_targets(), &dir, "test".into()).unwrap();
        t.train(None, |_| {}).unwrap();
        let frozen = t.greedy_next_actions().unwrap();
        let p = t.shape.policies;
        assert_eq!(frozen.len(), t.replay.len() * p);
        // Independent reference: `policy::gpi_argmax` over one source, on the f32 arrays.
        let policy = t.policy().unwrap();
        let next = t.replay.next_observations();
        let mut seen = std::collections::HashSet::new();
        for i in 0..t.replay.len() {
            let obs: Vec<f64> = next[i * OBS_DIM..(i + 1) * OBS_DIM].iter().map(|&x| x as f64).collect();
            for j in 0..p {
                let psi = policy.psi_of(j, &obs);
                let want = gpi_argmax(&psi, ACTIONS, FEATURES, &t.tasks[j], 0..1).1;
                assert_eq!(frozen[i * p + j] as usize, want, "transition {i}, policy {j}");
                seen.insert(want);
            }
        }
        assert!(seen.len() > 1, "every frozen action is the same, so the test shows little");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

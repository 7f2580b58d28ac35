//! TD3 (Fujimoto, van Hoof and Meger, "Addressing Function Approximation Error in Actor-Critic
//! Methods", ICML 2018) trained on one task, with the DQN baseline's environment-step budget.
//!
//! The three changes to DDPG, as in the paper's Algorithm 1:
//! - **twin critics**: the target is `y = r + γ·min(Q'_1, Q'_2)(s', ã)`, and both critics
//!   regress on it;
//! - **target policy smoothing**: `ã = clip(μ'(s') + clip(N(0, σ̃), −c, c), −1, 1)`;
//! - **delayed updates**: the actor (ascending `Q_1(s, μ(s))`) and the three target networks
//!   (Polyak, `θ' ← τθ + (1 − τ)θ'`) update once every `policy_delay` critic updates.
//!
//! Exploration adds `N(0, σ)` to the actor's action and clips to the box, after `start_steps`
//! uniform actions. The reacher's episodes end only on the time limit, so no transition is
//! terminal (the bootstrap is never cut), as the authors' code treats time limits.
//!
//! Hyper-parameters ([`Td3Settings::default`]) are the paper's (its Table 3 and Section 6.1),
//! except where this project fixes them for every method: the widths (`hidden` of
//! `configs/reacher.toml`, 64-64, where the paper uses 400-300), γ (the config's 0.9, where the
//! paper uses 0.99) and the budget (`steps_per_task`).
//!
//! Networks are candle MLPs (ReLU hidden layers; the actor's output through tanh), initialised
//! by [`seeded_init`] (PyTorch's default, from a seed), optimised by Adam (candle's `AdamW`
//! with no weight decay). Every random draw (initial weights, uniform actions, noise, episode
//! starts, minibatches) comes from ChaCha8 streams of the seed, and candle runs on one thread,
//! so a run repeats bit for bit.

use candle_core::{DType, Device, Module, Tensor};
use candle_nn::{linear, AdamW, Linear, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::episodes::Controller;
use super::gaussian;
use super::model::reward;
use crate::deep::net::{copy_vars, seeded_init};
use crate::deep::trainer::episode_seed;
use crate::env::Env;
use crate::reacher::config::{ReacherConfig, FEATURES, OBS_DIM};
use crate::reacher::env::{observe, Observation, Reacher};

/// The action's dimension.
pub const ACT_DIM: usize = 2;

/// TD3's hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Td3Settings {
    /// Environment steps (the budget; the DQN baseline's `steps_per_task`).
    pub steps: usize,
    /// Uniform random actions before the actor acts and updates start (the paper: 1000 for
    /// every task but HalfCheetah and Ant).
    pub start_steps: usize,
    /// Minibatch (the paper: 100).
    pub batch: usize,
    /// Adam learning rate of the actor (the paper: 1e-3).
    pub actor_lr: f64,
    /// Adam learning rate of the critics (the paper: 1e-3).
    pub critic_lr: f64,
    /// Polyak rate of the target networks (the paper: 0.005).
    pub tau: f64,
    /// Discount (the project's 0.9).
    pub gamma: f64,
    /// Exploration noise σ (the paper: 0.1 of the action range's half-width, 1 here).
    pub expl_noise: f64,
    /// Target smoothing noise σ̃ (the paper: 0.2).
    pub policy_noise: f64,
    /// Its clip c (the paper: 0.5).
    pub noise_clip: f64,
    /// Critic updates per actor and target update (the paper: 2).
    pub policy_delay: usize,
    /// Hidden widths of the actor and of each critic (the project's 64-64).
    pub hidden: Vec<usize>,
    /// Replay capacity (the paper: the whole run, 10⁶).
    pub replay: usize,
    /// Seed of every random stream.
    pub seed: u64,
}

impl Default for Td3Settings {
    fn default() -> Self {
        Td3Settings {
            steps: 100_000,
            start_steps: 1000,
            batch: 100,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            tau: 0.005,
            gamma: 0.9,
            expl_noise: 0.1,
            policy_noise: 0.2,
            noise_clip: 0.5,
            policy_delay: 2,
            hidden: vec![64, 64],
            replay: 1_000_000,
            seed: 0,
        }
    }
}

impl Td3Settings {
    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [("steps", self.steps), ("batch", self.batch), ("policy_delay", self.policy_delay)] {
            if v == 0 {
                return Err(format!("td3.{name} must be at least 1"));
            }
        }
        if self.replay < self.batch {
            return Err(format!("td3.replay = {} is below the batch {}", self.replay, self.batch));
        }
        for (name, v) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("td3.{name} = {v} must be positive"));
            }
        }
        for (name, v) in [
            ("tau", self.tau),
            ("expl_noise", self.expl_noise),
            ("policy_noise", self.policy_noise),
            ("noise_clip", self.noise_clip),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("td3.{name} = {v} must be ≥ 0"));
            }
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return Err(format!("td3.gamma = {} is outside [0, 1)", self.gamma));
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(format!("td3.hidden = {:?} needs at least one non-zero width", self.hidden));
        }
        Ok(())
    }
}

/// An MLP with ReLU hidden layers, its variables `{name}.{l}` in a [`VarMap`].
pub struct Mlp {
    layers: Vec<Linear>,
    tanh_out: bool,
}

impl Mlp {
    /// `inputs → hidden… → outputs`, the output through tanh when `tanh_out`.
    pub fn new(
        vars: &VarMap,
        name: &str,
        inputs: usize,
        hidden: &[usize],
        outputs: usize,
        tanh_out: bool,
    ) -> candle_core::Result<Mlp> {
        let vb = VarBuilder::from_varmap(vars, DType::F32, &Device::Cpu);
        let mut layers = Vec::new();
        let mut width = inputs;
        for (l, &h) in hidden.iter().chain(std::iter::once(&outputs)).enumerate() {
            layers.push(linear(width, h, vb.pp(format!("{name}.{l}")))?);
            width = h;
        }
        Ok(Mlp { layers, tanh_out })
    }
}

impl Module for Mlp {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let last = self.layers.len() - 1;
        let mut h = x.clone();
        for (l, layer) in self.layers.iter().enumerate() {
            h = layer.forward(&h)?;
            h = if l < last {
                h.relu()?
            } else if self.tanh_out {
                h.tanh()?
            } else {
                h
            };
        }
        Ok(h)
    }
}

/// The actor μ (`actor.*`) or the twin critics (`critic1.*`, `critic2.*`) in one var map.
struct Nets {
    vars: VarMap,
    actor: Mlp,
    critics: [Mlp; 2],
}

impl Nets {
    fn new(hidden: &[usize]) -> candle_core::Result<Nets> {
        let vars = VarMap::new();
        let actor = Mlp::new(&vars, "actor", OBS_DIM, hidden, ACT_DIM, true)?;
        let c = |name| Mlp::new(&vars, name, OBS_DIM + ACT_DIM, hidden, 1, false);
        let critics = [c("critic1")?, c("critic2")?];
        Ok(Nets { vars, actor, critics })
    }

    /// `[B, 1]` values of critic `i` at observations `[B, 6]` and actions `[B, 2]`.
    fn q(&self, i: usize, obs: &Tensor, act: &Tensor) -> candle_core::Result<Tensor> {
        self.critics[i].forward(&Tensor::cat(&[obs, act], 1)?)
    }
}

/// Variables of `vars` whose name starts with `prefix`, in name order.
fn vars_named(vars: &VarMap, prefix: &str) -> anyhow::Result<Vec<candle_core::Var>> {
    let data = vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
    let mut named: Vec<(&String, &candle_core::Var)> =
        data.iter().filter(|(n, _)| n.starts_with(prefix)).collect();
    named.sort_by(|a, b| a.0.cmp(b.0));
    Ok(named.into_iter().map(|(_, v)| v.clone()).collect())
}

/// A uniform replay of `(s, a, r, s')`, oldest overwritten first.
struct Replay {
    cap: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    next: Vec<f32>,
    len: usize,
    head: usize,
}

impl Replay {
    fn new(cap: usize) -> Replay {
        Replay { cap, obs: Vec::new(), act: Vec::new(), rew: Vec::new(), next: Vec::new(), len: 0, head: 0 }
    }

    fn push(&mut self, s: &Observation, a: [f64; 2], r: f64, s2: &Observation) {
        let f = |x: &[f64]| x.iter().map(|&v| v as f32).collect::<Vec<f32>>();
        if self.len < self.cap {
            self.obs.extend(f(s));
            self.act.extend(f(&a));
            self.rew.push(r as f32);
            self.next.extend(f(s2));
            self.len += 1;
        } else {
            let i = self.head;
            self.obs[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&f(s));
            self.act[i * ACT_DIM..(i + 1) * ACT_DIM].copy_from_slice(&f(&a));
            self.rew[i] = r as f32;
            self.next[i * OBS_DIM..(i + 1) * OBS_DIM].copy_from_slice(&f(s2));
        }
        self.head = (self.head + 1) % self.cap;
    }

    fn sample(&self, rng: &mut ChaCha8Rng, n: usize) -> Batch {
        let mut b = Batch::default();
        for _ in 0..n {
            let i = rng.random_range(0..self.len);
            b.obs.extend_from_slice(&self.obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
            b.act.extend_from_slice(&self.act[i * ACT_DIM..(i + 1) * ACT_DIM]);
            b.rew.push(self.rew[i]);
            b.next.extend_from_slice(&self.next[i * OBS_DIM..(i + 1) * OBS_DIM]);
        }
        b
    }
}

/// A minibatch, row-major.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// `[B, 6]` observations.
    pub obs: Vec<f32>,
    /// `[B, 2]` actions.
    pub act: Vec<f32>,
    /// `[B]` rewards `φ(s')ᵀw`.
    pub rew: Vec<f32>,
    /// `[B, 6]` next observations.
    pub next: Vec<f32>,
}

impl Batch {
    fn rows(&self) -> usize {
        self.rew.len()
    }
}

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    /// `mean (Q_1 − y)² + mean (Q_2 − y)²` before the step.
    pub critic_loss: f64,
    /// `−mean Q_1(s, μ(s))` before the actor's step, when the actor stepped.
    pub actor_loss: Option<f64>,
}

/// TD3's networks, optimisers and streams.
pub struct Td3 {
    /// The settings.
    pub settings: Td3Settings,
    online: Nets,
    target: Nets,
    actor_opt: AdamW,
    critic_opt: AdamW,
    noise_rng: ChaCha8Rng,
    /// Critic updates so far.
    pub updates: usize,
}

impl Td3 {
    /// Fresh networks from `settings.seed`, the targets copies of them.
    pub fn new(settings: Td3Settings) -> anyhow::Result<Td3> {
        settings.validate().map_err(anyhow::Error::msg)?;
        let online = Nets::new(&settings.hidden)?;
        seeded_init(&online.vars, settings.seed)?;
        let target = Nets::new(&settings.hidden)?;
        copy_vars(&online.vars, &target.vars)?;
        let adam = |lr| ParamsAdamW { lr, weight_decay: 0.0, ..ParamsAdamW::default() };
        let actor_opt = AdamW::new(vars_named(&online.vars, "actor.")?, adam(settings.actor_lr))?;
        let critic_opt = AdamW::new(vars_named(&online.vars, "critic")?, adam(settings.critic_lr))?;
        let noise_rng = ChaCha8Rng::seed_from_u64(settings.seed ^ 0x7D3_0015E);
        Ok(Td3 { settings, online, target, actor_opt, critic_opt, noise_rng, updates: 0 })
    }

    /// The online weights by name (`actor.*`, `critic1.*`, `critic2.*`).
    pub fn vars(&self) -> &VarMap {
        &self.online.vars
    }

    /// The target weights by name.
    pub fn target_vars(&self) -> &VarMap {
        &self.target.vars
    }

    /// μ(s) of the online actor at one observation.
    pub fn act(&self, obs: &Observation) -> anyhow::Result<[f64; 2]> {
        let x: Vec<f32> = obs.iter().map(|&v| v as f32).collect();
        let a = self.online.actor.forward(&Tensor::from_vec(x, (1, OBS_DIM), &Device::Cpu)?)?;
        let a: Vec<f32> = a.flatten_all()?.to_vec1()?;
        // tanh in f32 stays in [−1, 1], so the action is in the box without clipping.
        Ok([f64::from(a[0]), f64::from(a[1])])
    }

    /// The smoothing noise of one update: `clip(N(0, σ̃), −c, c)`, `[B, 2]` row-major.
    pub fn smoothing_noise(&mut self, rows: usize) -> Vec<f32> {
        let (s, c) = (self.settings.policy_noise, self.settings.noise_clip);
        (0..rows * ACT_DIM).map(|_| (s * gaussian(&mut self.noise_rng)).clamp(-c, c) as f32).collect()
    }

    /// The critics' target `y = r + γ·min_i Q'_i(s', clip(μ'(s') + noise, −1, 1))`, `[B, 1]`,
    /// cut from the graph.
    pub fn critic_target(&self, batch: &Batch, noise: &[f32]) -> candle_core::Result<Tensor> {
        let dev = Device::Cpu;
        let b = batch.rows();
        let next = Tensor::from_slice(&batch.next, (b, OBS_DIM), &dev)?;
        let noise = Tensor::from_slice(noise, (b, ACT_DIM), &dev)?;
        let a = (self.target.actor.forward(&next)? + noise)?.clamp(-1f32, 1f32)?;
        let q = self.target.q(0, &next, &a)?.minimum(&self.target.q(1, &next, &a)?)?;
        let r = Tensor::from_slice(&batch.rew, (b, 1), &dev)?;
        Ok((r + (q * self.settings.gamma)?)?.detach())
    }

    /// One TD3 update on `batch`: both critics, then every `policy_delay`-th time the actor
    /// and the Polyak step of the targets.
    pub fn update(&mut self, batch: &Batch) -> anyhow::Result<UpdateStats> {
        let dev = Device::Cpu;
        let b = batch.rows();
        let noise = self.smoothing_noise(b);
        let y = self.critic_target(batch, &noise)?;
        let obs = Tensor::from_slice(&batch.obs, (b, OBS_DIM), &dev)?;
        let act = Tensor::from_slice(&batch.act, (b, ACT_DIM), &dev)?;
        let l1 = (self.online.q(0, &obs, &act)? - &y)?.sqr()?.mean_all()?;
        let l2 = (self.online.q(1, &obs, &act)? - &y)?.sqr()?.mean_all()?;
        let critic_loss = (l1 + l2)?;
        let value = f64::from(critic_loss.to_scalar::<f32>()?);
        anyhow::ensure!(value.is_finite(), "TD3's critic loss is {value} at update {}", self.updates);
        self.critic_opt.backward_step(&critic_loss)?;
        self.updates += 1;
        let mut actor_loss = None;
        if self.updates.is_multiple_of(self.settings.policy_delay) {
            let loss = self.online.q(0, &obs, &self.online.actor.forward(&obs)?)?.mean_all()?.neg()?;
            actor_loss = Some(f64::from(loss.to_scalar::<f32>()?));
            self.actor_opt.backward_step(&loss)?;
            self.polyak()?;
        }
        Ok(UpdateStats { critic_loss: value, actor_loss })
    }

    /// `θ' ← τθ + (1 − τ)θ'` for every target variable.
    fn polyak(&self) -> anyhow::Result<()> {
        let tau = self.settings.tau;
        let src = self.online.vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
        let dst = self.target.vars.data().lock().map_err(|_| anyhow::anyhow!("poisoned var map"))?;
        for (name, t) in dst.iter() {
            let s = src.get(name).ok_or_else(|| anyhow::anyhow!("online networks lack {name}"))?;
            t.set(&((s.as_tensor() * tau)? + (t.as_tensor() * (1.0 - tau))?)?)?;
        }
        Ok(())
    }
}

/// One learning-curve point.
#[derive(Debug, Clone, Serialize)]
pub struct CurvePoint {
    /// Environment steps so far.
    pub step: usize,
    /// Mean return of the deterministic actor on the curve's episodes.
    pub mean_return: f64,
    /// The latest critic loss.
    pub critic_loss: f64,
}

/// A finished training run.
pub struct Trained {
    /// The learner, its actor final.
    pub td3: Td3,
    /// Return on the curve's episodes every `curve_every` steps.
    pub curve: Vec<CurvePoint>,
    /// Wall seconds of training (the curve included).
    pub wall_seconds: f64,
}

/// Trains TD3 on task `w` for `settings.steps` environment steps, one update per step after
/// `start_steps`. Every `curve_every` steps (0: never) the deterministic actor is scored on
/// `curve_episodes` episodes whose starts are disjoint from training and from evaluation;
/// `progress(step, msg)` is called after every step.
pub fn train(
    cfg: &ReacherConfig,
    w: &[f64],
    settings: Td3Settings,
    curve_every: usize,
    curve_episodes: usize,
    progress: &mut dyn FnMut(usize, &dyn Fn() -> String),
) -> anyhow::Result<Trained> {
    let started = std::time::Instant::now();
    let seed = settings.seed;
    let mut td3 = Td3::new(settings.clone())?;
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    let mut replay = Replay::new(settings.replay);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut batch_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xBA7C4);
    let mut obs = env.reset(episode_seed(seed, 0));
    let mut phi = [0.0; FEATURES];
    let mut curve = Vec::new();
    let mut last_loss = f64::NAN;
    for step in 0..settings.steps {
        let a = if step < settings.start_steps {
            [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)]
        } else {
            let mu = td3.act(&obs)?;
            let mut a = [0.0; 2];
            for (x, m) in a.iter_mut().zip(mu) {
                *x = (m + settings.expl_noise * gaussian(&mut rng)).clamp(-1.0, 1.0);
            }
            a
        };
        let (next, done) = env.step_continuous(a, &mut phi)?;
        replay.push(&obs, a, reward(&phi, w), &next);
        obs = if done { env.reset(episode_seed(seed, step as u64 + 1)) } else { next };
        if step + 1 >= settings.start_steps && replay.len >= settings.batch {
            last_loss = td3.update(&replay.sample(&mut batch_rng, settings.batch))?.critic_loss;
        }
        let done_steps = step + 1;
        if curve_every > 0 && (done_steps.is_multiple_of(curve_every) || done_steps == settings.steps) {
            let mean_return = curve_return(cfg, &td3, w, seed, curve_episodes)?;
            curve.push(CurvePoint { step: done_steps, mean_return, critic_loss: last_loss });
        }
        let latest = curve.last().map(|c| c.mean_return);
        progress(done_steps, &|| {
            let ret = latest.map_or_else(|| "–".into(), |r| format!("{r:.2}"));
            let loss = if last_loss.is_finite() { format!("{last_loss:.2e}") } else { "–".into() };
            format!("critic loss {loss}, curve return {ret}")
        });
    }
    Ok(Trained { td3, curve, wall_seconds: started.elapsed().as_secs_f64() })
}

/// Seed of learning-curve episode `k`: neither a training start ([`episode_seed`]) nor an
/// evaluation one ([`crate::deep::eval::eval_seed`]).
pub fn curve_seed(seed: u64, k: usize) -> u64 {
    0xC0DE_0000_0000_0000 ^ (seed << 20) ^ k as u64
}

fn curve_return(
    cfg: &ReacherConfig,
    td3: &Td3,
    w: &[f64],
    seed: u64,
    episodes: usize,
) -> anyhow::Result<f64> {
    let mut env = Reacher::new(cfg.clone()).map_err(anyhow::Error::msg)?;
    let mut actor = Actor(td3);
    let mut total = 0.0;
    for k in 0..episodes {
        total += super::episodes::run_episode(&mut env, curve_seed(seed, k), w, 0, &mut actor)?.ret;
    }
    Ok(total / episodes.max(1) as f64)
}

/// The deterministic actor as a controller.
pub struct Actor<'a>(pub &'a Td3);

impl Controller for Actor<'_> {
    fn act(&mut self, env: &Reacher) -> anyhow::Result<[f64; 2]> {
        self.0.act(&observe(&env.state()))
    }
}

#[cfg(test)]
mod tests;

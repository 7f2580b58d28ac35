//! The training loop, whatever the method: collect, replay, update, evaluate, checkpoint,
//! resume, report progress.
//!
//! The loop knows a method only through [`Method`] (see [`super::method`] for why the seam is
//! cut there). It owns what must be the same for every method so that runs compare and resume
//! alike: the task schedule (`steps_per_task` environment steps per training task, in order),
//! the replay buffer and when updates start (`warmup`), the learning-rate schedule, the one
//! random stream, the NaN checks and what they keep, and the checkpoint layout.
//!
//! Settling ([`Trainer::settle`]) is a second, shorter loop over the same parts: updates on the
//! finished run's replay buffer with no environment steps, for methods that can settle.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::checkpoint::{self, EvalPoint, Meta};
use super::config::TrainConfig;
use super::method::{self, Action, Method, NotFinite, Objective, Update};
use super::policy::SfPolicy;
use super::replay::Replay;
use crate::env::Env;
use crate::reacher::config::FEATURES;
use crate::reacher::env::{Observation, Reacher};

mod adapt;
mod offline;

pub use adapt::AdaptSettings;

#[cfg(test)]
pub(crate) use offline::random_replay;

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

/// The trainer's whole state: the loop's, plus one method.
pub struct Trainer {
    /// The configuration.
    pub cfg: TrainConfig,
    method: Box<dyn Method>,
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
    /// A fresh trainer of the method `cfg.method` names, writing to `run`.
    pub fn new(
        cfg: TrainConfig,
        objective: Objective,
        run: &Path,
        command: String,
    ) -> anyhow::Result<Trainer> {
        cfg.validate().map_err(anyhow::Error::msg)?;
        let method = method::build(&cfg, objective)?;
        let mut env = Reacher::new(cfg.reacher.clone()).map_err(anyhow::Error::msg)?;
        let obs = env.reset(episode_seed(cfg.seed, 0));
        Ok(Trainer {
            replay: Replay::new(cfg.replay, method.spec().shape.features, method.spec().shape.action_space),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            method,
            cfg,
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
        t.method.learner_mut().load(&dir)?;
        let replay = dir.join(checkpoint::REPLAY_FILE);
        if replay.exists() {
            let shape = &t.method.spec().shape;
            t.replay = Replay::load(&replay, t.cfg.replay, shape.features, shape.action_space)?;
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
        self.method.spec().tasks.len() * self.cfg.steps_per_task
    }

    fn task(&self) -> usize {
        (self.step / self.cfg.steps_per_task).min(self.method.spec().tasks.len() - 1)
    }

    /// A method's [`NotFinite`] as [`NonFinite`], with where the run is and what it keeps.
    pub(super) fn halt(&self, e: anyhow::Error) -> anyhow::Error {
        match e.downcast::<NotFinite>() {
            Ok(NotFinite(what)) => self.non_finite(what).into(),
            Err(e) => e,
        }
    }

    fn update(&mut self, task: usize) -> anyhow::Result<f64> {
        let batch = self.replay.sample(self.cfg.batch, &mut self.rng);
        let lr = self.cfg.lr_at(self.step);
        let u = lend(&mut self.rng, self.updates, self.poison_at_update, task, lr);
        let done = match self.method.update(batch, u) {
            Ok(l) => l,
            Err(e) => return Err(self.halt(e)),
        };
        self.updates += 1;
        Ok(done)
    }

    /// Which update is in use: "fast" or "candle" (configured, or the fallback).
    pub fn backend(&self) -> &'static str {
        self.method.learner().backend()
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
        self.method.learner().policy()
    }

    /// Writes a checkpoint now.
    pub fn checkpoint(&mut self, started: Instant) -> anyhow::Result<PathBuf> {
        let spec = self.method.spec();
        let meta = Meta {
            kind: spec.kind.into(),
            shape: spec.shape.clone(),
            config: self.cfg.clone(),
            tasks: spec.tasks.clone(),
            dqn_task: spec.dqn_task.clone(),
            step: self.step,
            updates: self.updates,
            rng_word_pos: self.rng.get_word_pos().to_string(),
            history: self.history.clone(),
            wall_seconds: self.wall_before + started.elapsed().as_secs_f64(),
            command: self.command.clone(),
        };
        let (online, target) = self.method.learner().vars()?;
        let dir = checkpoint::save(&self.run, online, target, &self.replay, &meta)?;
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
        // A trainer starts (or resumes) at an episode's first step.
        let mut episode_begun = false;
        while self.step < end {
            // The task of this step; the counters below advance after it.
            let task = self.task();
            if !episode_begun {
                self.method.begin_episode(task, &mut self.rng);
                episode_begun = true;
            }
            let a = self.method.act(&self.obs, task, self.cfg.epsilon_train, &mut self.rng)?;
            let (next, done) = step(&mut self.env, a, &mut phi)?;
            if self.poison_features_at_step == Some(self.step) {
                phi[0] = f64::NAN;
            }
            if phi.iter().any(|x| !x.is_finite()) || next.iter().any(|x| !x.is_finite()) {
                return Err(self.non_finite("features").into());
            }
            let f = self.method.features(&phi);
            self.replay.push(&self.obs, a, &f, &next)?;
            self.obs =
                if done { self.env.reset(episode_seed(self.cfg.seed, self.step as u64 + 1)) } else { next };
            episode_begun &= !done;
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
                self.method.learner_mut().poison()?;
            }
            if self.step.is_multiple_of(1000) && !self.method.learner().weights_finite()? {
                return Err(self.non_finite("weights").into());
            }
            if self.step.is_multiple_of(self.cfg.eval_every) || self.step == total {
                let r = self.method.evaluate(task)?;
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

/// What the loop lends a method for update number `index` (counted from 0).
fn lend(rng: &mut ChaCha8Rng, index: usize, poison_at: Option<usize>, task: usize, lr: f64) -> Update<'_> {
    Update { task, lr, index, poison: poison_at == Some(index), rng }
}

/// One environment step with a method's action: by index on the torque grid, or a torque of
/// the box (which the environment refuses outside it; a method never sends one).
fn step(env: &mut Reacher, a: Action, phi: &mut [f64; FEATURES]) -> anyhow::Result<(Observation, bool)> {
    Ok(match a {
        Action::Index(i) => env.step(i, phi),
        Action::Box(a) => env.step_continuous(a, phi)?,
    })
}

/// The seed of the episode that starts after `step` environment steps of a run.
pub fn episode_seed(seed: u64, step: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ step
}

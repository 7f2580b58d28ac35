//! The trainer's parts driven without the loop: settling a finished run (updates on its replay
//! buffer, no environment step), and the single updates and random prefill that the speed
//! benchmark and the tests use. They live apart from `train` because none of them collects
//! data or evaluates, yet each must update exactly as the loop does (same stream, same
//! counters, same NaN handling), which is why they share its `lend` and `halt`.

use rand_chacha::ChaCha8Rng;

use super::{episode_seed, lend, step, Trainer};
use crate::deep::method::Method;
use crate::deep::replay::Replay;
use crate::deep::sfdqn::Settle;
use crate::env::Env;
use crate::reacher::config::FEATURES;
use crate::reacher::env::{Observation, Reacher};
#[cfg(test)]
use {crate::deep::config::TrainConfig, rand::SeedableRng};

impl Trainer {
    /// Settles a finished run (see [`Settling`](crate::deep::sfdqn::Settling)): `updates` more
    /// updates on its replay buffer with `targets`' bootstrap policies, every policy on every
    /// step, the rate falling linearly from `lr` to 0, no environment step. A method without
    /// fixed source policies refuses first, with its reason. `progress` gets the count of
    /// settling updates done and the loss.
    pub fn settle(
        &mut self,
        updates: usize,
        targets: Settle,
        mut progress: impl FnMut(usize, f64),
    ) -> anyhow::Result<()> {
        let total = self.total_steps();
        self.method.settling().map_err(anyhow::Error::msg)?;
        anyhow::ensure!(
            self.step == total,
            "settling follows a finished run; this one is at environment step {} of {}",
            self.step,
            total
        );
        anyhow::ensure!(
            self.replay.len() >= self.cfg.batch,
            "the replay buffer holds {} transitions, fewer than a batch of {}",
            self.replay.len(),
            self.cfg.batch
        );
        self.method.settling().map_err(anyhow::Error::msg)?.begin(targets, &self.replay)?;
        let last = self.method.spec().tasks.len() - 1;
        for n in 0..updates {
            let idx = self.replay.sample_indices(self.cfg.batch, &mut self.rng);
            let batch = self.replay.gather(&idx);
            let lr = self.cfg.lr * (1.0 - n as f64 / updates as f64);
            let u = lend(&mut self.rng, self.updates, self.poison_at_update, last, lr);
            let done = self.method.settling().map_err(anyhow::Error::msg)?.update(&idx, &batch, u);
            let l = done.map_err(|e| self.halt(e))?;
            self.updates += 1;
            progress(n + 1, l);
        }
        if !self.method.learner().weights_finite()? {
            return Err(self.non_finite("weights").into());
        }
        Ok(())
    }

    /// Adds `n` transitions of uniformly random actions to the replay buffer, with no updates
    /// (for benchmarks and tests: a buffer to sample from without training).
    pub fn prefill_random(&mut self, n: usize) -> anyhow::Result<()> {
        let Trainer { method, replay, rng, env, obs, cfg, .. } = self;
        fill_random(method.as_ref(), env, obs, replay, rng, cfg.seed, n)
    }

    fn ensure_update(&self, task: usize) -> anyhow::Result<()> {
        let tasks = self.method.spec().tasks.len();
        anyhow::ensure!(task < tasks, "task {task}: this run has {tasks} tasks");
        Ok(())
    }

    /// One gradient update exactly as training takes it on task `task` (policies `0..=task`
    /// trained), returning the loss.
    pub fn update_once(&mut self, task: usize) -> anyhow::Result<f64> {
        self.ensure_update(task)?;
        anyhow::ensure!(
            self.replay.len() >= self.cfg.batch,
            "the replay buffer holds {} transitions, fewer than a batch of {}",
            self.replay.len(),
            self.cfg.batch
        );
        self.update(task)
    }

    /// One update on task `task` recorded as JSON for the PyTorch twin (see
    /// [`Method::update_record`]).
    pub fn update_record(&mut self, task: usize) -> anyhow::Result<serde_json::Value> {
        self.ensure_update(task)?;
        let batch = self.replay.sample(self.cfg.batch, &mut self.rng);
        let lr = self.cfg.lr_at(self.step);
        let u = lend(&mut self.rng, self.updates, self.poison_at_update, task, lr);
        let record = match self.method.update_record(batch, u) {
            Ok(r) => r,
            Err(e) => return Err(self.halt(e)),
        };
        self.updates += 1;
        Ok(record)
    }
}

/// `n` transitions of `method`'s random actions into `replay`, episodes seeded from `seed`.
fn fill_random(
    method: &dyn Method,
    env: &mut Reacher,
    obs: &mut Observation,
    replay: &mut Replay,
    rng: &mut ChaCha8Rng,
    seed: u64,
    n: usize,
) -> anyhow::Result<()> {
    let mut phi = [0.0; FEATURES];
    for _ in 0..n {
        let a = method.random_action(rng);
        let (next, done) = step(env, a, &mut phi)?;
        anyhow::ensure!(phi.iter().chain(&next).all(|x| x.is_finite()), "the reacher gave a non-finite step");
        let f = method.features(&phi);
        replay.push(obs, a, &f, &next)?;
        *obs = if done { env.reset(episode_seed(seed, replay.len() as u64)) } else { next };
    }
    Ok(())
}

/// The replay buffer and random stream a fresh [`Trainer`] of `method` holds after
/// [`Trainer::prefill_random`]`(n)`, for tests of a method on its own.
#[cfg(test)]
pub(crate) fn random_replay(method: &dyn Method, cfg: &TrainConfig, n: usize) -> (Replay, ChaCha8Rng) {
    let mut env = Reacher::new(cfg.reacher.clone()).unwrap();
    let mut obs = env.reset(episode_seed(cfg.seed, 0));
    let shape = &method.spec().shape;
    let mut replay = Replay::new(cfg.replay, shape.features, shape.action_space);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    fill_random(method, &mut env, &mut obs, &mut replay, &mut rng, cfg.seed, n).unwrap();
    (replay, rng)
}

//! The seam between the training loop and what it trains: one [`Method`] per learning rule.
//!
//! [`Trainer`](super::trainer::Trainer) owns the loop — collect a step, store it, update,
//! evaluate, checkpoint, resume, report — and never asks which method it runs. Everything that
//! differs between SF-DQN (with its DQN baseline, [`super::sfdqn`]) and USFA
//! ([`super::usfa`]) sits behind this trait, as `train()` and the policy class do in
//! Stable-Baselines3's off-policy algorithms: a new method is a new module and one arm of
//! [`build`], and the loop does not change.
//!
//! Why the trait is cut where it is:
//!
//! - **The loop keeps the RNG, the replay and the counters**, and lends them per call
//!   ([`Update`]). One ChaCha8 stream drives exploration, minibatches and a method's own draws
//!   (USFA's z), in the order the loop makes the calls, so a run is a function of its seed and a
//!   resumed run continues the stream where the checkpoint left it, whatever the method.
//! - **The loop samples the minibatch**, the method computes its targets and descends. Each
//!   method differs in its targets (SF-DQN: one bootstrap per policy; USFA: one per drawn z), not
//!   in how transitions are drawn.
//! - **`act` returns an [`Action`]**, which the loop hands to the environment and the replay
//!   without looking inside: an index into the reacher's torque grid, or a torque in the box
//!   ([`super::continuous`], `ψ_j(s, a) = C_j(s)·B(a)`, its greedy step the maximum of a
//!   quadratic in a), which has its own replay column and environment step. ε and exploration
//!   noise are the method's, since "a random action" means something different on a grid and
//!   in a box.
//! - **The networks are a [`Learner`]** — online and target weights by checkpoint name, the
//!   optimizer, the fast update when it applies — which the loop reads through
//!   [`Method::learner`] only to save, load, export, and check for NaNs. The checkpoint format is
//!   therefore the same for every method.
//! - **A non-finite loss is an error the method raises** ([`NotFinite`]) before it takes a step;
//!   the loop adds where the run was and which checkpoint survives.
//! - **What only one method can do is a default that refuses** ([`Method::settling`],
//!   [`Method::update_record`]), with the method's own reason, so the loop needs no test of
//!   kind.

use rand_chacha::ChaCha8Rng;

use super::config::{ActionSpace, Method as MethodName, TrainConfig};
use super::continuous::Continuous;
use super::eval::mean_return_of;
use super::learner::Learner;
use super::net::NetShape;
use super::policy::{gpi_action, SfPolicy};
use super::replay::Batch;
use super::sfdqn::{Settling, SfDqn};
use super::usfa::Usfa;
use crate::reacher::config::{FEATURES, OBS_DIM, TARGETS, TRAIN_TARGETS};
use crate::reacher::env::Observation;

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

/// What a method chose to do at one environment step; the environment and the replay take it
/// as it is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    /// One of the reacher's `ACTIONS` torque pairs, by index (stored in the replay as u32).
    Index(usize),
    /// A point of the torque box `[−1, 1]²` (stored in the replay as two f32 columns). A method
    /// never returns one outside the box: the environment refuses it.
    Box([f64; 2]),
}

/// What a checkpoint records of the method, and what resuming rebuilds it from.
#[derive(Debug, Clone)]
pub struct Spec {
    /// `"sfdqn"`, `"dqn"` or `"usfa"`.
    pub kind: &'static str,
    /// The network's shape.
    pub shape: NetShape,
    /// Task weights per policy (or the candidate tasks of a universal network) in the network's
    /// feature space; one per training task, so their count sets the run's length.
    pub tasks: Vec<Vec<f64>>,
    /// For DQN: the 12-feature task whose reward `φᵀw` it learns.
    pub dqn_task: Option<Vec<f64>>,
}

impl Spec {
    /// The mean return of GPI over the policies learned so far (0..=i) on training task i (DQN:
    /// its one task), greedy in the network's action space ([`gpi_action`]) and with the
    /// config's test ε: the learning curve's point for SF-DQN and its continuous version alike.
    pub fn gpi_return(&self, cfg: &TrainConfig, policy: &SfPolicy, i: usize) -> anyhow::Result<f64> {
        let w12 = self.dqn_task.as_ref().unwrap_or(&self.tasks[i]);
        let (shape, task) = (&self.shape, &self.tasks[i]);
        let choose =
            |psi: &[f32]| gpi_action(shape.action_space, psi, shape.actions, shape.features, task, 0..=i).1;
        mean_return_of(policy, &cfg.reacher, w12, cfg.eval_episodes, cfg.seed, cfg.epsilon_test, choose)
    }

    /// The spec of a method with one network head per training task (SF-DQN and its continuous
    /// version): P = the tasks' count and d = 12 for `Objective::Sf`, one head of one feature
    /// (the reward `φᵀw`) for `Objective::Dqn`; `actions` per head in `action_space`.
    pub fn per_task(
        cfg: &TrainConfig,
        objective: Objective,
        actions: usize,
        action_space: ActionSpace,
    ) -> Spec {
        let (kind, tasks, dqn_task, features) = match objective {
            Objective::Sf(ws) => ("sfdqn", ws, None, FEATURES),
            Objective::Dqn(w) => ("dqn", vec![vec![1.0]], Some(w), 1),
        };
        let shape = NetShape {
            inputs: OBS_DIM,
            hidden: cfg.hidden.clone(),
            policies: tasks.len(),
            actions,
            features,
            layout: cfg.layout,
            head: cfg.head,
            task_inputs: 0,
            action_space,
        };
        Spec { kind, shape, tasks, dqn_task }
    }
}

/// What the loop lends a method for one gradient update.
pub struct Update<'a> {
    /// The training task of the step: policies `0..=task` learn.
    pub task: usize,
    /// The learning rate of this update.
    pub lr: f64,
    /// Updates taken before this one (the target network syncs when `index + 1` is a multiple
    /// of `target_sync`).
    pub index: usize,
    /// Test hook: make this update's loss NaN, so the method's own check stops it.
    pub poison: bool,
    /// The run's one random stream, for whatever the method draws.
    pub rng: &'a mut ChaCha8Rng,
}

/// A loss that is not finite: the method raises it instead of stepping, and the loop turns it
/// into [`NonFinite`](super::trainer::NonFinite) with the run's position and surviving checkpoint.
#[derive(Debug, thiserror::Error)]
#[error("non-finite {0}")]
pub struct NotFinite(pub &'static str);

/// One learning rule, as the training loop sees it.
pub trait Method {
    /// Kind, shape and tasks, for checkpoints and for the loop's schedule.
    fn spec(&self) -> &Spec;

    /// The reward features the method learns from, from the environment's 12: all of them for
    /// SFs, the one reward `φᵀw` for a DQN objective (`Spec::dqn_task`).
    fn features(&self, phi: &[f64; FEATURES]) -> Vec<f64> {
        match &self.spec().dqn_task {
            None => phi.to_vec(),
            Some(w) => vec![phi.iter().zip(w).map(|(a, b)| a * b).sum()],
        }
    }

    /// A uniformly random action (prefilling a replay buffer).
    fn random_action(&self, rng: &mut ChaCha8Rng) -> Action;

    /// Called at the first step of every episode on training task `task`, before [`Method::act`]:
    /// a method whose behaviour changes per episode draws it here, from the run's stream (USFA's
    /// own behaviour task). The default draws nothing.
    fn begin_episode(&mut self, _task: usize, _rng: &mut ChaCha8Rng) {}

    /// The behaviour on training task `task`: the method's exploration at rate `epsilon`
    /// around its greedy choice.
    fn act(
        &self,
        obs: &Observation,
        task: usize,
        epsilon: f64,
        rng: &mut ChaCha8Rng,
    ) -> anyhow::Result<Action>;

    /// One TD update on `batch`: the method's targets and one descent step, returning the loss.
    /// A non-finite loss is [`NotFinite`] and no step is taken.
    fn update(&mut self, batch: Batch, u: Update<'_>) -> anyhow::Result<f64>;

    /// The greedy mean return on training task `task`, as the behaviour would act without ε.
    fn evaluate(&self, task: usize) -> anyhow::Result<f64>;

    /// The networks: what checkpoints save and resume loads, and what export reads.
    fn learner(&self) -> &Learner;

    /// The networks, to load or (test hook) to poison.
    fn learner_mut(&mut self) -> &mut Learner;

    /// Settling (fitting the SFs of fixed source policies after training), or why the method
    /// has nothing to settle.
    fn settling(&mut self) -> Result<&mut dyn Settling, &'static str> {
        Err("settling fits the SFs of fixed source policies; this method has none")
    }

    /// One update recorded for the PyTorch twin (`bench/torch_sfdqn.py --check`), or why the
    /// method has no twin.
    fn update_record(&mut self, _batch: Batch, _u: Update<'_>) -> anyhow::Result<serde_json::Value> {
        anyhow::bail!("the update record is written for SF-DQN networks")
    }
}

/// The method `cfg.method` and `cfg.action_space` name, for `objective`.
pub fn build(cfg: &TrainConfig, objective: Objective) -> anyhow::Result<Box<dyn Method>> {
    Ok(match (cfg.method, cfg.action_space) {
        (MethodName::Sfdqn, ActionSpace::Discrete) => Box::new(SfDqn::new(cfg, objective)?),
        (MethodName::Sfdqn, ActionSpace::Continuous) => Box::new(Continuous::new(cfg, objective)?),
        (MethodName::Usfa, ActionSpace::Discrete) => Box::new(Usfa::new(cfg, objective)?),
        (MethodName::Usfa, ActionSpace::Continuous) => anyhow::bail!(
            "action_space = \"continuous\" is trained with method = \"sfdqn\"; method = \"usfa\" has no \
             continuous version"
        ),
    })
}

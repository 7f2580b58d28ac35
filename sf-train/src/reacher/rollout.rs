//! Recorded episodes: what `sf-train reacher rollout --json` prints and `render` draws.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::config::{ReacherConfig, FEATURES, TARGETS, TEST_TARGETS, TRAIN_TARGETS};
use super::controller::ReachController;
use super::env::Reacher;
use crate::env::Env;

/// How actions are chosen in a recorded episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScriptedPolicy {
    /// Uniform over the 9 actions, from the episode seed.
    Random,
    /// Always action 4: no torque.
    Zero,
    /// The inverse-kinematics servo toward a target.
    Reach,
}

/// The constants a consumer needs to interpret a rollout.
#[derive(Debug, Clone, Serialize)]
pub struct Constants {
    /// `[l1, l2]`: shoulder→elbow and elbow→tip (m).
    pub link_lengths: [f64; 2],
    /// The 12 targets `[x, y]` (m).
    pub targets: Vec<[f64; 2]>,
    /// Indices of the training targets.
    pub train_targets: Vec<usize>,
    /// Indices of the test targets.
    pub test_targets: Vec<usize>,
    /// Control period (s).
    pub dt: f64,
    /// Physics step (s).
    pub physics_dt: f64,
    /// Physics steps per control step.
    pub substeps: usize,
    /// Joint torque for action component ±1 (N·m).
    pub torque_scale: f64,
    /// Viscous joint damping (N·m·s/rad).
    pub damping: f64,
    /// Joint armature (kg·m²).
    pub armature: f64,
    /// Link masses (kg).
    pub masses: [f64; 2],
    /// Link inertias about their centres of mass (kg·m²).
    pub inertias: [f64; 2],
    /// Control steps per episode.
    pub episode_steps: usize,
    /// c in `φ_k = 1 − c·δ_k`.
    pub feature_scale: f64,
    /// The action-index convention.
    pub action_index: &'static str,
    /// The observation encoding the networks see.
    pub observation: &'static str,
}

impl Constants {
    /// The constants of `cfg`.
    pub fn of(cfg: &ReacherConfig) -> Constants {
        Constants {
            link_lengths: cfg.link_lengths,
            targets: TARGETS.to_vec(),
            train_targets: TRAIN_TARGETS.to_vec(),
            test_targets: TEST_TARGETS.to_vec(),
            dt: cfg.control_dt(),
            physics_dt: cfg.physics_dt,
            substeps: cfg.substeps,
            torque_scale: cfg.torque_scale,
            damping: cfg.damping,
            armature: cfg.armature,
            masses: [cfg.link(0).mass, cfg.link(1).mass],
            inertias: [cfg.link(0).inertia, cfg.link(1).inertia],
            episode_steps: cfg.episode_steps,
            feature_scale: cfg.feature_scale,
            action_index: "3*(i1+1) + (i2+1), i in {-1,0,1}: torque = torque_scale*[i1, i2]",
            observation: "[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]",
        }
    }
}

/// One control step, after it was taken.
#[derive(Debug, Clone, Serialize)]
pub struct StepRecord {
    /// Control step index, from 1.
    pub t: usize,
    /// `[θ1, θ2, θ̇1, θ̇2]` after the step, angles wrapped to (−π, π].
    pub state: [f64; 4],
    /// The action index taken; `None` for a continuous action (then `torque` says it all).
    pub action: Option<usize>,
    /// The joint torques applied (N·m).
    pub torque: [f64; 2],
    /// The tip after the step.
    pub tip: [f64; 2],
    /// φ after the step.
    pub phi: [f64; FEATURES],
}

/// A recorded episode.
#[derive(Debug, Clone, Serialize)]
pub struct Rollout {
    /// The constants.
    pub constants: Constants,
    /// The state at reset.
    pub initial_state: [f64; 4],
    /// The tip at reset.
    pub initial_tip: [f64; 2],
    /// Every step.
    pub steps: Vec<StepRecord>,
}

/// Records `steps` control steps from `reset(seed)` under `policy` (`target` for `Reach`).
pub fn record(
    cfg: &ReacherConfig,
    seed: u64,
    steps: usize,
    policy: ScriptedPolicy,
    target: usize,
) -> Result<Rollout, String> {
    let mut env = Reacher::new(cfg.clone())?;
    env.reset(seed);
    let goal =
        *TARGETS.get(target).ok_or_else(|| format!("--target {target}: there are 12 targets, 0..=11"))?;
    let controller = ReachController::new(cfg, goal);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let (initial_state, initial_tip) = (env.state(), env.tip());
    let mut phi = [0.0; FEATURES];
    let mut out = Vec::with_capacity(steps);
    for t in 1..=steps {
        let action = match policy {
            ScriptedPolicy::Random => rng.random_range(0..9),
            ScriptedPolicy::Zero => 4,
            ScriptedPolicy::Reach => controller.act(&env.state()),
        };
        let torque = env.torque(action);
        env.step(action, &mut phi);
        out.push(StepRecord { t, state: env.state(), action: Some(action), torque, tip: env.tip(), phi });
    }
    Ok(Rollout { constants: Constants::of(cfg), initial_state, initial_tip, steps: out })
}

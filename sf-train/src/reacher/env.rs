//! The reacher as an [`Env`]: raw state, the observation the networks see, and the features.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::analytic::tip;
use super::config::{action_signs, wrap_angle, ReacherConfig, ACTIONS, FEATURES, OBS_DIM, TARGETS};
use super::sim::ArmSim;
use crate::env::Env;

/// What the networks see: `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`, angles as cos/sin so the
/// wrap at ±π is invisible, rates in rad/s. Separate from the raw state `[θ1, θ2, θ̇1, θ̇2]`.
pub type Observation = [f64; OBS_DIM];

/// The encoding of a raw state as an [`Observation`].
pub fn observe(state: &[f64; 4]) -> Observation {
    let [t1, t2, w1, w2] = *state;
    [t1.cos(), t1.sin(), t2.cos(), t2.sin(), w1, w2]
}

/// `φ_k = 1 − c·δ_k`, with δ_k the distance from `tip` to target k.
pub fn features(tip: [f64; 2], c: f64) -> [f64; FEATURES] {
    let mut phi = [0.0; FEATURES];
    for (p, t) in phi.iter_mut().zip(TARGETS.iter()) {
        *p = 1.0 - c * ((tip[0] - t[0]).powi(2) + (tip[1] - t[1]).powi(2)).sqrt();
    }
    phi
}

/// The reacher environment.
pub struct Reacher {
    cfg: ReacherConfig,
    sim: ArmSim,
    t: usize,
}

impl Reacher {
    /// A reacher with validated constants, at rest at θ = 0 until the first `reset`.
    pub fn new(cfg: ReacherConfig) -> Result<Reacher, String> {
        cfg.validate()?;
        let sim = ArmSim::new(&cfg, [0.0; 2], [0.0; 2]);
        Ok(Reacher { cfg, sim, t: 0 })
    }

    /// The constants.
    pub fn config(&self) -> &ReacherConfig {
        &self.cfg
    }

    /// Puts the arm at a given raw state `[θ1, θ2, θ̇1, θ̇2]` and restarts the episode clock.
    pub fn set_state(&mut self, state: [f64; 4]) {
        self.sim = ArmSim::new(&self.cfg, [state[0], state[1]], [state[2], state[3]]);
        self.t = 0;
    }

    /// The raw state `[θ1, θ2, θ̇1, θ̇2]`, angles wrapped to (−π, π].
    pub fn state(&self) -> [f64; 4] {
        let [t1, t2, w1, w2] = self.sim.joint_state();
        [wrap_angle(t1), wrap_angle(t2), w1, w2]
    }

    /// The end-effector position from rapier's body pose.
    pub fn tip(&self) -> [f64; 2] {
        self.sim.tip()
    }

    /// Joint torques (N·m) of action `index`.
    pub fn torque(&self, index: usize) -> [f64; 2] {
        let s = action_signs(index);
        [s[0] * self.cfg.torque_scale, s[1] * self.cfg.torque_scale]
    }

    /// Control steps taken in this episode.
    pub fn t(&self) -> usize {
        self.t
    }

    /// The tip position from forward kinematics of the current angles (equals [`Reacher::tip`]).
    pub fn tip_from_angles(&self) -> [f64; 2] {
        let s = self.state();
        tip(self.cfg.link_lengths, s[0], s[1])
    }
}

impl Env for Reacher {
    type Obs = Observation;
    fn actions(&self) -> usize {
        ACTIONS
    }
    fn features(&self) -> usize {
        FEATURES
    }
    /// Angles uniform in `[−init_angle, init_angle]`, rates uniform in
    /// `[−init_speed, init_speed]`, from a ChaCha8 stream of `seed`.
    fn reset(&mut self, seed: u64) -> Observation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (a, v) = (self.cfg.init_angle, self.cfg.init_speed);
        let mut u = |x: f64| if x > 0.0 { rng.random_range(-x..=x) } else { 0.0 };
        let state = [u(a), u(a), u(v), u(v)];
        self.set_state(state);
        observe(&self.state())
    }
    /// `action` must be below 9; a larger index is treated as 8 (callers such as the HIL
    /// harness validate untrusted actions before stepping).
    ///
    /// φ is computed **after** the physics step, from the new tip position (Gymnasium's Reacher
    /// computed it before the step until v5, issue #821). `done` marks the time limit.
    fn step(&mut self, action: usize, phi: &mut [f64]) -> (Observation, bool) {
        let tau = self.torque(action.min(ACTIONS - 1));
        self.sim.step(tau);
        self.t += 1;
        let f = features(self.tip(), self.cfg.feature_scale);
        phi[..FEATURES].copy_from_slice(&f);
        (observe(&self.state()), self.t >= self.cfg.episode_steps)
    }
}

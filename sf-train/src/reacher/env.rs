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

    /// Joint torques (N·m) of a continuous action `a ∈ [−1, 1]²`, as Gymnasium's
    /// `Box(−1, 1, (2,))`, scaled by the torque scale. The 9 discrete actions are the points
    /// `action_signs(k)` of this box, with the same torques bit for bit.
    ///
    /// A component outside `[−1, 1]` or not finite is an error, never clamped: a policy that
    /// clips its own output does so before it calls this (and says so).
    pub fn torque_continuous(&self, a: [f64; 2]) -> Result<[f64; 2], ActionError> {
        for (i, &x) in a.iter().enumerate() {
            if !x.is_finite() || x.abs() > 1.0 {
                return Err(ActionError { component: i, value: x });
            }
        }
        Ok([a[0] * self.cfg.torque_scale, a[1] * self.cfg.torque_scale])
    }

    /// [`Env::step`] with a continuous action `a ∈ [−1, 1]²` ([`Reacher::torque_continuous`]).
    /// On an invalid action nothing moves and the error names the component.
    pub fn step_continuous(
        &mut self,
        a: [f64; 2],
        phi: &mut [f64],
    ) -> Result<(Observation, bool), ActionError> {
        let tau = self.torque_continuous(a)?;
        Ok(self.step_torque(tau, phi))
    }

    /// One control step under joint torques `tau`: the physics, then φ of the new tip.
    fn step_torque(&mut self, tau: [f64; 2], phi: &mut [f64]) -> (Observation, bool) {
        self.sim.step(tau);
        self.t += 1;
        let f = features(self.tip(), self.cfg.feature_scale);
        phi[..FEATURES].copy_from_slice(&f);
        (observe(&self.state()), self.t >= self.cfg.episode_steps)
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
        self.step_torque(tau, phi)
    }
}

/// A continuous action outside the box `[−1, 1]²`, or not finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionError {
    /// The offending component (0 = shoulder, 1 = elbow).
    pub component: usize,
    /// Its value.
    pub value: f64,
}

impl std::fmt::Display for ActionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let joint = if self.component == 0 { "shoulder" } else { "elbow" };
        if self.value.is_finite() {
            write!(f, "action[{}] ({joint}) = {} is outside [-1, 1]", self.component, self.value)
        } else {
            write!(f, "action[{}] ({joint}) = {} is not a finite number", self.component, self.value)
        }
    }
}

impl std::error::Error for ActionError {}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every discrete action is the box point `action_signs(k)`: the same episode bit for bit.
    #[test]
    fn discrete_actions_are_points_of_the_box() {
        let mut a = Reacher::new(ReacherConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        let mut b = Reacher::new(ReacherConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(a.reset(7), b.reset(7));
        let (mut pa, mut pb) = ([0.0; FEATURES], [0.0; FEATURES]);
        for t in 0..60 {
            let k = (t * 5 + t / 7) % ACTIONS;
            let (oa, da) = a.step(k, &mut pa);
            let (ob, db) = b.step_continuous(action_signs(k), &mut pb).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!((oa, da, pa), (ob, db, pb), "step {t}, action {k}");
        }
    }

    #[test]
    fn a_torque_between_the_signs_moves_the_arm_between_them() {
        // From rest, the shoulder's speed after one step grows with the commanded torque.
        let speed = |u: f64| {
            let mut r = Reacher::new(ReacherConfig::default()).unwrap_or_else(|e| panic!("{e}"));
            r.set_state([0.3, -0.4, 0.0, 0.0]);
            let mut phi = [0.0; FEATURES];
            r.step_continuous([u, 0.0], &mut phi).unwrap_or_else(|e| panic!("{e}"));
            r.state()[2]
        };
        let (zero, half, full) = (speed(0.0), speed(0.5), speed(1.0));
        assert!(zero.abs() < half && half < full, "{zero} {half} {full}");
        // Linear in the torque to first order from rest: half the torque, about half the speed.
        assert!((half / full - 0.5).abs() < 0.05, "{}", half / full);
    }

    #[test]
    fn out_of_box_and_non_finite_actions_are_refused_and_nothing_moves() {
        let mut r = Reacher::new(ReacherConfig::default()).unwrap_or_else(|e| panic!("{e}"));
        r.reset(3);
        let before = r.state();
        let mut phi = [0.0; FEATURES];
        for (a, want) in [
            ([1.5, 0.0], "action[0] (shoulder) = 1.5 is outside [-1, 1]"),
            ([0.0, -1.0000001], "action[1] (elbow) = -1.0000001 is outside [-1, 1]"),
            ([f64::NAN, 0.0], "action[0] (shoulder) = NaN is not a finite number"),
            ([0.0, f64::INFINITY], "action[1] (elbow) = inf is not a finite number"),
        ] {
            let e = r.step_continuous(a, &mut phi).err().unwrap_or_else(|| panic!("{a:?} accepted"));
            assert_eq!(e.to_string(), want);
        }
        assert_eq!((r.state(), r.t()), (before, 0));
        assert!(r.step_continuous([1.0, -1.0], &mut phi).is_ok(), "the box's corners are inside");
    }
}

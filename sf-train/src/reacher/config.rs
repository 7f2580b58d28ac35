//! The reacher's constants, each documented, close to Gymnasium's `Reacher-v5` where the
//! physics allows.

use serde::{Deserialize, Serialize};

/// The 12 target positions of the public reimplementation of Barreto et al. (2017): the first 4
/// are used to train, the other 8 to test. Targets at 0.22 lie just beyond the 0.21 reach.
pub const TARGETS: [[f64; 2]; 12] = [
    [0.14, 0.0],
    [-0.14, 0.0],
    [0.0, 0.14],
    [0.0, -0.14],
    [0.22, 0.0],
    [-0.22, 0.0],
    [0.0, 0.22],
    [0.0, -0.22],
    [0.1, 0.1],
    [0.1, -0.1],
    [-0.1, 0.1],
    [-0.1, -0.1],
];
/// Indices of the training targets in [`TARGETS`].
pub const TRAIN_TARGETS: [usize; 4] = [0, 1, 2, 3];
/// Indices of the test targets in [`TARGETS`].
pub const TEST_TARGETS: [usize; 8] = [4, 5, 6, 7, 8, 9, 10, 11];
/// Number of discrete actions: `{−1, 0, 1}²`.
pub const ACTIONS: usize = 9;
/// Number of features: one per target.
pub const FEATURES: usize = 12;
/// Length of the observation the networks see: `[cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2]`.
pub const OBS_DIM: usize = 6;

/// Physical and episode constants of the reacher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReacherConfig {
    /// Link lengths (m): shoulder→elbow 0.1 and elbow→tip 0.11, as Gymnasium (0.1, and 0.1 plus
    /// the 0.01 fingertip). Reach: 0.21.
    pub link_lengths: [f64; 2],
    /// Capsule radius (m), 0.01 as Gymnasium.
    pub link_radius: f64,
    /// Material density (kg/m³), 1000 as MuJoCo's default. Masses are those of the 3-D capsules
    /// `ρ(πr²L + 4/3·πr³)`; the arm moves in the plane, so the 2-D engine is given these masses
    /// and inertias directly instead of its per-area density.
    pub density: f64,
    /// Rotor inertia added at each joint (kg·m²), MuJoCo's `armature` (Gymnasium uses 1 with a
    /// gear of 200). It evens out the two joints: the links alone give ~1.1·10⁻³ kg·m² about the
    /// shoulder but ~1.6·10⁻⁴ about the elbow, which makes the elbow twitchy under sign torques.
    pub armature: f64,
    /// Viscous damping at each joint (N·m·s/rad): a joint torque `−c·θ̇`. With the torque scale
    /// it sets a terminal joint speed `τ/c` of 4 rad/s, reached with a time constant of
    /// 0.1–0.2 s, so the arm stops within a few control steps of releasing the torque.
    pub damping: f64,
    /// Torque (N·m) applied at a joint for action component ±1.
    pub torque_scale: f64,
    /// Physics step (s): 0.01 as Gymnasium's MuJoCo timestep, with the same first-order
    /// (semi-implicit Euler) integration, so the fidelity matches the reference simulator.
    pub physics_dt: f64,
    /// Physics steps per control step: the control period is `physics_dt · substeps` = 0.02 s,
    /// as Gymnasium's frame-skip 2. Doubling it halves the integration error (tested) at ~1.4×
    /// the cost per step.
    pub substeps: usize,
    /// Control steps per episode: 100, i.e. 2 s.
    pub episode_steps: usize,
    /// Feature scale c in `φ_k = 1 − c·δ_k` (the seed's optional scaling; 1 by default).
    pub feature_scale: f64,
    /// Initial joint angles are uniform in `[−a, a]` (rad); π covers every configuration.
    pub init_angle: f64,
    /// Initial joint speeds are uniform in `[−v, v]` (rad/s).
    pub init_speed: f64,
}

impl Default for ReacherConfig {
    fn default() -> Self {
        ReacherConfig {
            link_lengths: [0.1, 0.11],
            link_radius: 0.01,
            density: 1000.0,
            armature: 1e-3,
            damping: 0.01,
            torque_scale: 0.04,
            physics_dt: 0.01,
            substeps: 2,
            episode_steps: 100,
            feature_scale: 1.0,
            init_angle: std::f64::consts::PI,
            init_speed: 0.1,
        }
    }
}

/// Mass properties of one link: a capsule treated as a solid body of revolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkInertia {
    /// Mass (kg).
    pub mass: f64,
    /// Moment of inertia about the centre of mass, normal to the plane (kg·m²).
    pub inertia: f64,
    /// Distance from the proximal joint to the centre of mass (m): half the length.
    pub com: f64,
}

impl ReacherConfig {
    /// The mass properties of link `i` (0 = upper arm, 1 = forearm): mass of the 3-D capsule,
    /// and the inertia of a solid cylinder of the same mass, `m(3r² + L²)/12` (the hemispherical
    /// caps change it by under 2 %; both simulators use this same value).
    pub fn link(&self, i: usize) -> LinkInertia {
        let (l, r) = (self.link_lengths[i], self.link_radius);
        let pi = std::f64::consts::PI;
        let mass = self.density * (pi * r * r * l + 4.0 / 3.0 * pi * r * r * r);
        LinkInertia { mass, inertia: mass * (3.0 * r * r + l * l) / 12.0, com: l / 2.0 }
    }

    /// Control period (s).
    pub fn control_dt(&self) -> f64 {
        self.physics_dt * self.substeps as f64
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(format!("reacher.{name} must be positive and finite, got {x}"))
            }
        };
        pos("link_lengths[0]", self.link_lengths[0])?;
        pos("link_lengths[1]", self.link_lengths[1])?;
        pos("link_radius", self.link_radius)?;
        pos("density", self.density)?;
        pos("torque_scale", self.torque_scale)?;
        pos("physics_dt", self.physics_dt)?;
        pos("feature_scale", self.feature_scale)?;
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return Err(format!("reacher.damping must be ≥ 0, got {}", self.damping));
        }
        if !(self.armature.is_finite() && self.armature >= 0.0) {
            return Err(format!("reacher.armature must be ≥ 0, got {}", self.armature));
        }
        if self.substeps == 0 || self.episode_steps == 0 {
            return Err("reacher.substeps and reacher.episode_steps must be ≥ 1".into());
        }
        if !(self.init_angle.is_finite()
            && self.init_angle >= 0.0
            && self.init_speed.is_finite()
            && self.init_speed >= 0.0)
        {
            return Err("reacher.init_angle and reacher.init_speed must be ≥ 0".into());
        }
        Ok(())
    }
}

/// The torque signs of action `index = 3·(i1 + 1) + (i2 + 1)`, `i ∈ {−1, 0, 1}`: index 0 is
/// (−1, −1), 4 is (0, 0), 8 is (1, 1).
pub fn action_signs(index: usize) -> [f64; 2] {
    [(index / 3) as f64 - 1.0, (index % 3) as f64 - 1.0]
}

/// Wraps an angle to `(−π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let w = (a + pi).rem_euclid(2.0 * pi) - pi;
    if w == -pi {
        pi
    } else {
        w
    }
}

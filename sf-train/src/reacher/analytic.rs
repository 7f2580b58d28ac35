//! The two-link manipulator's equations of motion, integrated with RK4: the independent
//! reference the rapier2d simulation is checked against.
//!
//! With `θ = (θ1, θ2)` (shoulder from +x, elbow relative to link 1), masses `m_i`, COM distances
//! `c_i`, COM inertias `I_i`, link 1 length `l1`, and `h = m2·l1·c2`:
//!
//! ```text
//! M(θ) θ̈ + C(θ, θ̇) = τ − D θ̇
//! M11 = I1 + I2 + m1 c1² + m2 (l1² + c2² + 2 l1 c2 cos θ2) + a
//! M12 = M21 = I2 + m2 (c2² + l1 c2 cos θ2)
//! M22 = I2 + m2 c2² + a                       (a: joint armature, D = c·I: joint damping)
//! C1 = −h sin θ2 (2 θ̇1 θ̇2 + θ̇2²),   C2 = h sin θ2 θ̇1²
//! ```

use super::config::ReacherConfig;

/// `[θ1, θ2, θ̇1, θ̇2]`.
pub type State = [f64; 4];

/// The analytic arm.
#[derive(Debug, Clone)]
pub struct AnalyticArm {
    m: [f64; 2],
    inertia: [f64; 2],
    com: [f64; 2],
    l1: f64,
    armature: f64,
    damping: f64,
}

impl AnalyticArm {
    /// The arm with the masses, inertias and damping of `cfg`.
    pub fn new(cfg: &ReacherConfig) -> AnalyticArm {
        let (a, b) = (cfg.link(0), cfg.link(1));
        AnalyticArm {
            m: [a.mass, b.mass],
            inertia: [a.inertia, b.inertia],
            com: [a.com, b.com],
            l1: cfg.link_lengths[0],
            armature: cfg.armature,
            damping: cfg.damping,
        }
    }

    /// The joint-space inertia `(M11, M12, M22)` at elbow angle `t2`, armature included.
    pub fn mass_matrix(&self, t2: f64) -> (f64, f64, f64) {
        let (m1, m2) = (self.m[0], self.m[1]);
        let (c1, c2) = (self.com[0], self.com[1]);
        let (i1, i2) = (self.inertia[0], self.inertia[1]);
        let (l1, a) = (self.l1, self.armature);
        let cos2 = t2.cos();
        let m11 = i1 + i2 + m1 * c1 * c1 + m2 * (l1 * l1 + c2 * c2 + 2.0 * l1 * c2 * cos2) + a;
        let m12 = i2 + m2 * (c2 * c2 + l1 * c2 * cos2);
        let m22 = i2 + m2 * c2 * c2 + a;
        (m11, m12, m22)
    }

    /// `(θ̇, θ̈)` under joint torques `tau`.
    pub fn derivative(&self, x: &State, tau: [f64; 2]) -> State {
        let [_, t2, w1, w2] = *x;
        let (m11, m12, m22) = self.mass_matrix(t2);
        let h = self.m[1] * self.l1 * self.com[1] * t2.sin();
        let rhs1 = tau[0] - self.damping * w1 + h * (2.0 * w1 * w2 + w2 * w2);
        let rhs2 = tau[1] - self.damping * w2 - h * w1 * w1;
        let det = m11 * m22 - m12 * m12;
        let a1 = (m22 * rhs1 - m12 * rhs2) / det;
        let a2 = (m11 * rhs2 - m12 * rhs1) / det;
        [w1, w2, a1, a2]
    }

    /// One classical RK4 step of length `dt` with constant torques.
    pub fn rk4(&self, x: &State, tau: [f64; 2], dt: f64) -> State {
        let add = |a: &State, k: &State, s: f64| {
            [a[0] + s * k[0], a[1] + s * k[1], a[2] + s * k[2], a[3] + s * k[3]]
        };
        let k1 = self.derivative(x, tau);
        let k2 = self.derivative(&add(x, &k1, dt / 2.0), tau);
        let k3 = self.derivative(&add(x, &k2, dt / 2.0), tau);
        let k4 = self.derivative(&add(x, &k3, dt), tau);
        let mut out = *x;
        for i in 0..4 {
            out[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
        out
    }

    /// Integrates for `duration` with `n` RK4 steps.
    pub fn integrate(&self, x: &State, tau: [f64; 2], duration: f64, n: usize) -> State {
        let dt = duration / n as f64;
        (0..n).fold(*x, |s, _| self.rk4(&s, tau, dt))
    }

    /// Kinetic energy `½ θ̇ᵀ M(θ) θ̇` (links and rotors).
    pub fn kinetic_energy(&self, x: &State) -> f64 {
        let [_, t2, w1, w2] = *x;
        let (m11, m12, m22) = self.mass_matrix(t2);
        0.5 * (m11 * w1 * w1 + 2.0 * m12 * w1 * w2 + m22 * w2 * w2)
    }
}

/// The tip position of joint angles `(θ1, θ2)` for link lengths `l`.
pub fn tip(l: [f64; 2], t1: f64, t2: f64) -> [f64; 2] {
    [l[0] * t1.cos() + l[1] * (t1 + t2).cos(), l[0] * t1.sin() + l[1] * (t1 + t2).sin()]
}

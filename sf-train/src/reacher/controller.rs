//! A scripted reaching controller: inverse kinematics, then a per-joint bang-bang velocity
//! servo. Evidence that the constants let a simple policy reach every target in reach well
//! inside an episode, and a scripted policy for renders.

use super::config::{wrap_angle, ReacherConfig};

/// Drives the tip to a target with sign torques.
pub struct ReachController {
    goal: [[f64; 2]; 2],
    gain: f64,
    max_speed: f64,
    deadband: f64,
}

/// The two inverse-kinematics solutions `(θ1, θ2)` for a tip at `p`; out-of-reach points are
/// pulled onto the workspace boundary along their direction.
pub fn inverse_kinematics(l: [f64; 2], p: [f64; 2]) -> [[f64; 2]; 2] {
    let d = (p[0] * p[0] + p[1] * p[1]).sqrt().clamp((l[0] - l[1]).abs() + 1e-12, l[0] + l[1] - 1e-12);
    let c2 = ((d * d - l[0] * l[0] - l[1] * l[1]) / (2.0 * l[0] * l[1])).clamp(-1.0, 1.0);
    let heading = p[1].atan2(p[0]);
    let solve = |t2: f64| [wrap_angle(heading - (l[1] * t2.sin()).atan2(l[0] + l[1] * t2.cos())), t2];
    [solve(c2.acos()), solve(-c2.acos())]
}

impl ReachController {
    /// A controller for `target`, choosing the elbow configuration nearest the state `x`.
    pub fn new(cfg: &ReacherConfig, target: [f64; 2]) -> ReachController {
        let goal = inverse_kinematics(cfg.link_lengths, target);
        let v_term = cfg.torque_scale / cfg.damping.max(1e-12);
        ReachController { goal, gain: 5.0, max_speed: 0.75 * v_term, deadband: 0.1 * v_term }
    }

    /// The action index `3·(i1+1) + (i2+1)` for raw state `x = [θ1, θ2, θ̇1, θ̇2]`.
    pub fn act(&self, x: &[f64; 4]) -> usize {
        let dist = |g: &[f64; 2]| wrap_angle(g[0] - x[0]).abs() + wrap_angle(g[1] - x[1]).abs();
        let goal = if dist(&self.goal[0]) <= dist(&self.goal[1]) { self.goal[0] } else { self.goal[1] };
        let sign = |j: usize| {
            let v_want = (self.gain * wrap_angle(goal[j] - x[j])).clamp(-self.max_speed, self.max_speed);
            let dv = v_want - x[2 + j];
            if dv > self.deadband {
                1
            } else if dv < -self.deadband {
                -1
            } else {
                0
            }
        };
        (3 * (sign(0) + 1) + (sign(1) + 1)) as usize
    }
}

//! The arm in rapier2d (f64): a fixed base and two dynamic links joined by revolute
//! **multibody** joints.
//!
//! Why multibody (reduced-coordinate) joints rather than impulse joints: the joint angles are
//! the generalized coordinates, so the constraints hold exactly (no drift), the angles and rates
//! are read directly, and rapier applies the viscous joint damping implicitly in joint space.
//! Impulse joints measured ~5× the angle error at the same step and drift apart slowly.
//!
//! The links carry no colliders (nothing touches anything; gravity is 0): their mass properties
//! are set directly to the capsule values of [`ReacherConfig::link`], the same numbers the
//! analytic model uses. Each control step is one `PhysicsPipeline::step` of the control period
//! with `substeps` internal substeps (rapier's symplectic Euler). Torques are applied as body
//! torques that project onto the joints exactly: link 1 gets `τ1 − τ2`, link 2 gets `τ2`.

use rapier2d_f64::prelude::*;

use super::config::ReacherConfig;

/// The simulated arm.
pub struct ArmSim {
    params: IntegrationParameters,
    pipeline: PhysicsPipeline,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    links: [RigidBodyHandle; 2],
    l2: f64,
}

impl ArmSim {
    /// An arm at joint angles `q` and joint rates `qd`.
    pub fn new(cfg: &ReacherConfig, q: [f64; 2], qd: [f64; 2]) -> ArmSim {
        let mut bodies = RigidBodySet::new();
        let base = bodies.insert(RigidBodyBuilder::fixed());
        let [l1, l2] = cfg.link_lengths;
        // Body frames sit at each link's proximal joint with x along the link.
        let link = |i: usize, at: Vector, angle: f64| {
            let p = cfg.link(i);
            RigidBodyBuilder::dynamic()
                .translation(at)
                .rotation(angle)
                .can_sleep(false)
                .linear_damping(0.0)
                .angular_damping(0.0)
                .additional_mass_properties(MassProperties::new(Vector::new(p.com, 0.0), p.mass, p.inertia))
        };
        let elbow_at = Vector::new(l1 * q[0].cos(), l1 * q[0].sin());
        let link1 = bodies.insert(link(0, Vector::ZERO, q[0]));
        let link2 = bodies.insert(link(1, elbow_at, q[0] + q[1]));
        let shoulder = RevoluteJointBuilder::new().local_anchor1(Vector::ZERO).local_anchor2(Vector::ZERO);
        let elbow =
            RevoluteJointBuilder::new().local_anchor1(Vector::new(l1, 0.0)).local_anchor2(Vector::ZERO);
        let mut multibody_joints = MultibodyJointSet::new();
        let root = multibody_joints.insert(base, link1, shoulder, true);
        multibody_joints.insert(link1, link2, elbow, true);
        if let Some((mb, _)) = root.and_then(|h| multibody_joints.get_mut(h)) {
            // Fixes the root (the base), leaving exactly the two joint dofs.
            mb.forward_kinematics(&bodies, true);
            mb.apply_displacements(&q);
            mb.generalized_velocity_mut().copy_from_slice(&qd);
            // rapier defaults every revolute dof to a damping of 0.1; use the configured one.
            mb.damping_mut().fill(cfg.damping);
            mb.armature_mut().fill(cfg.armature);
            mb.forward_kinematics(&bodies, true);
            mb.update_rigid_bodies(&mut bodies, true);
        }
        let params = IntegrationParameters {
            dt: cfg.control_dt(),
            // rapier's substeps: each is dt / num_solver_iterations.
            num_solver_iterations: cfg.substeps,
            // No contacts and no constraint drift in reduced coordinates: skip those passes.
            num_internal_stabilization_iterations: 0,
            max_ccd_substeps: 0,
            ..IntegrationParameters::default()
        };
        ArmSim {
            params,
            pipeline: PhysicsPipeline::new(),
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints,
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            links: [link1, link2],
            l2,
        }
    }

    /// Advances one control period with constant joint torques `tau` (N·m).
    pub fn step(&mut self, tau: [f64; 2]) {
        let body_torques = [tau[0] - tau[1], tau[1]];
        for (h, t) in self.links.iter().zip(body_torques) {
            let b = &mut self.bodies[*h];
            // User torques persist across steps in rapier; replace, don't accumulate.
            b.reset_torques(true);
            b.add_torque(t, true);
        }
        self.pipeline.step(
            Vector::ZERO,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
    }

    /// `[θ1, θ2, θ̇1, θ̇2]`, with the angles as rapier accumulates them (not wrapped).
    pub fn joint_state(&self) -> [f64; 4] {
        let mut out = [0.0; 4];
        for (i, h) in self.links.iter().enumerate() {
            if let Some(id) = self.multibody_joints.rigid_body_link(*h) {
                if let Some(mb) = self.multibody_joints.get_multibody(id.multibody) {
                    if let Some(link) = mb.link(id.id) {
                        out[i] = link.joint().coords()[DIM];
                        out[2 + i] = mb.joint_velocity(link)[0];
                    }
                }
            }
        }
        out
    }

    /// The end effector: the far end of link 2, from its body pose.
    pub fn tip(&self) -> [f64; 2] {
        let p = self.bodies[self.links[1]].position().transform_point(Vector::new(self.l2, 0.0));
        [p.x, p.y]
    }
}

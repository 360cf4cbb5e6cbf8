//! Forward kinematics, the `tcp` Jacobian and damped-least-squares inverse kinematics of the Panda.

use super::{Error, Result};
use crate::scene::{self, names};
use crate::sim::{Data, Model, SiteId};
use nalgebra::{
    Isometry3, Matrix6, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3, Vector6,
};
use std::sync::Arc;

/// Joint vector of the arm (joint1..joint7, rad).
pub type ArmQ = SVector<f64, 7>;
/// The 6 x 7 Jacobian of the `tcp` site: linear rows on top, angular rows below.
pub type ArmJacobian = SMatrix<f64, 6, 7>;

/// Settings of the damped-least-squares solver.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IkConfig {
    /// Damping λ of `dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e` (m or rad): larger is steadier
    /// near singularities, smaller converges faster.
    pub damping: f64,
    /// Iterations of a full solve before giving up.
    pub max_iterations: usize,
    /// Convergence threshold on the position error (m).
    pub position_tolerance: f64,
    /// Convergence threshold on the orientation error (rad).
    pub orientation_tolerance: f64,
    /// Largest joint change of one iteration (rad), for robust steps.
    pub max_step: f64,
    /// Gain of the null-space pull toward the rest posture (per iteration).
    pub nullspace_gain: f64,
    /// Distance kept from every joint limit (rad).
    pub limit_margin: f64,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            damping: 0.03,
            max_iterations: 300,
            position_tolerance: 1e-4,
            orientation_tolerance: 1e-3,
            max_step: 0.2,
            nullspace_gain: 0.05,
            limit_margin: 0.01,
        }
    }
}

impl IkConfig {
    /// Rejects non-positive or non-finite settings.
    pub fn validate(&self) -> Result<(), Error> {
        let positive = [
            ("ik.damping", self.damping),
            ("ik.position_tolerance", self.position_tolerance),
            ("ik.orientation_tolerance", self.orientation_tolerance),
            ("ik.max_step", self.max_step),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::BadConfig {
                    field: name,
                    value: v,
                    need: "a finite number > 0",
                });
            }
        }
        for (name, v) in [
            ("ik.nullspace_gain", self.nullspace_gain),
            ("ik.limit_margin", self.limit_margin),
        ] {
            if !(v.is_finite() && (0.0..0.5).contains(&v)) {
                return Err(Error::BadConfig {
                    field: name,
                    value: v,
                    need: "a number in 0..0.5",
                });
            }
        }
        if self.max_iterations == 0 {
            return Err(Error::BadConfig {
                field: "ik.max_iterations",
                value: 0.0,
                need: "at least 1",
            });
        }
        Ok(())
    }
}

/// The pose error from `current` to `target`: position difference and the
/// rotation vector of `R_target R_currentᵀ`, both in world coordinates (the
/// frame of MuJoCo's Jacobians).
pub fn pose_error(current: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Position and orientation error (m, rad) between two poses.
pub fn pose_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let e = pose_error(a, b);
    (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm())
}

/// A hand pose pointing straight down (tcp z = world -z) at `pos`, with the
/// finger travel (tcp y) along `(sin yaw, -cos yaw, 0)`: yaw = 0 closes the
/// fingers along world y, as in the rest pose.
pub fn top_down(pos: Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    let x = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let z = Vector3::new(0.0, 0.0, -1.0);
    let y = z.cross(&x);
    let rot = Rotation3::from_basis_unchecked(&[x, y, z]);
    Isometry3::from_parts(
        Translation3::from(pos),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The yaw of a top-down hand pose: the angle of the tcp x axis in the
/// world's x-y plane (inverse of [`top_down`]'s `yaw`).
pub fn hand_yaw(pose: &Isometry3<f64>) -> f64 {
    let x = pose.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// The two-finger gripper is symmetric under a half turn: of `yaw + k π`,
/// the one closest to `reference` (e.g. the current hand yaw), so the wrist
/// never turns more than a quarter turn to line up with a block.
pub fn nearest_grasp_yaw(yaw: f64, reference: f64) -> f64 {
    let pi = std::f64::consts::PI;
    yaw + ((reference - yaw) / pi).round() * pi
}

/// The pose of a site from a [`Data`] (position and orientation matrix).
pub fn site_pose(data: &Data, site: SiteId) -> Isometry3<f64> {
    let rot = Rotation3::from_matrix_unchecked(data.site_mat(site));
    Isometry3::from_parts(
        Translation3::from(data.site_pos(site)),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The arm alone (no table, no blocks) as a kinematic model of the `tcp`:
/// cheap forward kinematics and Jacobians for the controller, identical to
/// the workcell's arm (same file, same base pose).
pub struct Kinematics {
    data: Data,
    tcp: SiteId,
    qpos_adr: [usize; 7],
    dof_adr: [usize; 7],
    limits: [(f64, f64); 7],
    rest: ArmQ,
}

impl Kinematics {
    /// Loads the arm-only model ([`scene::ARM_XML`]).
    pub fn new() -> Result<Self> {
        let model = Arc::new(Model::from_xml_string(scene::ARM_XML)?);
        let tcp = model.site(names::TCP_SITE)?;
        let mut qpos_adr = [0; 7];
        let mut dof_adr = [0; 7];
        let mut limits = [(0.0, 0.0); 7];
        for (k, name) in names::ARM_JOINTS.iter().enumerate() {
            let j = model.joint(name)?;
            qpos_adr[k] = model.joint_qpos_adr(j);
            dof_adr[k] = model.joint_dof_adr(j);
            limits[k] = model
                .joint_range(j)
                .ok_or(Error::UnlimitedJoint { joint: name })?;
        }
        let data = Data::new(&model)?;
        Ok(Self {
            data,
            tcp,
            qpos_adr,
            dof_adr,
            limits,
            rest: ArmQ::from(scene::HOME_ARM_QPOS),
        })
    }

    /// Joint limits of joint1..joint7 (rad).
    pub fn limits(&self) -> &[(f64, f64); 7] {
        &self.limits
    }

    /// The posture the null-space term pulls toward (default: the rest pose).
    pub fn set_rest(&mut self, rest: ArmQ) {
        self.rest = rest;
    }

    fn set_q(&mut self, q: &ArmQ) -> Result<()> {
        let adr = self.qpos_adr;
        let qpos = self.data.qpos_mut();
        for k in 0..7 {
            qpos[adr[k]] = q[k];
        }
        self.data.forward()?;
        Ok(())
    }

    /// Forward kinematics: the `tcp` pose at joint angles `q`.
    pub fn fk(&mut self, q: &ArmQ) -> Result<Isometry3<f64>> {
        self.set_q(q)?;
        Ok(site_pose(&self.data, self.tcp))
    }

    /// The `tcp` pose and its 6 x 7 Jacobian at `q`.
    pub fn fk_jacobian(&mut self, q: &ArmQ) -> Result<(Isometry3<f64>, ArmJacobian)> {
        self.set_q(q)?;
        let pose = site_pose(&self.data, self.tcp);
        let (jp, jr) = self.data.jac_site(self.tcp)?;
        let mut j = ArmJacobian::zeros();
        for (col, &d) in self.dof_adr.iter().enumerate() {
            for r in 0..3 {
                j[(r, col)] = jp[(r, d)];
                j[(r + 3, col)] = jr[(r, d)];
            }
        }
        Ok((pose, j))
    }

    /// Clamps `q` inside the joint limits less `margin`.
    pub fn clamp(&self, q: &mut ArmQ, margin: f64) {
        for k in 0..7 {
            let (lo, hi) = self.limits[k];
            q[k] = q[k].clamp(lo + margin, hi - margin);
        }
    }

    /// One damped-least-squares iteration from `q` toward `target`:
    /// `dq = J⁺ e + (I - J⁺ J) k (q_rest - q)` with `J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹`,
    /// the step capped at `max_step` and the result clamped to the joint
    /// limits. The damped `J⁺` leaks a little of the null-space pull into
    /// the task, so the pull `k` fades to zero in the last centimetre.
    /// Returns the new joint vector and the error before the step.
    pub fn dls_step(
        &mut self,
        q: &ArmQ,
        target: &Isometry3<f64>,
        cfg: &IkConfig,
    ) -> Result<(ArmQ, Vector6<f64>)> {
        let (pose, j) = self.fk_jacobian(q)?;
        let e = pose_error(&pose, target);
        let fade =
            ((e.fixed_rows::<3>(0).norm() + 0.1 * e.fixed_rows::<3>(3).norm()) / 0.01).min(1.0);
        let jjt = j * j.transpose() + Matrix6::identity() * (cfg.damping * cfg.damping);
        let chol = jjt.cholesky().ok_or(Error::Singular)?;
        let j_pinv = j.transpose() * chol.inverse();
        let null = SMatrix::<f64, 7, 7>::identity() - j_pinv * j;
        let mut dq = j_pinv * e + null * ((self.rest - q) * (cfg.nullspace_gain * fade));
        let largest = dq.amax();
        if largest > cfg.max_step {
            dq *= cfg.max_step / largest;
        }
        let mut next = q + dq;
        self.clamp(&mut next, cfg.limit_margin);
        Ok((next, e))
    }

    /// Solves for joint angles that put the `tcp` at `target`, starting from
    /// `seed`. Fails with [`Error::Unreachable`] if the error does not drop
    /// below the tolerances within the iteration budget.
    pub fn solve(&mut self, target: &Isometry3<f64>, seed: &ArmQ, cfg: &IkConfig) -> Result<ArmQ> {
        let mut q = *seed;
        self.clamp(&mut q, cfg.limit_margin);
        let mut best = (f64::INFINITY, f64::INFINITY);
        for _ in 0..cfg.max_iterations {
            let (next, e) = self.dls_step(&q, target, cfg)?;
            let (ep, er) = (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
            if ep < cfg.position_tolerance && er < cfg.orientation_tolerance {
                return Ok(q);
            }
            if ep + er < best.0 + best.1 {
                best = (ep, er);
            }
            q = next;
        }
        let p = target.translation.vector;
        Err(Error::Unreachable {
            target: [p.x, p.y, p.z],
            position_error: best.0,
            orientation_error: best.1,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_and_ready_poses_match_franka_forward_kinematics() {
        let mut k = Kinematics::new().expect("arm model loads");
        // Franka's published flange positions: q = 0 -> (0.088, 0, 0.926),
        // ready pose -> (0.307, 0, 0.590); the tcp is 0.1034 m further along -z.
        let cases = [
            (
                [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                [0.088, 0.0, 0.926 - scene::FLANGE_TO_TCP],
            ),
            (
                [
                    0.0,
                    -std::f64::consts::FRAC_PI_4,
                    0.0,
                    -3.0 * std::f64::consts::FRAC_PI_4,
                    0.0,
                    std::f64::consts::FRAC_PI_2,
                    std::f64::consts::FRAC_PI_4,
                ],
                [0.30702, 0.0, 0.59027 - scene::FLANGE_TO_TCP],
            ),
        ];
        for (q, want) in cases {
            let pose = k.fk(&ArmQ::from(q)).expect("fk");
            let got = pose.translation.vector;
            assert!(
                (got - Vector3::from(want)).norm() < 1e-3,
                "q {q:?}: tcp {got:?}, want {want:?}"
            );
            let z = pose.rotation * Vector3::z();
            assert!(
                (z + Vector3::z()).norm() < 1e-3,
                "tcp z axis {z:?} should point down"
            );
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let mut k = Kinematics::new().expect("arm model loads");
        let q = ArmQ::from(scene::HOME_ARM_QPOS);
        let (p0, j) = k.fk_jacobian(&q).expect("jacobian");
        let h = 1e-6;
        for c in 0..7 {
            let mut qh = q;
            qh[c] += h;
            let p1 = k.fk(&qh).expect("fk");
            let fd = pose_error(&p0, &p1) / h;
            let diff = (fd - j.column(c)).amax();
            assert!(
                diff < 1e-4,
                "column {c}: finite difference {fd:?} vs {:?}",
                j.column(c)
            );
        }
    }

    #[test]
    fn solver_reaches_top_down_poses_and_respects_limits() {
        let mut k = Kinematics::new().expect("arm model loads");
        let cfg = IkConfig::default();
        let seed = ArmQ::from(scene::HOME_ARM_QPOS);
        for (x, y, z, yaw) in [
            (0.5, 0.0, 0.025, 0.0),
            (0.3, 0.3, 0.05, 0.7),
            (0.7, -0.3, 0.1, -0.5),
            (0.4, 0.2, 0.3, 1.5),
        ] {
            let target = top_down(Vector3::new(x, y, z), yaw);
            let q = k
                .solve(&target, &seed, &cfg)
                .unwrap_or_else(|e| panic!("({x}, {y}, {z}): {e}"));
            let (ep, er) = pose_distance(&k.fk(&q).expect("fk"), &target);
            assert!(
                ep < 2e-4 && er < 2e-3,
                "({x}, {y}, {z}): error {ep} m, {er} rad"
            );
            for (i, (lo, hi)) in k.limits().iter().enumerate() {
                assert!(
                    *lo < q[i] && q[i] < *hi,
                    "joint{} = {} outside {lo}..{hi}",
                    i + 1,
                    q[i]
                );
            }
        }
    }

    #[test]
    fn grasp_yaw_is_the_half_turn_closest_to_the_reference() {
        let pi = std::f64::consts::PI;
        assert!((nearest_grasp_yaw(0.1, 3.0) - (0.1 + pi)).abs() < 1e-12);
        assert!((nearest_grasp_yaw(3.0, 0.0) - (3.0 - pi)).abs() < 1e-12);
        assert!((nearest_grasp_yaw(-1.3, 0.2) - (-1.3)).abs() < 1e-12);
        assert!((nearest_grasp_yaw(-1.4, 0.2) - (-1.4 + pi)).abs() < 1e-12);
        for yaw in [-2.0, -0.3, 0.0, 1.0, 2.5] {
            let got = hand_yaw(&top_down(Vector3::new(0.5, 0.0, 0.1), yaw));
            assert!((got - yaw).abs() < 1e-12, "yaw {yaw} -> {got}");
        }
    }

    #[test]
    fn far_targets_are_unreachable() {
        let mut k = Kinematics::new().expect("arm model loads");
        let target = top_down(Vector3::new(1.4, 0.0, 0.1), 0.0);
        let e = k
            .solve(
                &target,
                &ArmQ::from(scene::HOME_ARM_QPOS),
                &IkConfig::default(),
            )
            .unwrap_err();
        assert!(matches!(e, Error::Unreachable { .. }), "{e}");
    }
}

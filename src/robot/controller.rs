//! The Panda controller: servo targets with gravity feed-forward, Cartesian and joint moves, gripper and grasp detection.

use super::kinematics::{pose_distance, site_pose, ArmQ, IkConfig, Kinematics};
use super::{Error, Result};
use crate::scene::{self, names};
use crate::sim::{Data, GeomId, ObjKind, SiteId};
use nalgebra::{Isometry3, Translation3};

/// Called after every control tick of a motion, with the simulation state.
pub trait Observer {
    /// Sees the state after one tick; an error aborts the motion.
    fn on_tick(&mut self, data: &Data) -> Result<()>;
}

/// An observer that does nothing.
#[derive(Clone, Copy, Debug, Default)]
pub struct NoObserver;

impl Observer for NoObserver {
    fn on_tick(&mut self, _data: &Data) -> Result<()> {
        Ok(())
    }
}

impl<F: FnMut(&Data) -> Result<()>> Observer for F {
    fn on_tick(&mut self, data: &Data) -> Result<()> {
        self(data)
    }
}

/// Speeds, tolerances and timing of the controller.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControlConfig {
    /// Time between two servo target updates (s); a multiple of the 2 ms physics step.
    pub control_period: f64,
    /// Largest speed of the `tcp` along a straight-line move (m/s).
    pub max_linear_speed: f64,
    /// Largest angular speed of the hand during a Cartesian move (rad/s).
    pub max_angular_speed: f64,
    /// Largest joint speed of a joint-space move (rad/s).
    pub max_joint_speed: f64,
    /// Speed at which the commanded pad distance changes (m/s).
    pub gripper_speed: f64,
    /// A Cartesian move has arrived when the measured `tcp` is this close (m).
    pub position_tolerance: f64,
    /// ... and its orientation this close (rad).
    pub orientation_tolerance: f64,
    /// A joint move has arrived when every joint is this close (rad).
    pub joint_tolerance: f64,
    /// Longest wait for the arm to settle after the commanded path ends (s).
    pub settle_timeout: f64,
    /// Longest wait for the fingers after the gripper command ends (s).
    pub gripper_timeout: f64,
    /// Damped-least-squares iterations per control tick along a path.
    pub tracking_iterations: usize,
    /// Add the gravity and Coriolis torques (`qfrc_bias / kp`) to the servo targets.
    pub gravity_compensation: bool,
    /// The inverse-kinematics solver.
    pub ik: IkConfig,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            control_period: 0.01,
            max_linear_speed: 0.25,
            max_angular_speed: 1.5,
            max_joint_speed: 1.0,
            gripper_speed: 0.15,
            position_tolerance: 0.002,
            orientation_tolerance: 0.02,
            joint_tolerance: 0.01,
            settle_timeout: 1.5,
            gripper_timeout: 1.5,
            tracking_iterations: 1,
            gravity_compensation: true,
            ik: IkConfig::default(),
        }
    }
}

impl ControlConfig {
    /// The agent's primitive: the demonstrator's pace ([`ControlConfig::default`]) doubled
    /// for every motion of the arm, inside the Panda's limits (2 rad/s per joint against
    /// its 2.175 rad/s, 0.5 m/s of the hand against 1.7 m/s, 2.5 rad/s of rotation, its
    /// limit); tolerances, gripper and the physics stay as they are, so a primitive ends
    /// where the default one does, sooner. Demonstrations keep the default pace: it is the
    /// resting frames before and after each primitive that the agent and the labeling
    /// function see, not the motion.
    pub fn agent() -> Self {
        let d = Self::default();
        Self {
            max_linear_speed: 2.0 * d.max_linear_speed,
            max_angular_speed: 2.5,
            max_joint_speed: 2.0 * d.max_joint_speed,
            ..d
        }
    }

    /// Rejects settings that cannot run (non-positive speeds, a period shorter than a step ...).
    pub fn validate(&self) -> Result<(), Error> {
        for (field, v) in [
            ("control_period", self.control_period),
            ("max_linear_speed", self.max_linear_speed),
            ("max_angular_speed", self.max_angular_speed),
            ("max_joint_speed", self.max_joint_speed),
            ("gripper_speed", self.gripper_speed),
            ("position_tolerance", self.position_tolerance),
            ("orientation_tolerance", self.orientation_tolerance),
            ("joint_tolerance", self.joint_tolerance),
            ("settle_timeout", self.settle_timeout),
            ("gripper_timeout", self.gripper_timeout),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::BadConfig {
                    field,
                    value: v,
                    need: "a finite number > 0",
                });
            }
        }
        if self.control_period < scene::TIMESTEP {
            return Err(Error::BadConfig {
                field: "control_period",
                value: self.control_period,
                need: "at least the 0.002 s physics step",
            });
        }
        if self.tracking_iterations == 0 {
            return Err(Error::BadConfig {
                field: "tracking_iterations",
                value: 0.0,
                need: "at least 1",
            });
        }
        self.ik.validate()
    }
}

/// How a motion ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoveReport {
    /// Simulated time the motion took, path and settling (s).
    pub duration: f64,
    /// Final distance of the measured `tcp` from the target (m; 0 for joint moves).
    pub position_error: f64,
    /// Final orientation error (rad; for joint moves, the largest joint error).
    pub orientation_error: f64,
}

/// What the fingers hold after closing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Grasp {
    /// Both pads touch block `block` (index of `block{i}`); `width` is the pad distance (m).
    Holding { block: usize, width: f64 },
    /// The pads touch no common block.
    Empty { width: f64 },
}

/// The workcell's Panda under position control.
pub struct Panda {
    kin: Kinematics,
    cfg: ControlConfig,
    substeps: usize,
    arm_qpos_adr: [usize; 7],
    arm_dof_adr: [usize; 7],
    arm_ctrl: [usize; 7],
    gripper_ctrl: usize,
    finger_qpos_adr: [usize; 2],
    finger_dof_adr: [usize; 2],
    tcp: SiteId,
    pads: [GeomId; 2],
    /// `block{i}_geom` for i = 0, 1, ... as long as the names exist.
    blocks: Vec<GeomId>,
    q_des: ArmQ,
    gripper_cmd: f64,
    /// The speeds the controller was built with; [`Panda::set_speed_factor`] scales them.
    nominal: ControlConfig,
    /// A planned pause: before the motion with this index (counted from
    /// [`Panda::plan_pause`]), hold still for this many seconds.
    pause: Option<(usize, f64)>,
    /// Motions (`move_to`, `move_joints`) started since the last [`Panda::plan_pause`].
    motions: usize,
}

/// Slowest and fastest motion-speed factors [`Panda::set_speed_factor`] accepts. At 2 the
/// fastest joint move peaks at 2 rad/s, below the Panda's 2.175 rad/s joint limit, and a
/// Cartesian move at 0.5 m/s, below its 1.7 m/s; below 0.25 a primitive is a crawl.
pub const SPEED_FACTOR_RANGE: (f64, f64) = (0.25, 2.0);

impl Panda {
    /// Binds a controller to the arm of a workcell scene (from
    /// [`scene::workcell_xml`]) and takes the current joint angles and
    /// gripper control of `data` as its targets.
    pub fn new(data: &Data, cfg: ControlConfig) -> Result<Self> {
        cfg.validate()?;
        let model = data.model().clone();
        let mut arm_qpos_adr = [0; 7];
        let mut arm_dof_adr = [0; 7];
        let mut arm_ctrl = [0; 7];
        for k in 0..7 {
            let j = model.joint(names::ARM_JOINTS[k])?;
            arm_qpos_adr[k] = model.joint_qpos_adr(j);
            arm_dof_adr[k] = model.joint_dof_adr(j);
            arm_ctrl[k] = model.actuator(names::ARM_ACTUATORS[k])?.index();
        }
        let mut finger_qpos_adr = [0; 2];
        let mut finger_dof_adr = [0; 2];
        for k in 0..2 {
            let j = model.joint(names::FINGER_JOINTS[k])?;
            finger_qpos_adr[k] = model.joint_qpos_adr(j);
            finger_dof_adr[k] = model.joint_dof_adr(j);
        }
        let geom_names = model.names(ObjKind::Geom);
        let mut blocks = Vec::new();
        while geom_names.contains(&names::block_geom(blocks.len())) {
            blocks.push(model.geom(&names::block_geom(blocks.len()))?);
        }
        let substeps = (cfg.control_period / model.timestep()).round().max(1.0) as usize;
        let mut panda = Self {
            kin: Kinematics::new()?,
            substeps,
            arm_qpos_adr,
            arm_dof_adr,
            arm_ctrl,
            gripper_ctrl: model.actuator(names::GRIPPER_ACTUATOR)?.index(),
            finger_qpos_adr,
            finger_dof_adr,
            tcp: model.site(names::TCP_SITE)?,
            pads: [
                model.geom(names::FINGER_PADS[0])?,
                model.geom(names::FINGER_PADS[1])?,
            ],
            blocks,
            q_des: ArmQ::zeros(),
            gripper_cmd: 0.0,
            nominal: cfg.clone(),
            cfg,
            pause: None,
            motions: 0,
        };
        panda.sync(data);
        let twin = panda.kin.fk(&panda.q_des)?;
        let offset = (twin.translation.vector - data.site_pos(panda.tcp)).norm();
        if offset.is_nan() || offset >= 1e-6 {
            return Err(Error::KinematicsMismatch { offset });
        }
        Ok(panda)
    }

    /// Takes the measured joint angles and the current gripper control as the
    /// targets (call after resetting `data`).
    pub fn sync(&mut self, data: &Data) {
        self.q_des = self.arm_q(data);
        self.gripper_cmd = data.ctrl()[self.gripper_ctrl];
    }

    /// The settings in use.
    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    /// Scales the arm's motion speeds (`max_linear_speed`, `max_angular_speed`,
    /// `max_joint_speed`) of the configuration the controller was built with by `factor`,
    /// as a person moves faster or slower from one motion to the next. Every move keeps its
    /// smooth-step profile, so a faster move is a shorter one of the same shape; the
    /// gripper (a mechanism, not the demonstrator) keeps its speed. `factor` must lie in
    /// [`SPEED_FACTOR_RANGE`].
    pub fn set_speed_factor(&mut self, factor: f64) -> Result<(), Error> {
        let (lo, hi) = SPEED_FACTOR_RANGE;
        if !(factor.is_finite() && (lo..=hi).contains(&factor)) {
            return Err(Error::BadConfig {
                field: "speed factor",
                value: factor,
                need: "a factor in 0.25..=2 (the Panda's joint speed limit)",
            });
        }
        self.cfg.max_linear_speed = self.nominal.max_linear_speed * factor;
        self.cfg.max_angular_speed = self.nominal.max_angular_speed * factor;
        self.cfg.max_joint_speed = self.nominal.max_joint_speed * factor;
        Ok(())
    }

    /// Plans a pause of `seconds` (held still at the commanded pose) before the motion
    /// with index `before_motion` among the motions (`move_to`, `move_joints`) started from
    /// now on: a hesitation between two motions of a primitive. Replaces any planned pause;
    /// [`Panda::clear_pause`] cancels it.
    pub fn plan_pause(&mut self, before_motion: usize, seconds: f64) {
        self.pause = Some((before_motion, seconds.max(0.0)));
        self.motions = 0;
    }

    /// Cancels a planned pause that has not happened.
    pub fn clear_pause(&mut self) {
        self.pause = None;
    }

    /// Called at the start of every motion: holds still first if the pause is due.
    fn begin_motion(&mut self, data: &mut Data, obs: &mut impl Observer) -> Result<()> {
        if let Some((k, seconds)) = self.pause {
            if k == self.motions {
                self.pause = None;
                self.hold(data, seconds, obs)?;
            }
        }
        self.motions += 1;
        Ok(())
    }

    /// The kinematic twin of the arm (FK, Jacobians, IK).
    pub fn kinematics(&mut self) -> &mut Kinematics {
        &mut self.kin
    }

    /// Physics steps per control tick.
    pub fn substeps(&self) -> usize {
        self.substeps
    }

    /// Measured joint angles joint1..joint7.
    pub fn arm_q(&self, data: &Data) -> ArmQ {
        let qpos = data.qpos();
        ArmQ::from_fn(|k, _| qpos[self.arm_qpos_adr[k]])
    }

    /// The commanded joint angles (servo targets before gravity feed-forward).
    pub fn commanded_q(&self) -> ArmQ {
        self.q_des
    }

    /// The measured `tcp` pose.
    pub fn tcp_pose(&self, data: &Data) -> Isometry3<f64> {
        site_pose(data, self.tcp)
    }

    /// The measured distance between the finger pads (m).
    pub fn gripper_width(&self, data: &Data) -> f64 {
        let qpos = data.qpos();
        qpos[self.finger_qpos_adr[0]] + qpos[self.finger_qpos_adr[1]]
    }

    /// The gripper command: commanded pad distance (m).
    pub fn gripper_command(&self) -> f64 {
        self.gripper_cmd
    }

    /// Writes the servo controls: joint targets plus `qfrc_bias / kp` (the
    /// torque the servo must add to hold the arm against gravity, so the
    /// arm's equilibrium is the target itself), and the gripper command.
    fn apply(&self, data: &mut Data) {
        let mut ff = [0.0; 7];
        if self.cfg.gravity_compensation {
            let bias = data.qfrc_bias();
            for k in 0..7 {
                ff[k] = bias[self.arm_dof_adr[k]] / scene::ARM_SERVO_KP[k];
            }
        }
        let ctrl = data.ctrl_mut();
        for k in 0..7 {
            ctrl[self.arm_ctrl[k]] = self.q_des[k] + ff[k];
        }
        ctrl[self.gripper_ctrl] = self.gripper_cmd;
    }

    /// One control tick: controls, `substeps` physics steps, the observer.
    fn tick(&mut self, data: &mut Data, obs: &mut impl Observer) -> Result<()> {
        for _ in 0..self.substeps {
            self.apply(data);
            data.step()?;
        }
        obs.on_tick(data)
    }

    fn period(&self, data: &Data) -> f64 {
        self.substeps as f64 * data.model().timestep()
    }

    fn arm_speed(&self, data: &Data) -> f64 {
        let qvel = data.qvel();
        self.arm_dof_adr
            .iter()
            .map(|&d| qvel[d].abs())
            .fold(0.0, f64::max)
    }

    /// Holds the current targets for `seconds` of simulated time.
    pub fn hold(&mut self, data: &mut Data, seconds: f64, obs: &mut impl Observer) -> Result<()> {
        let ticks = (seconds.max(0.0) / self.period(data)).round() as usize;
        for _ in 0..ticks {
            self.tick(data, obs)?;
        }
        Ok(())
    }

    /// Moves the `tcp` along the straight line from the commanded pose to
    /// `target` (orientation interpolated by slerp) at no more than
    /// `max_linear_speed` and `max_angular_speed`, with a smooth-step time
    /// profile (peak speed 1.5 times the mean), tracking the path by
    /// differential IK; then waits until the measured pose is within the
    /// tolerances. Fails with [`Error::Unreachable`] before moving if the
    /// IK finds no joint angles for `target`, and with [`Error::NotReached`]
    /// if the arm does not settle (e.g. it pushes against something).
    pub fn move_to(
        &mut self,
        data: &mut Data,
        target: &Isometry3<f64>,
        obs: &mut impl Observer,
    ) -> Result<MoveReport> {
        let t = target.translation.vector;
        let r = target.rotation.coords;
        if !(t.iter().chain(r.iter()).all(|v| v.is_finite())) {
            return Err(Error::NonFiniteTarget(format!("{target}")));
        }
        let ik = self.cfg.ik.clone();
        // Reachability first: nothing moves if the target has no IK solution.
        self.kin.solve(target, &self.q_des, &ik)?;
        self.begin_motion(data, obs)?;
        let t0 = data.time();
        let start = self.kin.fk(&self.q_des)?;
        let (dist, angle) = pose_distance(&start, target);
        let duration =
            (1.5 * dist / self.cfg.max_linear_speed).max(1.5 * angle / self.cfg.max_angular_speed);
        let n = (duration / self.period(data)).ceil().max(1.0) as usize;
        for i in 1..=n {
            let s = smoothstep(i as f64 / n as f64);
            let waypoint = Isometry3::from_parts(
                Translation3::from(start.translation.vector.lerp(&target.translation.vector, s)),
                start.rotation.slerp(&target.rotation, s),
            );
            for _ in 0..self.cfg.tracking_iterations {
                let (next, _) = self.kin.dls_step(&self.q_des, &waypoint, &ik)?;
                self.q_des = next;
            }
            self.tick(data, obs)?;
        }
        self.q_des = self.kin.solve(target, &self.q_des, &ik)?;
        let t_path = data.time();
        let (position_error, orientation_error) = self.settle_pose(data, target, obs)?;
        trace_move("cartesian", dist, t0, t_path, data.time());
        Ok(MoveReport {
            duration: data.time() - t0,
            position_error,
            orientation_error,
        })
    }

    /// Waits until the measured `tcp` is within the tolerances of `target` and
    /// the arm is still; gives up at `settle_timeout`, or as soon as the arm
    /// stands still short of the target (pressed against something).
    fn settle_pose(
        &mut self,
        data: &mut Data,
        target: &Isometry3<f64>,
        obs: &mut impl Observer,
    ) -> Result<(f64, f64)> {
        let start = data.time();
        let deadline = start + self.cfg.settle_timeout;
        // Stalled: no progress of 0.1 mm for STALL_TICKS ticks (pressed against something).
        const STALL_TICKS: usize = 10;
        let (mut best, mut since_best) = (f64::INFINITY, 0);
        loop {
            let (ep, er) = pose_distance(&self.tcp_pose(data), target);
            let still = self.arm_speed(data) < 0.05;
            if ep < self.cfg.position_tolerance && er < self.cfg.orientation_tolerance && still {
                return Ok((ep, er));
            }
            if ep < best - 1e-4 {
                (best, since_best) = (ep, 0);
            } else {
                since_best += 1;
            }
            let stalled = since_best >= STALL_TICKS && still;
            if stalled || data.time() >= deadline {
                return Err(Error::NotReached {
                    position_error: ep,
                    orientation_error: er,
                    waited: data.time() - start,
                });
            }
            self.tick(data, obs)?;
        }
    }

    /// Moves the joints linearly (smooth-step profile, at most
    /// `max_joint_speed`) to `q`, clamped inside the joint limits, and waits
    /// until every joint is within `joint_tolerance`.
    pub fn move_joints(
        &mut self,
        data: &mut Data,
        q: &ArmQ,
        obs: &mut impl Observer,
    ) -> Result<MoveReport> {
        if !q.iter().all(|v| v.is_finite()) {
            return Err(Error::NonFiniteTarget(format!(
                "joint angles {:?}",
                q.as_slice()
            )));
        }
        self.begin_motion(data, obs)?;
        let t0 = data.time();
        let mut goal = *q;
        self.kin.clamp(&mut goal, 0.0);
        let start = self.q_des;
        let span = (goal - start).amax();
        let n = (1.5 * span / self.cfg.max_joint_speed / self.period(data))
            .ceil()
            .max(1.0) as usize;
        for i in 1..=n {
            let s = smoothstep(i as f64 / n as f64);
            self.q_des = start + (goal - start) * s;
            self.tick(data, obs)?;
        }
        let t_path = data.time();
        let deadline = t_path + self.cfg.settle_timeout;
        loop {
            let err = (self.arm_q(data) - goal).amax();
            if err < self.cfg.joint_tolerance && self.arm_speed(data) < 0.05 {
                trace_move("joint", span, t0, t_path, data.time());
                return Ok(MoveReport {
                    duration: data.time() - t0,
                    position_error: 0.0,
                    orientation_error: err,
                });
            }
            if data.time() >= deadline {
                return Err(Error::NotReached {
                    position_error: 0.0,
                    orientation_error: err,
                    waited: self.cfg.settle_timeout,
                });
            }
            self.tick(data, obs)?;
        }
    }

    /// Goes to the rest pose [`scene::HOME_ARM_QPOS`] in joint space. The
    /// path is a straight line in joint space, not in Cartesian space: start
    /// it from a pose above the blocks (the skills end at their approach
    /// height).
    pub fn go_home(&mut self, data: &mut Data, obs: &mut impl Observer) -> Result<MoveReport> {
        self.move_joints(data, &ArmQ::from(scene::HOME_ARM_QPOS), obs)
    }

    /// Drives the commanded pad distance to `width` at `gripper_speed`, then
    /// waits until the fingers reach it or stop against something.
    pub fn set_gripper(
        &mut self,
        data: &mut Data,
        width: f64,
        obs: &mut impl Observer,
    ) -> Result<()> {
        let (min, max) = (scene::GRIPPER_CLOSED, scene::GRIPPER_OPEN);
        if !(width.is_finite() && (min..=max).contains(&width)) {
            return Err(Error::BadGripper {
                value: width,
                min,
                max,
            });
        }
        let step = self.cfg.gripper_speed * self.period(data);
        let t0 = data.time();
        while (self.gripper_cmd - width).abs() > 1e-12 {
            let d = (width - self.gripper_cmd).clamp(-step, step);
            self.gripper_cmd += d;
            self.tick(data, obs)?;
        }
        let t_path = data.time();
        let deadline = t_path + self.cfg.gripper_timeout;
        let mut still_ticks = 0;
        while data.time() < deadline {
            self.tick(data, obs)?;
            let qvel = data.qvel();
            let speed = qvel[self.finger_dof_adr[0]].abs() + qvel[self.finger_dof_adr[1]].abs();
            let arrived = (self.gripper_width(data) - width).abs() < 1e-3;
            still_ticks = if speed < 2e-3 { still_ticks + 1 } else { 0 };
            if (arrived && speed < 2e-3) || still_ticks >= 5 {
                break;
            }
        }
        trace_move("gripper", width, t0, t_path, data.time());
        Ok(())
    }

    /// Opens the fingers fully.
    pub fn open_gripper(&mut self, data: &mut Data, obs: &mut impl Observer) -> Result<()> {
        self.set_gripper(data, scene::GRIPPER_OPEN, obs)
    }

    /// Closes the fingers (squeezing with the servo's force limit) and reports what they hold.
    pub fn close_gripper(&mut self, data: &mut Data, obs: &mut impl Observer) -> Result<Grasp> {
        self.set_gripper(data, scene::GRIPPER_CLOSED, obs)?;
        Ok(self.grasp_state(data))
    }

    /// What the fingers hold now, from the finger-pad contacts.
    pub fn grasp_state(&self, data: &Data) -> Grasp {
        let width = self.gripper_width(data);
        match self.grasped_block(data) {
            Some(block) => Grasp::Holding { block, width },
            None => Grasp::Empty { width },
        }
    }

    /// The block both finger pads touch, if any (a friction grasp).
    pub fn grasped_block(&self, data: &Data) -> Option<usize> {
        let mut touched = vec![[false; 2]; self.blocks.len()];
        for c in data.contacts() {
            for (pad, other) in [(c.geom1, c.geom2), (c.geom2, c.geom1)] {
                let Some(side) = self.pads.iter().position(|&p| p == pad) else {
                    continue;
                };
                if let Some(b) = self.blocks.iter().position(|&g| g == other) {
                    touched[b][side] = true;
                }
            }
        }
        touched.iter().position(|t| t[0] && t[1])
    }

    /// Number of blocks in the scene (`block0` .. `block{n-1}`).
    pub fn block_count(&self) -> usize {
        self.blocks.len()
    }

    /// World position of block `i`'s centre, if the scene has that block.
    pub fn block_position(&self, data: &Data, i: usize) -> Option<nalgebra::Vector3<f64>> {
        let g = *self.blocks.get(i)?;
        Some(data.body_pos(data.model().geom_body(g)))
    }
}

/// `3 s² - 2 s³`: zero velocity at both ends, peak speed 1.5 at s = 1/2.
fn smoothstep(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

/// A trace event of one motion: its kind, its size (distance m, joint span rad, or
/// gripper width m), and the simulated seconds of its commanded path and of settling after
/// it (`RMI_LOG=rmi::robot=trace`).
fn trace_move(motion: &str, size: f64, start: f64, path_end: f64, end: f64) {
    tracing::trace!(
        motion,
        size,
        path_s = path_end - start,
        settle_s = end - path_end,
        "move"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothstep_starts_and_ends_at_rest() {
        assert_eq!(smoothstep(0.0), 0.0);
        assert_eq!(smoothstep(1.0), 1.0);
        let h = 1e-6;
        assert!((smoothstep(0.5 + h) - smoothstep(0.5 - h)) / (2.0 * h) - 1.5 < 1e-6);
        assert!(smoothstep(h) / h < 1e-5);
    }

    #[test]
    fn bad_settings_are_rejected_with_their_name() {
        let cfg = ControlConfig {
            max_linear_speed: 0.0,
            ..Default::default()
        };
        assert!(matches!(
            cfg.validate(),
            Err(Error::BadConfig {
                field: "max_linear_speed",
                ..
            })
        ));
        let cfg = ControlConfig {
            control_period: 0.001,
            ..Default::default()
        };
        assert!(matches!(
            cfg.validate(),
            Err(Error::BadConfig {
                field: "control_period",
                ..
            })
        ));
        let mut cfg = ControlConfig::default();
        cfg.ik.damping = f64::NAN;
        assert!(matches!(
            cfg.validate(),
            Err(Error::BadConfig {
                field: "ik.damping",
                ..
            })
        ));
        ControlConfig::default()
            .validate()
            .expect("defaults are valid");
    }
}

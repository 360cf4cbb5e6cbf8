//! Robot control of the workcell's Panda: damped-least-squares IK, straight-line Cartesian moves, the gripper and grasp detection.
//!
//! [`Panda`] drives the arm's position servos through a differential IK on a
//! kinematic twin of the arm ([`Kinematics`]) and adds a gravity
//! feed-forward, so the real arm settles on the commanded pose. Grasps are
//! friction grasps between the two finger pads: nothing is welded.
//! Every motion advances the simulation in control ticks and calls an
//! [`Observer`] after each tick (to record frames, for instance).
//! [`Panda::pick`] and [`Panda::place`] chain the moves into pick and place
//! skills in world coordinates, with typed failures (nothing grasped, dropped
//! on the way, unreachable).
//!
//! ```
//! use rmi::robot::{ControlConfig, NoObserver, Panda, SkillConfig};
//! use rmi::scene::{workcell_xml, SceneSpec};
//! use rmi::sim::{Data, Model};
//! # fn main() -> rmi::Result<()> {
//! let model = std::sync::Arc::new(Model::from_xml_string(&workcell_xml(&SceneSpec::with_blocks(2))?)?);
//! let mut data = Data::new(&model)?;
//! data.reset_keyframe(model.keyframe("home")?)?;
//! let mut panda = Panda::new(&data, ControlConfig::default())?;
//! let block = panda.block_position(&data, 0).expect("block0");
//! let held = panda.pick(&mut data, block, 0.0, &SkillConfig::default(), &mut NoObserver)?;
//! let goal = nalgebra::Vector3::new(0.4, -0.2, rmi::scene::BLOCK_HALF_SIZE);
//! panda.place(&mut data, &held, goal, 0.0, &SkillConfig::default(), &mut NoObserver)?;
//! panda.go_home(&mut data, &mut NoObserver)?;
//! # Ok(())
//! # }
//! ```

mod controller;
mod kinematics;
mod skills;

pub use controller::{
    ControlConfig, Grasp, MoveReport, NoObserver, Observer, Panda, SPEED_FACTOR_RANGE,
};
pub use kinematics::{
    hand_yaw, nearest_grasp_yaw, pose_distance, pose_error, site_pose, top_down, ArmJacobian, ArmQ,
    IkConfig, Kinematics,
};
pub use skills::{Held, SkillConfig, GRASP_YAW};

/// `Result` with robot control's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of robot control.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(
        "target ({:.3}, {:.3}, {:.3}) is out of the arm's reach: the IK stopped {position_error:.4} m \
         and {orientation_error:.4} rad away; choose a target inside the workspace",
        target[0], target[1], target[2]
    )]
    Unreachable {
        target: [f64; 3],
        position_error: f64,
        orientation_error: f64,
    },
    #[error(
        "the arm stopped {position_error:.4} m and {orientation_error:.4} rad short of the target \
         after waiting {waited:.2} s (blocked by a contact?)"
    )]
    NotReached {
        position_error: f64,
        orientation_error: f64,
        waited: f64,
    },
    #[error("target pose is not finite: {0}")]
    NonFiniteTarget(String),
    #[error("control setting {field} = {value} is invalid: it must be {need}")]
    BadConfig {
        field: &'static str,
        value: f64,
        need: &'static str,
    },
    #[error("joint {joint} has no range in the model: the IK needs joint limits")]
    UnlimitedJoint { joint: &'static str },
    #[error("the IK system J Jᵀ + λ² I is not positive definite: raise ik.damping")]
    Singular,
    #[error(
        "nothing between the fingers at ({:.3}, {:.3}, {:.3}): the pads closed on no block",
        at[0], at[1], at[2]
    )]
    NothingGrasped { at: [f64; 3] },
    #[error("block {block} slipped out of the fingers during {during}")]
    Dropped { block: usize, during: &'static str },
    #[error("gripper opening {value} m is outside {min}..{max}")]
    BadGripper { value: f64, min: f64, max: f64 },
    /// The simulation failed under the controller (an unstable step, a missing name).
    #[error(transparent)]
    Sim(#[from] crate::sim::Error),
    /// An [`Observer`] stopped the motion with its own error.
    #[error("the motion's observer stopped it: {0}")]
    Observer(#[source] Box<dyn std::error::Error + Send + Sync>),
    #[error(
        "the workcell's arm differs from the controller's kinematic model: the tcp is {offset:.2e} m \
         away at the same joint angles; build scenes with rmi::scene::workcell_xml"
    )]
    KinematicsMismatch { offset: f64 },
}

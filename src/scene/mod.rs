//! The workcell scenes: MJCF for a Panda over a table with N blocks, generated from one template.
//!
//! [`workcell_xml`] expands `mjcf/workcell.xml` (the only template) into one
//! standalone MJCF string: `mjcf/panda.xml` is included textually, and the
//! blocks and the `home` keyframe are generated from a [`SceneSpec`]. The
//! names in the output follow the contract the rest of rmi relies on, listed
//! in [`names`].
//!
//! World frame: the robot base is at the origin on the table, whose top is
//! the plane z = [`TABLE_TOP_Z`]; x points away from the robot across the
//! table, y to the robot's left, z up.

mod spec;
mod xml;

pub use spec::{BlockSpec, SceneSpec};
pub use xml::workcell_xml;

/// Height of the table's top surface in world coordinates (m).
pub const TABLE_TOP_Z: f64 = 0.0;
/// Centre of the table top in world x, y (m).
pub const TABLE_CENTER_XY: [f64; 2] = [0.35, 0.0];
/// Half extents of the table top in x, y (m).
pub const TABLE_HALF_EXTENTS: [f64; 2] = [0.55, 0.6];

/// Lower corner of the workspace box in world coordinates (m): every block
/// footprint lies inside it, the arm reaches all of it with the hand pointing
/// down, and the top camera sees all of it.
pub const WORKSPACE_MIN: [f64; 3] = [0.3, -0.3, TABLE_TOP_Z];
/// Upper corner of the workspace box in world coordinates (m).
pub const WORKSPACE_MAX: [f64; 3] = [0.7, 0.3, TABLE_TOP_Z + 0.3];

/// Half edge of the default blocks (m): 5 cm cubes.
pub const BLOCK_HALF_SIZE: f64 = 0.025;
/// Smallest and largest half edge a block may have (m); the open gripper
/// spans [`GRIPPER_OPEN`], so a block must be narrower than that.
pub const BLOCK_HALF_SIZE_RANGE: (f64, f64) = (0.01, 0.035);
/// Mass of every block (kg), set in the template's `block` default class.
pub const BLOCK_MASS: f64 = 0.1;
/// Fewest and most blocks a scene may hold.
pub const BLOCK_COUNT_RANGE: (usize, usize) = (1, 6);
/// Distance between neighbouring block centres in the default row (m).
pub const DEFAULT_ROW_SPACING: f64 = 0.1;
/// World x of the default row of blocks (m).
pub const DEFAULT_ROW_X: f64 = 0.5;

/// The rest pose `home` of the arm (rad, joint1..joint7): the hand points
/// down 0.45 m above the table at x = 0.15, y = 0, behind the block area, so
/// neither camera sees it over a block.
pub const HOME_ARM_QPOS: [f64; 7] = [
    0.0,
    -1.3433,
    0.0,
    -2.6618,
    0.0,
    1.3185,
    std::f64::consts::FRAC_PI_4,
];
/// Lower and upper limits of joint1..joint7 (rad), as in `mjcf/panda.xml`.
pub const ARM_JOINT_LIMITS: [(f64, f64); 7] = [
    (-2.8973, 2.8973),
    (-1.7628, 1.7628),
    (-2.8973, 2.8973),
    (-3.0718, -0.0698),
    (-2.8973, 2.8973),
    (-0.0175, 3.7525),
    (-2.8973, 2.8973),
];
/// Stiffness of the arm's position servos actuator1..actuator7 (N m / rad),
/// as in `mjcf/panda.xml` (`gainprm`); the controller divides its gravity
/// feed-forward by these.
pub const ARM_SERVO_KP: [f64; 7] = [4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0];
/// Stiffness of the gripper servo on the pad distance (N / m).
pub const GRIPPER_SERVO_KP: f64 = 1000.0;

/// The MuJoCo geom group of every geom of the Panda (`mjcf/panda.xml`'s `panda` class).
pub const ARM_GEOM_GROUP: usize = 1;

/// The arm and hand alone (`mjcf/panda.xml`), a standalone MJCF with the
/// same base pose and kinematics as the workcell's: the robot controller
/// uses it for forward kinematics and Jacobians without the blocks.
pub const ARM_XML: &str = include_str!("../../mjcf/panda.xml");

/// Gripper control (`gripper` actuator's ctrl) for fully open fingers: the
/// distance between the finger pads in metres.
pub const GRIPPER_OPEN: f64 = 0.08;
/// Gripper control for fully closed fingers (m).
pub const GRIPPER_CLOSED: f64 = 0.0;
/// Largest travel of each finger joint (m); pad distance = the sum of both.
pub const FINGER_TRAVEL: f64 = 0.04;
/// Largest squeeze force of the gripper servo (N).
pub const GRIPPER_MAX_FORCE: f64 = 20.0;
/// Distance from the flange to the `tcp` site along the hand axis (m).
pub const FLANGE_TO_TCP: f64 = 0.1034;
/// Simulation time step of the workcell (s).
pub const TIMESTEP: f64 = 0.002;

/// Saturated, well separated block colours (RGBA) and their names, used in order
/// by [`SceneSpec::with_blocks`].
pub const PALETTE: [(&str, [f32; 4]); 6] = [
    ("red", [0.9, 0.05, 0.05, 1.0]),
    ("green", [0.05, 0.8, 0.1, 1.0]),
    ("blue", [0.05, 0.2, 0.95, 1.0]),
    ("yellow", [0.95, 0.85, 0.05, 1.0]),
    ("magenta", [0.85, 0.05, 0.85, 1.0]),
    ("cyan", [0.05, 0.85, 0.9, 1.0]),
];

/// Names of the MuJoCo elements of every generated scene (the naming contract).
pub mod names {
    /// Arm joints, base to flange.
    pub const ARM_JOINTS: [&str; 7] = [
        "joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "joint7",
    ];
    /// Position servos of the arm joints, in the same order (ctrl in rad).
    pub const ARM_ACTUATORS: [&str; 7] = [
        "actuator1",
        "actuator2",
        "actuator3",
        "actuator4",
        "actuator5",
        "actuator6",
        "actuator7",
    ];
    /// Finger slide joints (m of travel each, coupled by a joint equality).
    pub const FINGER_JOINTS: [&str; 2] = ["finger_joint1", "finger_joint2"];
    /// Finger bodies.
    pub const FINGER_BODIES: [&str; 2] = ["left_finger", "right_finger"];
    /// Fingertip pad geoms: the surfaces that touch a grasped block.
    pub const FINGER_PADS: [&str; 2] = ["left_pad", "right_pad"];
    /// Gripper servo (ctrl = pad distance in m, [`super::GRIPPER_CLOSED`]..[`super::GRIPPER_OPEN`]).
    pub const GRIPPER_ACTUATOR: &str = "gripper";
    /// Site at the grasp centre between the fingertips, z out of the hand.
    pub const TCP_SITE: &str = "tcp";
    /// Hand body (carries the fingers and the `tcp` site).
    pub const HAND_BODY: &str = "hand";
    /// Table body and its top geom.
    pub const TABLE_BODY: &str = "table";
    /// The table's top geom.
    pub const TABLE_TOP_GEOM: &str = "table_top";
    /// Front camera (beyond the table, looking at the robot).
    pub const FRONT_CAMERA: &str = "front";
    /// Top-down camera (near-orthographic, over the workspace).
    pub const TOP_CAMERA: &str = "top";
    /// Keyframe with the arm at rest and the blocks at their initial poses.
    pub const HOME_KEY: &str = "home";

    /// Body name of block `i`.
    pub fn block_body(i: usize) -> String {
        format!("block{i}")
    }
    /// Free joint name of block `i`.
    pub fn block_joint(i: usize) -> String {
        format!("block{i}_free")
    }
    /// Box geom name of block `i`.
    pub fn block_geom(i: usize) -> String {
        format!("block{i}_geom")
    }
}

/// Errors of this module: a scene specification that cannot become a valid workcell.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("a scene needs {min} to {max} blocks, got {got}: add or remove blocks")]
    BlockCount { got: usize, min: usize, max: usize },
    #[error("block {index} ({name}): {field} = {value} is {problem}")]
    BadBlock {
        index: usize,
        name: String,
        field: &'static str,
        value: String,
        problem: String,
    },
    #[error(
        "block {index} ({name}) at ({x}, {y}) does not fit in the workspace \
         x {xmin}..{xmax}, y {ymin}..{ymax} with half size {half}: move it inside"
    )]
    OutsideWorkspace {
        index: usize,
        name: String,
        x: f64,
        y: f64,
        half: f64,
        xmin: f64,
        xmax: f64,
        ymin: f64,
        ymax: f64,
    },
    #[error("blocks {first} ({first_name}) and {second} ({second_name}) overlap: move them apart")]
    Overlap {
        first: usize,
        first_name: String,
        second: usize,
        second_name: String,
    },
    #[error("home pose: joint{joint} = {value} rad is outside its limits {min}..{max}")]
    HomeOutOfLimits {
        joint: usize,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("home gripper opening {value} m is outside 0..{max}")]
    HomeGripper { value: f64, max: f64 },
    #[error("MJCF template {file}: {problem}")]
    Template { file: &'static str, problem: String },
}

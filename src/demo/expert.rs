//! The algorithmic expert: completes a task in a given sub-goal order through the same pick-and-place primitive as the agent.
use nalgebra::Vector3;

use serde::{Deserialize, Serialize};

use crate::env::{Outcome, PickPlace, Workcell};
use crate::robot::Observer;

/// One executed sub-goal of an expert episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SubgoalResult {
    /// The block moved.
    pub block: usize,
    /// The action the expert chose.
    pub action: PickPlace,
    /// How the primitive ended.
    pub outcome: Outcome,
    /// Distance of the block to its goal afterwards (m).
    pub placement_error: f64,
    /// Wall-clock seconds of the primitive.
    pub wall_seconds: f64,
}

/// The expert's action for moving `block` to its goal from the current scene: pick at the
/// pixel of the block's top face centre, place at the pixel of the goal's support point.
pub fn action_for(cell: &Workcell, block: usize) -> crate::demo::Result<PickPlace> {
    let cam = cell.top_camera();
    let half = 0.5 * cell.task.spec.blocks[block].size;
    let top_face = cell.positions()[block] + Vector3::new(0.0, 0.0, half);
    let support = cell.task.goals()[block] - Vector3::new(0.0, 0.0, half);
    let px = |p: Vector3<f64>, what: &str| {
        cam.pixel_of(p)
            .map(|(u, v)| [u as i64, v as i64])
            .ok_or_else(|| super::DatasetError::OutOfView {
                what: what.into(),
                block,
            })
    };
    Ok(PickPlace {
        pick: px(top_face, "top face")?,
        place: px(support, "goal")?,
    })
}

/// Where the arm rests after each placement of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestPose {
    /// At its home pose, out of the blocks' way (the paper's recordings).
    #[default]
    Home,
    /// Above the block it just placed, in view, as teleoperated recordings and other
    /// simulators' leave it; it goes home at the start of the next primitive.
    Above,
}

impl RestPose {
    /// `home` or `above`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "home" => Some(RestPose::Home),
            "above" => Some(RestPose::Above),
            _ => None,
        }
    }

    /// The name [`RestPose::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            RestPose::Home => "home",
            RestPose::Above => "above",
        }
    }
}

/// Runs the expert through `order` (block indices): one primitive per sub-goal, then,
/// like a human demonstrator, a rest of `rest_seconds` with the arm at its rest pose
/// (RM inference relies on sub-goals being the densest states of the video). `obs` sees
/// every control tick. Stops at the first primitive that fails.
pub fn run_order(
    cell: &mut Workcell,
    order: &[usize],
    rest_seconds: f64,
    obs: &mut impl Observer,
) -> crate::demo::Result<Vec<SubgoalResult>> {
    run_order_resting(cell, order, rest_seconds, RestPose::Home, obs)
}

/// [`run_order`] with the arm resting at `rest_pose` after each placement. With
/// [`RestPose::Above`] it stays above the block it placed, and its next motion starts from
/// there, as a teleoperator's does; the expert then plans on the top depth map without the
/// arm ([`Workcell::top_depth_without_arm`]).
pub fn run_order_resting(
    cell: &mut Workcell,
    order: &[usize],
    rest_seconds: f64,
    rest_pose: RestPose,
    obs: &mut impl Observer,
) -> crate::demo::Result<Vec<SubgoalResult>> {
    let mut results = Vec::new();
    for &block in order {
        if block >= cell.task.num_blocks() {
            return Err(super::DatasetError::InvalidSetting(format!(
                "order names block {block}, the task has {}",
                cell.task.num_blocks()
            )));
        }
        let action = action_for(cell, block)?;
        let depth = match rest_pose {
            RestPose::Home => cell.top_depth()?,
            RestPose::Above => cell.top_depth_without_arm()?,
        };
        let t = std::time::Instant::now();
        let outcome = cell.pick_place_to(&action, &depth, rest_pose == RestPose::Home, obs)?;
        let wall_seconds = t.elapsed().as_secs_f64();
        let placement_error = (cell.positions()[block] - cell.task.goals()[block]).norm();
        let ok = outcome == Outcome::Done;
        results.push(SubgoalResult {
            block,
            action,
            outcome,
            placement_error,
            wall_seconds,
        });
        if !ok {
            break;
        }
        // The arm's last few millimetres of settling belong to the motion, not to the rest.
        cell.panda
            .hold(&mut cell.data, crate::env::SETTLE_SECONDS, obs)?;
        cell.panda.hold(&mut cell.data, rest_seconds, obs)?;
    }
    Ok(results)
}

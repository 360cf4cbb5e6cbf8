//! Pick and place skills in world coordinates, built on the controller's moves, with typed failures.

use super::controller::{Grasp, Observer, Panda};
use super::kinematics::top_down;
use super::{Error, Result};
use crate::sim::Data;
use nalgebra::Vector3;

/// The hand's yaw of every top-down grasp and release of the environment's primitive (rad):
/// the fingers close along the world y axis.
pub const GRASP_YAW: f64 = std::f64::consts::FRAC_PI_2;

/// Heights and clearances of the pick and place skills.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SkillConfig {
    /// Height of the approach and retreat poses above the grasp or release point (m).
    pub approach_height: f64,
    /// Extra height of the release point above the requested block centre (m),
    /// so the held block is not pressed into what it is placed on.
    pub release_clearance: f64,
    /// A descent (to grasp or to release) that something blocks this close
    /// to its end point (m) counts as arrived: the fingers close, or the
    /// block is released, where the arm stopped.
    pub contact_tolerance: f64,
}

impl Default for SkillConfig {
    fn default() -> Self {
        Self {
            approach_height: 0.12,
            release_clearance: 0.002,
            contact_tolerance: 0.01,
        }
    }
}

impl SkillConfig {
    /// Rejects negative or non-finite heights.
    pub fn validate(&self) -> Result<(), Error> {
        for (field, v) in [
            ("approach_height", self.approach_height),
            ("release_clearance", self.release_clearance),
            ("contact_tolerance", self.contact_tolerance),
        ] {
            if !(v.is_finite() && (0.0..=0.5).contains(&v)) {
                return Err(Error::BadConfig {
                    field,
                    value: v,
                    need: "a number in 0..0.5 m",
                });
            }
        }
        Ok(())
    }
}

/// A block in the hand, as the pick skill leaves it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Held {
    /// Index of the block (`block{i}`).
    pub block: usize,
    /// Block centre minus `tcp` position right after lifting (world frame, m):
    /// [`Panda::place`] subtracts it so the block, not the hand, lands on target.
    pub offset: Vector3<f64>,
}

impl Panda {
    /// A descent to `target` that may end early on contact: a
    /// [`Error::NotReached`] within `contact_tolerance` of the target is
    /// arrival; anything else is passed on.
    fn descend(
        &mut self,
        data: &mut Data,
        target: Vector3<f64>,
        yaw: f64,
        cfg: &SkillConfig,
        obs: &mut impl Observer,
    ) -> Result<()> {
        match self.move_to(data, &top_down(target, yaw), obs) {
            Err(Error::NotReached { position_error, .. })
                if position_error < cfg.contact_tolerance =>
            {
                Ok(())
            }
            other => other.map(|_| ()),
        }
    }

    /// Picks whatever lies between the fingers at `grasp` (the world point the
    /// `tcp` goes to, normally a block's centre) with the hand pointing down
    /// at `yaw`: open, approach from above, descend, close, lift back to the
    /// approach height. A descent stopped by a contact within
    /// `contact_tolerance` of `grasp` closes where it stopped. Fails with
    /// [`Error::NothingGrasped`] (after lifting the empty hand) or
    /// [`Error::Dropped`] if the block slips out on the way up; unreachable
    /// poses fail before the arm moves toward them.
    pub fn pick(
        &mut self,
        data: &mut Data,
        grasp: Vector3<f64>,
        yaw: f64,
        cfg: &SkillConfig,
        obs: &mut impl Observer,
    ) -> Result<Held> {
        let above = self.approach_open(data, grasp, yaw, cfg, obs)?;
        let grasped = self.close_gripper(data, obs)?;
        self.move_to(data, &top_down(above, yaw), obs)?;
        let Grasp::Holding { block, .. } = grasped else {
            return Err(Error::NothingGrasped {
                at: [grasp.x, grasp.y, grasp.z],
            });
        };
        if self.grasped_block(data) != Some(block) {
            return Err(Error::Dropped {
                block,
                during: "lift",
            });
        }
        let centre = self.block_position(data, block).unwrap_or(grasp);
        Ok(Held {
            block,
            offset: centre - self.tcp_pose(data).translation.vector,
        })
    }

    /// A grasp at `grasp` that closes on nothing (a block the environment holds out of
    /// reach): open, approach from above, descend around what is there, lift back to the
    /// approach height with the fingers still open. What the fingers straddled stays where
    /// it was. Unreachable poses fail before the arm moves toward them.
    pub fn grasp_nothing(
        &mut self,
        data: &mut Data,
        grasp: Vector3<f64>,
        yaw: f64,
        cfg: &SkillConfig,
        obs: &mut impl Observer,
    ) -> Result<()> {
        let above = self.approach_open(data, grasp, yaw, cfg, obs)?;
        self.move_to(data, &top_down(above, yaw), obs)?;
        Ok(())
    }

    /// The start of a grasp at `grasp`: both poses checked before the arm moves at all,
    /// then open, approach from above, descend. Returns the approach pose's point.
    fn approach_open(
        &mut self,
        data: &mut Data,
        grasp: Vector3<f64>,
        yaw: f64,
        cfg: &SkillConfig,
        obs: &mut impl Observer,
    ) -> Result<Vector3<f64>> {
        cfg.validate()?;
        let above = grasp + Vector3::new(0.0, 0.0, cfg.approach_height);
        let seed = self.commanded_q();
        let ik = self.config().ik.clone();
        self.kinematics().solve(&top_down(above, yaw), &seed, &ik)?;
        self.kinematics().solve(&top_down(grasp, yaw), &seed, &ik)?;
        self.open_gripper(data, obs)?;
        self.move_to(data, &top_down(above, yaw), obs)?;
        self.descend(data, grasp, yaw, cfg, obs)?;
        Ok(above)
    }

    /// Places the block `held` so that its centre ends at `target` (world,
    /// m), hand pointing down at `yaw`: carry at the approach height, lower to
    /// `release_clearance` above the target (or until what is below stops it
    /// within `contact_tolerance`), open, retreat upward. Fails with
    /// [`Error::Dropped`] if the block is no longer between the pads before
    /// the release.
    pub fn place(
        &mut self,
        data: &mut Data,
        held: &Held,
        target: Vector3<f64>,
        yaw: f64,
        cfg: &SkillConfig,
        obs: &mut impl Observer,
    ) -> Result<()> {
        cfg.validate()?;
        let release = target - held.offset + Vector3::new(0.0, 0.0, cfg.release_clearance);
        let above = release + Vector3::new(0.0, 0.0, cfg.approach_height);
        let seed = self.commanded_q();
        let ik = self.config().ik.clone();
        self.kinematics().solve(&top_down(above, yaw), &seed, &ik)?;
        self.kinematics()
            .solve(&top_down(release, yaw), &seed, &ik)?;
        let check = |panda: &Panda, data: &Data, during: &'static str| {
            if panda.grasped_block(data) == Some(held.block) {
                Ok(())
            } else {
                Err(Error::Dropped {
                    block: held.block,
                    during,
                })
            }
        };
        check(self, data, "the start of the carry")?;
        self.move_to(data, &top_down(above, yaw), obs)?;
        check(self, data, "the carry")?;
        self.descend(data, release, yaw, cfg, obs)?;
        check(self, data, "the descent")?;
        self.open_gripper(data, obs)?;
        self.move_to(data, &top_down(above, yaw), obs)?;
        Ok(())
    }
}

//! Scene specifications: the blocks of a workcell and the arm's rest pose, with their validation.

use super::{
    Error, ARM_JOINT_LIMITS, BLOCK_COUNT_RANGE, BLOCK_HALF_SIZE, BLOCK_HALF_SIZE_RANGE,
    DEFAULT_ROW_SPACING, DEFAULT_ROW_X, FINGER_TRAVEL, HOME_ARM_QPOS, PALETTE, TABLE_TOP_Z,
    WORKSPACE_MAX, WORKSPACE_MIN,
};
use serde::{Deserialize, Serialize};

/// One block: an axis-aligned cube resting on the table (or on another block).
///
/// `name` is a human label (by default the colour, e.g. `"red"`); the MuJoCo
/// names are always `block{i}`, `block{i}_free`, `block{i}_geom` from the
/// block's index in [`SceneSpec::blocks`] (see [`super::names`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BlockSpec {
    /// Human label of the block, e.g. its colour.
    pub name: String,
    /// Colour, RGBA in 0..1.
    pub rgba: [f32; 4],
    /// Half edge length of the cube (m).
    pub half_size: f64,
    /// Initial centre in world coordinates (m); z = table top + half size
    /// for a block on the table.
    pub pos: [f64; 3],
}

impl BlockSpec {
    /// A default-size block of palette colour `colour` (wrapping around the
    /// palette) resting on the table at `(x, y)`.
    pub fn on_table(colour: usize, x: f64, y: f64) -> Self {
        let (name, rgba) = PALETTE[colour % PALETTE.len()];
        Self {
            name: name.to_string(),
            rgba,
            half_size: BLOCK_HALF_SIZE,
            pos: [x, y, TABLE_TOP_Z + BLOCK_HALF_SIZE],
        }
    }
}

/// Everything that varies between workcell scenes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SceneSpec {
    /// The blocks, in index order (`block0` first).
    pub blocks: Vec<BlockSpec>,
    /// Arm rest pose of the `home` keyframe (rad, joint1..joint7).
    pub home_arm_qpos: [f64; 7],
    /// Gripper opening of the `home` keyframe: pad distance in m.
    pub home_gripper: f64,
}

impl Default for SceneSpec {
    /// Three blocks in the default row.
    fn default() -> Self {
        Self::with_blocks(3)
    }
}

impl SceneSpec {
    /// `n` default blocks in one row along y at x = [`DEFAULT_ROW_X`], spaced
    /// [`DEFAULT_ROW_SPACING`] apart and centred on y = 0, `block0` at the
    /// largest y (the robot's left), coloured in [`PALETTE`] order. The arm
    /// rests at [`HOME_ARM_QPOS`] with the gripper open. `n` is not checked
    /// here: [`super::workcell_xml`] rejects counts outside 1..=6.
    pub fn with_blocks(n: usize) -> Self {
        let y0 = 0.5 * DEFAULT_ROW_SPACING * n.saturating_sub(1) as f64;
        let blocks = (0..n)
            .map(|i| BlockSpec::on_table(i, DEFAULT_ROW_X, y0 - DEFAULT_ROW_SPACING * i as f64))
            .collect();
        Self {
            blocks,
            home_arm_qpos: HOME_ARM_QPOS,
            home_gripper: 2.0 * FINGER_TRAVEL,
        }
    }

    /// Checks the spec: 1..=6 blocks, sane sizes and colours, every block's
    /// footprint inside the workspace and not below the table top, no two
    /// blocks overlapping, the home pose inside the joint limits.
    pub fn validate(&self) -> Result<(), Error> {
        let (min, max) = BLOCK_COUNT_RANGE;
        let n = self.blocks.len();
        if !(min..=max).contains(&n) {
            return Err(Error::BlockCount { got: n, min, max });
        }
        for (index, b) in self.blocks.iter().enumerate() {
            validate_block(index, b)?;
        }
        for i in 0..n {
            for j in i + 1..n {
                if overlap(&self.blocks[i], &self.blocks[j]) {
                    return Err(Error::Overlap {
                        first: i,
                        first_name: self.blocks[i].name.clone(),
                        second: j,
                        second_name: self.blocks[j].name.clone(),
                    });
                }
            }
        }
        for (k, (&q, &(lo, hi))) in self
            .home_arm_qpos
            .iter()
            .zip(ARM_JOINT_LIMITS.iter())
            .enumerate()
        {
            if !(q.is_finite() && lo <= q && q <= hi) {
                return Err(Error::HomeOutOfLimits {
                    joint: k + 1,
                    value: q,
                    min: lo,
                    max: hi,
                });
            }
        }
        let g = self.home_gripper;
        if !(g.is_finite() && (0.0..=2.0 * FINGER_TRAVEL).contains(&g)) {
            return Err(Error::HomeGripper {
                value: g,
                max: 2.0 * FINGER_TRAVEL,
            });
        }
        Ok(())
    }
}

fn bad(
    index: usize,
    b: &BlockSpec,
    field: &'static str,
    value: String,
    problem: impl Into<String>,
) -> Error {
    Error::BadBlock {
        index,
        name: b.name.clone(),
        field,
        value,
        problem: problem.into(),
    }
}

fn validate_block(index: usize, b: &BlockSpec) -> Result<(), Error> {
    let (hmin, hmax) = BLOCK_HALF_SIZE_RANGE;
    let h = b.half_size;
    if !(h.is_finite() && hmin <= h && h <= hmax) {
        return Err(bad(
            index,
            b,
            "half_size",
            h.to_string(),
            format!("outside {hmin}..{hmax} m"),
        ));
    }
    if let Some(c) = b
        .rgba
        .iter()
        .find(|c| !(c.is_finite() && (0.0..=1.0).contains(*c)))
    {
        return Err(bad(
            index,
            b,
            "rgba",
            format!("{:?}", b.rgba),
            format!("not in 0..1 (component {c})"),
        ));
    }
    if b.pos.iter().any(|p| !p.is_finite()) {
        return Err(bad(index, b, "pos", format!("{:?}", b.pos), "not finite"));
    }
    let [x, y, z] = b.pos;
    let inside = |v: f64, lo: f64, hi: f64| lo + h <= v + 1e-12 && v - 1e-12 <= hi - h;
    if !(inside(x, WORKSPACE_MIN[0], WORKSPACE_MAX[0])
        && inside(y, WORKSPACE_MIN[1], WORKSPACE_MAX[1]))
    {
        return Err(Error::OutsideWorkspace {
            index,
            name: b.name.clone(),
            x,
            y,
            half: h,
            xmin: WORKSPACE_MIN[0],
            xmax: WORKSPACE_MAX[0],
            ymin: WORKSPACE_MIN[1],
            ymax: WORKSPACE_MAX[1],
        });
    }
    if z < TABLE_TOP_Z + h - 1e-9 {
        return Err(bad(
            index,
            b,
            "pos[2]",
            z.to_string(),
            format!("below the table top (needs >= {})", TABLE_TOP_Z + h),
        ));
    }
    if z + h > WORKSPACE_MAX[2] {
        return Err(bad(
            index,
            b,
            "pos[2]",
            z.to_string(),
            format!("above the workspace top {}", WORKSPACE_MAX[2]),
        ));
    }
    Ok(())
}

/// Whether two axis-aligned cubes intersect with positive volume (touching faces do not count).
fn overlap(a: &BlockSpec, b: &BlockSpec) -> bool {
    const TOUCH: f64 = 1e-9;
    (0..3).all(|k| (a.pos[k] - b.pos[k]).abs() < a.half_size + b.half_size - TOUCH)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rows_are_valid_for_every_count() {
        for n in 1..=6 {
            let spec = SceneSpec::with_blocks(n);
            spec.validate()
                .unwrap_or_else(|e| panic!("{n} blocks: {e}"));
            assert_eq!(spec.blocks.len(), n);
            let names: std::collections::HashSet<_> = spec.blocks.iter().map(|b| &b.name).collect();
            assert_eq!(names.len(), n, "colours must be distinct");
        }
    }

    #[test]
    fn block_counts_outside_one_to_six_are_rejected() {
        for n in [0, 7] {
            let e = SceneSpec::with_blocks(n).validate().unwrap_err();
            assert!(
                matches!(e, Error::BlockCount { got, .. } if got == n),
                "{e}"
            );
        }
    }

    #[test]
    fn overlapping_blocks_are_rejected_but_touching_and_stacked_ones_pass() {
        let mut spec = SceneSpec::with_blocks(2);
        spec.blocks[1].pos = [
            spec.blocks[0].pos[0] + 0.03,
            spec.blocks[0].pos[1],
            spec.blocks[0].pos[2],
        ];
        assert!(matches!(
            spec.validate(),
            Err(Error::Overlap {
                first: 0,
                second: 1,
                ..
            })
        ));
        spec.blocks[1].pos[0] = spec.blocks[0].pos[0] + 2.0 * BLOCK_HALF_SIZE;
        spec.validate().expect("touching blocks are fine");
        spec.blocks[1].pos = spec.blocks[0].pos;
        spec.blocks[1].pos[2] += 2.0 * BLOCK_HALF_SIZE;
        spec.validate().expect("a block stacked on another is fine");
    }

    #[test]
    fn blocks_outside_the_workspace_or_in_the_table_are_rejected() {
        let mut spec = SceneSpec::with_blocks(1);
        spec.blocks[0].pos[0] = WORKSPACE_MAX[0];
        assert!(matches!(
            spec.validate(),
            Err(Error::OutsideWorkspace { index: 0, .. })
        ));
        let mut spec = SceneSpec::with_blocks(1);
        spec.blocks[0].pos[2] = 0.0;
        let e = spec.validate().unwrap_err();
        assert!(e.to_string().contains("below the table top"), "{e}");
        let mut spec = SceneSpec::with_blocks(1);
        spec.blocks[0].pos[1] = f64::NAN;
        assert!(matches!(
            spec.validate(),
            Err(Error::BadBlock { field: "pos", .. })
        ));
    }

    #[test]
    fn bad_sizes_colours_and_home_poses_are_rejected() {
        let mut spec = SceneSpec::with_blocks(1);
        spec.blocks[0].half_size = 0.05;
        assert!(matches!(
            spec.validate(),
            Err(Error::BadBlock {
                field: "half_size",
                ..
            })
        ));
        let mut spec = SceneSpec::with_blocks(1);
        spec.blocks[0].rgba[3] = 1.5;
        assert!(matches!(
            spec.validate(),
            Err(Error::BadBlock { field: "rgba", .. })
        ));
        let mut spec = SceneSpec::with_blocks(1);
        spec.home_arm_qpos[3] = 0.0;
        assert!(matches!(
            spec.validate(),
            Err(Error::HomeOutOfLimits { joint: 4, .. })
        ));
        let mut spec = SceneSpec::with_blocks(1);
        spec.home_gripper = 0.1;
        assert!(matches!(spec.validate(), Err(Error::HomeGripper { .. })));
    }
}

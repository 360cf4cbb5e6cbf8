//! Synthetic demonstration videos (coloured blocks moved by a bar "arm" that rests at each sub-goal): test and benchmark data, not part of the library.
//!
//! A [`SyntheticTask`] draws a front-view-like scene: blocks on a table, and an arm
//! (a dark bar hanging from the top edge) that, for each sub-goal in a demonstration's
//! order, travels from its rest pose to the block, carries it to its goal spot,
//! returns to rest and holds still for `dwell` frames, as the expert of the tasks
//! issue does. The initial configuration is also held for `dwell` frames. Every frame
//! records which sub-goals are achieved, so an inferred state can be mapped to the
//! ground-truth state of its prototype frame.

#![allow(dead_code)] // not every test binary uses every item

use ndarray::Array3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use rmi::rm::subgoal_sets;

/// A block task drawn in 2-D.
#[derive(Clone, Debug)]
pub struct SyntheticTask {
    pub width: usize,
    pub height: usize,
    pub block_size: usize,
    pub colours: Vec<[u8; 3]>,
    /// Top-left pixel of each block at the start and at its goal.
    pub starts: Vec<(f64, f64)>,
    pub goals: Vec<(f64, f64)>,
    /// Ordering constraints `(a, b)`: block `a` is placed before block `b`.
    pub before: Vec<(usize, usize)>,
    /// Frames of rest at the start and after each sub-goal.
    pub dwell: usize,
    /// Frames per arm motion (to the block, carrying it, back to rest).
    pub transit: usize,
    /// Frames the arm holds still at the block while "closing the gripper" (a short
    /// pause that is not a sub-goal).
    pub pause: usize,
    /// Uniform per-pixel noise amplitude (0 for exact, bit-identical dwell frames).
    pub noise: u8,
}

const BACKGROUND: [u8; 3] = [176, 164, 150];
const ARM: [u8; 3] = [50, 52, 58];
const COLOURS: [[u8; 3]; 4] = [[200, 40, 40], [40, 170, 60], [40, 70, 200], [220, 200, 40]];
const REST: (f64, f64) = (56.0, 8.0);

/// One rendered demonstration.
#[derive(Clone, Debug)]
pub struct SyntheticDemo {
    /// RGB frames (H, W, 3), rows top-down.
    pub frames: Vec<Array3<u8>>,
    /// Bit `g` set when sub-goal `g` is achieved at that frame.
    pub achieved: Vec<u32>,
    /// Whether the arm is at rest at that frame.
    pub resting: Vec<bool>,
}

impl SyntheticTask {
    fn base(
        n: usize,
        starts: Vec<(f64, f64)>,
        goals: Vec<(f64, f64)>,
        before: Vec<(usize, usize)>,
    ) -> Self {
        SyntheticTask {
            width: 64,
            height: 64,
            block_size: 8,
            colours: COLOURS[..n].to_vec(),
            starts,
            goals,
            before,
            dwell: 30,
            transit: 12,
            pause: 0,
            noise: 0,
        }
    }

    /// Stack-n: a tower at one spot, in block order (n = 2 or 3 gives Stack-2, Stack-3).
    pub fn stack(n: usize) -> Self {
        let n = n.clamp(1, 4);
        let starts = (0..n).map(|i| (4.0 + 10.0 * i as f64, 48.0)).collect();
        let goals = (0..n).map(|i| (44.0, 48.0 - 8.0 * i as f64)).collect();
        Self::base(n, starts, goals, (1..n).map(|i| (i - 1, i)).collect())
    }

    /// Place-n: each block to its own spot, in any order.
    pub fn place(n: usize) -> Self {
        let n = n.clamp(1, 4);
        let starts = (0..n).map(|i| (4.0 + 12.0 * i as f64, 48.0)).collect();
        let goals = (0..n).map(|i| (4.0 + 16.0 * i as f64, 24.0)).collect();
        Self::base(n, starts, goals, vec![])
    }

    /// Pyramid-3: two base blocks in either order, then the top block.
    pub fn pyramid3() -> Self {
        let starts = vec![(4.0, 48.0), (14.0, 48.0), (24.0, 48.0)];
        let goals = vec![(36.0, 48.0), (44.0, 48.0), (40.0, 40.0)];
        Self::base(3, starts, goals, vec![(0, 2), (1, 2)])
    }

    /// Every sub-goal order the partial order allows (the demo set of the tasks issue).
    pub fn orders(&self) -> Vec<Vec<usize>> {
        rmi::task::linear_extensions(self.colours.len(), &self.before)
    }

    /// The ground-truth state index (in `rmi::rm::RewardMachine::from_subgoal_order`'s
    /// order) of each achieved-sub-goal bit pattern, `None` if the pattern is unreachable.
    pub fn state_of(&self, achieved: u32) -> Option<usize> {
        let sets = subgoal_sets(self.colours.len(), &self.before).ok()?;
        sets.iter()
            .position(|s| s.iter().map(|&g| 1u32 << g).sum::<u32>() == achieved)
    }

    /// Renders the demonstration that achieves the sub-goals in `order`.
    pub fn render(&self, order: &[usize], seed: u64) -> SyntheticDemo {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut pos: Vec<(f64, f64)> = self.starts.clone();
        let mut demo = SyntheticDemo {
            frames: Vec::new(),
            achieved: Vec::new(),
            resting: Vec::new(),
        };
        let mut achieved = 0u32;
        let bs = self.block_size as f64;
        let mut emit = |demo: &mut SyntheticDemo,
                        pos: &[(f64, f64)],
                        arm: (f64, f64),
                        carried: Option<usize>,
                        achieved: u32,
                        rest: bool| {
            demo.frames.push(self.draw(pos, arm, carried, &mut rng));
            demo.achieved.push(achieved);
            demo.resting.push(rest);
        };
        for _ in 0..self.dwell {
            emit(&mut demo, &pos, REST, None, achieved, true);
        }
        for &g in order {
            let grip = |p: (f64, f64)| (p.0 + bs / 2.0, p.1);
            let lerp = |a: (f64, f64), b: (f64, f64), t: f64| {
                (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t)
            };
            let (from, to) = (pos[g], self.goals[g]);
            for i in 1..=self.transit {
                let t = i as f64 / self.transit as f64;
                emit(
                    &mut demo,
                    &pos,
                    lerp(REST, grip(from), t),
                    None,
                    achieved,
                    false,
                );
            }
            for _ in 0..self.pause {
                emit(&mut demo, &pos, grip(from), None, achieved, false);
            }
            for i in 1..=self.transit {
                let t = i as f64 / self.transit as f64;
                pos[g] = lerp(from, to, t);
                let now = if i == self.transit {
                    achieved | (1 << g)
                } else {
                    achieved
                };
                emit(&mut demo, &pos, grip(pos[g]), Some(g), now, false);
            }
            achieved |= 1 << g;
            for i in 1..=self.transit {
                let t = i as f64 / self.transit as f64;
                emit(
                    &mut demo,
                    &pos,
                    lerp(grip(to), REST, t),
                    None,
                    achieved,
                    i == self.transit,
                );
            }
            for _ in 0..self.dwell {
                emit(&mut demo, &pos, REST, None, achieved, true);
            }
        }
        demo
    }

    fn draw(
        &self,
        pos: &[(f64, f64)],
        arm: (f64, f64),
        carried: Option<usize>,
        rng: &mut ChaCha8Rng,
    ) -> Array3<u8> {
        let (w, h) = (self.width, self.height);
        let mut img = Array3::<u8>::zeros((h, w, 3));
        for r in 0..h {
            for c in 0..w {
                for k in 0..3 {
                    img[[r, c, k]] = BACKGROUND[k];
                }
            }
        }
        let mut rect = |x0: f64, y0: f64, rw: f64, rh: f64, colour: [u8; 3]| {
            let (c0, r0) = (x0.round().max(0.0) as usize, y0.round().max(0.0) as usize);
            let (c1, r1) = (
                ((x0 + rw).round().max(0.0) as usize).min(w),
                ((y0 + rh).round().max(0.0) as usize).min(h),
            );
            for r in r0..r1 {
                for c in c0..c1 {
                    for k in 0..3 {
                        img[[r, c, k]] = colour[k];
                    }
                }
            }
        };
        let bs = self.block_size as f64;
        for (i, p) in pos.iter().enumerate() {
            if Some(i) != carried {
                rect(p.0, p.1, bs, bs, self.colours[i]);
            }
        }
        if let Some(i) = carried {
            rect(pos[i].0, pos[i].1, bs, bs, self.colours[i]);
        }
        // The arm: a bar from the top edge to the gripper, and the gripper above the tip.
        rect(arm.0 - 2.0, 0.0, 4.0, arm.1 - 2.0, ARM);
        rect(arm.0 - 5.0, arm.1 - 3.0, 10.0, 3.0, ARM);
        if self.noise > 0 {
            let a = i16::from(self.noise);
            img.mapv_inplace(|v| (i16::from(v) + rng.random_range(-a..=a)).clamp(0, 255) as u8);
        }
        img
    }
}

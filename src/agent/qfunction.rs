//! The Q-functions of one RM state: a pick and a place fully-convolutional Q-network, their training steps on windows, and the batch-1 networks that act and give TD targets; the `QFunction` trait an update round trains through.
//!
//! How the two-part action's value is formed: both heads regress the same TD target `y` at
//! their executed pixel, `Q_pick^u(s, a_pick) <- y` and `Q_place^u(s, g, a_place) <- y`, where
//! `g` is the goal image the place was chosen for (and, pick-conditioned, `p` what the pick
//! took: `Q_place^u(s, g, p, a_place)`); the place head only on transitions whose
//! pick grasped a block (after a failed grasp no place happened, so `y` says nothing of it).
//! The value of a state is the best pick,
//! `V^u(s) = max over masked pixels of Q_pick^u(s, .)` (the pick is chosen first and its
//! value already accounts for the best place that follows it).
use std::path::Path;

use ndarray::{Array3, ArrayView3};

use super::mask::ActionMask;
use crate::nn::graph::ParamValue;
use crate::nn::qnet::{q_map, QNetConfig, QNetwork, WindowedTrainer, GOAL, IMAGE, PICK};
use crate::nn::runtime::{Model, SessionOptions};
use crate::Result;

/// `y = r + gamma * V^{u'}(s')`, with nothing bootstrapped past termination (a goal state of
/// the RM). Truncation by the time limit is not termination: its transitions bootstrap.
/// `next_value` is `V^{u'}(s')` of the next RM state's network (cross-state bootstrapping).
pub fn td_target(reward: f64, gamma: f64, terminated: bool, next_value: f64) -> f64 {
    if terminated {
        reward
    } else {
        reward + gamma * next_value
    }
}

/// The range of returns the shaped RM can pay from each state, `[lo(u), hi(u)]`, for
/// clipping bootstrapped values. With potential-based shaping (eq. 6-7) a return telescopes:
/// `G = sum_t gamma^t delta_r'(u_t, u_t+1) + gamma^T Psi(u_T) - Psi(u)`, `Psi(u) = gamma^d(u)`.
/// When the only positive sparse rewards are paid on entering a (terminal) goal state, at
/// most one `R <= R_max` is collected, at a step `T - 1 >= d(u) - 1`, and then
/// `G = gamma^(T-1) R + gamma^T - gamma^d(u) <= gamma^(d(u) - 1) R_max`: the shortest path is the
/// best return, `hi(u)`. Never reaching a goal gives `G >= -Psi(u)` (negative sparse rewards
/// lower it by at most `|r'_min| / (1 - gamma)`): `lo(u)`. A state with no path to a goal has
/// `hi = 0`; a machine paying positive rewards elsewhere has no finite `hi` here.
///
/// Why clip: `V(s')` maximises a pixel-wise map over thousands of pixels, most of them never
/// tried, and its overestimate feeds every target; on Stack-2 unclipped values drifted to 7-9
/// against true values of at most 1. The bound must be tight: a loose one (`R_max + 1 -
/// Psi(u)`, tried first) binds everywhere and gives a failed pick the target of a good one.
pub fn value_bounds(rm: &crate::rm::RewardMachine, gamma: f64) -> crate::Result<Vec<(f64, f64)>> {
    let psi = rm.potentials(gamma)?;
    let (mut goal_max, mut other_max, mut min) = (0.0f64, 0.0f64, 0.0f64);
    for (_, v, t) in rm.transitions() {
        min = min.min(t.reward);
        if rm.is_goal(v) {
            goal_max = goal_max.max(t.reward);
        } else {
            other_max = other_max.max(t.reward);
        }
    }
    let neg = if min < 0.0 {
        min / (1.0 - gamma).max(1e-9)
    } else {
        0.0
    };
    Ok(rm
        .goal_distances()
        .iter()
        .zip(&psi)
        .map(|(d, &p)| {
            let hi = match d {
                _ if other_max > 0.0 => f64::INFINITY,
                Some(d) if *d >= 1 => gamma.powi(*d as i32 - 1) * goal_max,
                Some(_) => 0.0, // a goal state: nothing follows it
                None => 0.0,
            };
            (neg - p, hi)
        })
        .collect())
}

/// The pick and place Q-networks of one non-terminal RM state.
pub struct StateQ {
    /// The frame networks at the training batch size (the windowed trainers' reference
    /// shapes; their parameter values are not kept current, the trainers' are).
    pick: QNetwork,
    place: QNetwork,
    pick_trainer: WindowedTrainer,
    place_trainer: WindowedTrainer,
    /// The acting networks (batch 1 pick, batch `candidates` place) with the parameters of
    /// the last [`StateQ::refresh`], and their sessions. They are also the target network:
    /// TD targets use them, so targets come from the parameters as they were before the
    /// current round of updates.
    pick_act: QNetwork,
    place_act: QNetwork,
    pick_model: Model,
    place_model: Model,
    /// The target pick network: the acting pick network as it was at the last
    /// [`StateQ::sync_target`] (double DQN evaluates the online argmax with it).
    pick_target: QNetwork,
    target_model: Model,
    candidates: usize,
    opts: SessionOptions,
}

impl std::fmt::Debug for StateQ {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StateQ")
            .field("candidates", &self.candidates)
            .finish()
    }
}

/// A pixel as (row, column).
pub type Pixel = (usize, usize);

/// Half the side (pixels, Chebyshev) of the square around a pick that closed on nothing
/// that the next greedy pick in the same scene leaves out: about 1.6 cm on the table, a
/// third of a block, so the next pick is not the same bare spot's neighbour.
pub const AVOID_RADIUS: usize = 6;

/// Picks the keep-paths rule weighs ([`StateQ::greedy_among`]): the best of the pick map,
/// one place-network pass each.
pub const PATH_PEAKS: usize = 6;

/// Least distance (pixels, Chebyshev) between two of those picks: about 2.7 cm on the table,
/// half a block, so the picks spread over the blocks instead of one block's top.
pub const PEAK_SPACING: usize = 10;

/// A head's optimiser state for a checkpoint: named tensors and the step count of each head.
pub type HeadStates = (Vec<(String, ParamValue)>, [u64; 2]);

/// Summed losses and step counts of a round of updates.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Losses {
    pub pick: f64,
    pub place: f64,
    pub pick_steps: usize,
    pub place_steps: usize,
}

/// What an update round needs of a state's Q-function: its maps, its value for a TD
/// target, and one Adam step of each head.
pub trait QFunction {
    /// The pick Q map of `frame`, row-major (H, W).
    fn pick_q(&mut self, frame: ArrayView3<'_, u8>) -> Result<Vec<f32>>;
    /// The place Q maps of `frame` after a pick at `pick`, one per goal image.
    fn place_q(
        &mut self,
        frame: ArrayView3<'_, u8>,
        goals: &[&Array3<u8>],
        pick: Pixel,
    ) -> Result<Vec<Vec<f32>>>;
    /// `V^u(s)` for a TD target.
    fn value(&mut self, frame: ArrayView3<'_, u8>, mask: &ActionMask) -> Result<f32>;
    /// One step of the pick head towards `targets` at the pixels `picks`; the loss.
    fn update_pick(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
        picks: &[Pixel],
        targets: &[f32],
    ) -> Result<f32>;
    /// One step of the place head towards `targets` at the pixels `places`; the loss.
    fn update_place(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
        goals: &[ArrayView3<'_, u8>],
        picks: &[Pixel],
        places: &[Pixel],
        targets: &[f32],
    ) -> Result<f32>;
}

impl QFunction for StateQ {
    /// The pick Q map of `frame`, row-major (H, W).
    fn pick_q(&mut self, frame: ArrayView3<'_, u8>) -> Result<Vec<f32>> {
        let x = self.pick_act.frames_tensor(IMAGE, &[frame])?;
        let out = self.pick_model.run(vec![(IMAGE.to_string(), &x)])?;
        Ok(q_map(&out)?.1)
    }

    /// The place Q maps of `frame` after a pick at `pick` for each goal candidate image, one
    /// batched forward pass.
    fn place_q(
        &mut self,
        frame: ArrayView3<'_, u8>,
        goals: &[&Array3<u8>],
        pick: Pixel,
    ) -> Result<Vec<Vec<f32>>> {
        if goals.len() != self.candidates {
            return Err(crate::Error::Usage(format!(
                "{} goal images for a place network of {} candidates",
                goals.len(),
                self.candidates
            )));
        }
        let frames = vec![frame; self.candidates];
        let gv: Vec<ArrayView3<'_, u8>> = goals.iter().map(|g| g.view()).collect();
        let x = self.place_act.frames_tensor(IMAGE, &frames)?;
        let g = self.place_act.frames_tensor(GOAL, &gv)?;
        let p = match self.place_act.takes_picks() {
            true => Some(
                self.place_act
                    .picks_tensor(&frames, &vec![pick; self.candidates])?,
            ),
            false => None,
        };
        let mut inputs = vec![(IMAGE.to_string(), &x), (GOAL.to_string(), &g)];
        if let Some(p) = &p {
            inputs.push((PICK.to_string(), p));
        }
        let out = self.place_model.run(inputs)?;
        let (_, q) = q_map(&out)?;
        let n = q.len() / self.candidates;
        Ok(q.chunks(n).map(|c| c.to_vec()).collect())
    }

    /// `V^u(s)` for a TD target, as double DQN forms it: the online (acting) pick network
    /// chooses the best masked pixel, the target network values it (one forward pass each).
    /// Evaluating the maximum of one noisy map over thousands of pixels with that same map
    /// overestimates it, and the overestimate feeds back through every target.
    fn value(&mut self, frame: ArrayView3<'_, u8>, mask: &ActionMask) -> Result<f32> {
        let ((r, c), _) = mask.argmax(&self.pick_q(frame)?);
        let x = self.pick_target.frames_tensor(IMAGE, &[frame])?;
        let out = self.target_model.run(vec![(IMAGE.to_string(), &x)])?;
        let (_, q) = q_map(&out)?;
        Ok(q[r * mask.shape().1 + c])
    }

    /// One Adam step of the pick head: frames, executed pick pixels (row, col), TD targets.
    fn update_pick(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
        picks: &[Pixel],
        targets: &[f32],
    ) -> Result<f32> {
        Ok(self
            .pick_trainer
            .step(&self.pick, frames, None, None, picks, targets)?)
    }

    /// One Adam step of the place head: frames, the goal images of the candidates the
    /// places were chosen for, the executed pick and place pixels (row, col), TD targets.
    fn update_place(
        &mut self,
        frames: &[ArrayView3<'_, u8>],
        goals: &[ArrayView3<'_, u8>],
        picks: &[Pixel],
        places: &[Pixel],
        targets: &[f32],
    ) -> Result<f32> {
        let picks = self.place.takes_picks().then_some(picks);
        Ok(self
            .place_trainer
            .step(&self.place, frames, Some(goals), picks, places, targets)?)
    }
}

impl StateQ {
    /// Builds the two networks (the backbone's pretrained trunk unless `cfg.pretrained` is
    /// off; `weights` overrides its file) for a state with `candidates` goal candidates.
    pub fn new(
        cfg: &QNetConfig,
        weights: Option<&Path>,
        candidates: usize,
        lr: f32,
        opts: &SessionOptions,
    ) -> Result<Self> {
        let pick = QNetwork::new(
            QNetConfig {
                place: false,
                ..cfg.clone()
            },
            weights,
        )?;
        let place = QNetwork::new(
            QNetConfig {
                place: true,
                seed: cfg.seed ^ 0x9_1ace,
                ..cfg.clone()
            },
            weights,
        )?;
        let pick_trainer = pick.windowed_trainer(lr, opts)?;
        let place_trainer = place.windowed_trainer(lr, opts)?;
        let pick_act = pick.resized(cfg.height, cfg.width, 1)?;
        let place_act = place.resized(cfg.height, cfg.width, candidates.max(1))?;
        let pick_model = pick_act.forward_model(opts)?;
        let place_model = place_act.forward_model(opts)?;
        let pick_target = pick.resized(cfg.height, cfg.width, 1)?;
        let target_model = pick_target.forward_model(opts)?;
        Ok(StateQ {
            pick,
            place,
            pick_trainer,
            place_trainer,
            pick_act,
            place_act,
            pick_model,
            place_model,
            pick_target,
            target_model,
            candidates: candidates.max(1),
            opts: opts.clone(),
        })
    }

    /// Number of goal candidates of the place network.
    pub fn candidates(&self) -> usize {
        self.candidates
    }

    /// Copies the trained parameters into the acting (and target) networks.
    pub fn refresh(&mut self) -> Result<()> {
        self.pick_trainer
            .trainer()
            .write_back(self.pick_act.graph_mut())?;
        self.place_trainer
            .trainer()
            .write_back(self.place_act.graph_mut())?;
        self.pick_model = self.pick_act.forward_model(&self.opts)?;
        self.place_model = self.place_act.forward_model(&self.opts)?;
        Ok(())
    }

    /// The target network takes the acting network's current parameters.
    pub fn sync_target(&mut self) -> Result<()> {
        self.pick_target.copy_params_from(self.pick_act.graph())?;
        self.target_model = self.pick_target.forward_model(&self.opts)?;
        Ok(())
    }

    /// The target network's parameters (for a checkpoint).
    pub fn target_params(&self) -> Vec<(String, ParamValue)> {
        let g = self.pick_target.graph();
        g.params()
            .iter()
            .filter_map(|&p| g.value(p).map(|v| (g.name(p).to_string(), v.clone())))
            .collect()
    }

    /// Restores [`StateQ::target_params`].
    pub fn set_target_params(
        &mut self,
        tensors: &std::collections::HashMap<String, ParamValue>,
    ) -> Result<()> {
        let g = self.pick_target.graph_mut();
        for p in g.params().to_vec() {
            let name = g.name(p).to_string();
            let v = tensors.get(&name).ok_or_else(|| {
                crate::Error::Usage(format!(
                    "the checkpoint has no target-network tensor {name}: it was written for another network"
                ))
            })?;
            g.set_value(p, v.clone())?;
        }
        self.target_model = self.pick_target.forward_model(&self.opts)?;
        Ok(())
    }

    /// The greedy action: the best masked pick pixel, then, for that pick, the best place
    /// pixel over every candidate (two forward passes, the second batched over the
    /// candidates). Returns `((pick row, col), (place row, col), candidate)`.
    pub fn greedy(
        &mut self,
        frame: ArrayView3<'_, u8>,
        goals: &[&Array3<u8>],
        mask: &ActionMask,
    ) -> Result<(Pixel, Pixel, usize)> {
        self.greedy_avoiding(frame, goals, mask, &[])
    }

    /// As [`StateQ::greedy`], the pick leaving out the pixels within [`AVOID_RADIUS`] of
    /// the picks in `avoid` (picks that closed on nothing in this scene).
    pub fn greedy_avoiding(
        &mut self,
        frame: ArrayView3<'_, u8>,
        goals: &[&Array3<u8>],
        mask: &ActionMask,
        avoid: &[Pixel],
    ) -> Result<(Pixel, Pixel, usize)> {
        let (pick, _) = mask.argmax_avoiding(&self.pick_q(frame)?, avoid, AVOID_RADIUS);
        let mut best: Option<(Pixel, f32, usize)> = None;
        for (k, q) in self.place_q(frame, goals, pick)?.iter().enumerate() {
            let (px, v) = mask.argmax(q);
            if best.is_none_or(|b| v > b.1) {
                best = Some((px, v, k));
            }
        }
        let best = best.expect("at least one candidate");
        Ok((pick, best.0, best.2))
    }

    /// The best action toward one of the goal candidates in `open` (indices into `goals`):
    /// over the [`PATH_PEAKS`] best picks of the pick map, at least [`PEAK_SPACING`] apart
    /// and away from the picks in `avoid`, the pick, place and candidate of the highest place
    /// value, a candidate outside `open` never chosen. How the keep-paths rule reaches
    /// another outgoing transition of the state: the pick network's argmax serves the
    /// transition that failed, the place network ranks what each other pick serves.
    pub fn greedy_among(
        &mut self,
        frame: ArrayView3<'_, u8>,
        goals: &[&Array3<u8>],
        mask: &ActionMask,
        avoid: &[Pixel],
        open: &[usize],
    ) -> Result<(Pixel, Pixel, usize)> {
        let pick_q = self.pick_q(frame)?;
        let near = |p: Pixel| super::mask::within(p, avoid, AVOID_RADIUS);
        let mut picks: Vec<Pixel> = mask
            .violators(
                &pick_q,
                |_, _| Some(f32::NEG_INFINITY),
                PEAK_SPACING,
                2 * PATH_PEAKS,
            )
            .into_iter()
            .filter(|&p| !near(p))
            .take(PATH_PEAKS)
            .collect();
        if picks.is_empty() {
            picks.push(mask.argmax_avoiding(&pick_q, avoid, AVOID_RADIUS).0);
        }
        let mut best: Option<(Pixel, Pixel, f32, usize)> = None;
        for pick in picks {
            for (k, q) in self.place_q(frame, goals, pick)?.iter().enumerate() {
                if !open.contains(&k) {
                    continue;
                }
                let (px, v) = mask.argmax(q);
                if best.is_none_or(|b| v > b.2) {
                    best = Some((pick, px, v, k));
                }
            }
        }
        let (pick, place, _, k) = best.ok_or_else(|| {
            crate::Error::Usage(format!(
                "no open goal candidate among {open:?} of {} candidates",
                goals.len()
            ))
        })?;
        Ok((pick, place, k))
    }

    /// The optimiser state of both heads (tensors prefixed `pick.` / `place.`) and their
    /// step counts.
    pub fn export_state(&self) -> Result<HeadStates> {
        let (mut a, sa) = self.pick_trainer.trainer().export_state()?;
        let (b, sb) = self.place_trainer.trainer().export_state()?;
        for (k, _) in a.iter_mut() {
            *k = format!("pick.{k}");
        }
        a.extend(b.into_iter().map(|(k, v)| (format!("place.{k}"), v)));
        Ok((a, [sa, sb]))
    }

    /// Restores [`StateQ::export_state`]'s tensors (`take` removes a prefixed tensor from the
    /// checkpoint) and refreshes the acting networks.
    pub fn import_state(
        &mut self,
        tensors: &mut std::collections::HashMap<String, ParamValue>,
        prefix: &str,
        steps: [u64; 2],
    ) -> Result<()> {
        for (head, steps) in [("pick", steps[0]), ("place", steps[1])] {
            let p = format!("{prefix}{head}.");
            let keys: Vec<String> = tensors
                .keys()
                .filter(|k| k.starts_with(&p))
                .cloned()
                .collect();
            let mut mine = std::collections::HashMap::new();
            for k in keys {
                let v = tensors.remove(&k).expect("listed key");
                mine.insert(k[p.len()..].to_string(), v);
            }
            let tr = if head == "pick" {
                &mut self.pick_trainer
            } else {
                &mut self.place_trainer
            };
            tr.trainer_mut().import_state(&mine, steps)?;
        }
        self.refresh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn value_bounds_follow_the_potentials() {
        use crate::rm::{Guard, PropositionId, RewardMachine, State, StateId};
        let st = |n: &str| State {
            name: n.into(),
            proposition: None,
            prototype: None,
        };
        let mut rm = RewardMachine::new(st("u0"));
        let p = rm.add_proposition("p");
        let q = rm.add_proposition("q");
        let u1 = rm.add_state(st("u1")).unwrap();
        let u2 = rm.add_state(st("u2")).unwrap();
        rm.add_transition(StateId(0), u1, Guard::proposition(p), 0.0)
            .unwrap();
        rm.add_transition(u1, u2, Guard::proposition(q), 1.0)
            .unwrap();
        rm.add_goal(u2).unwrap();
        let mut rm = rm.with_shaping(0.9).unwrap();
        let b = value_bounds(&rm, 0.9).unwrap();
        // Psi = 0.81, 0.9, 1; the best returns are the shortest paths': 0.9 from u0, 1 from u1.
        assert!(
            (b[0].0 + 0.81).abs() < 1e-12 && (b[0].1 - 0.9).abs() < 1e-12,
            "{b:?}"
        );
        assert!(
            (b[1].0 + 0.9).abs() < 1e-12 && (b[1].1 - 1.0).abs() < 1e-12,
            "{b:?}"
        );
        // They are the returns of the shaped rewards along the shortest path.
        let r01 = rm.step(StateId(0), &[p]).unwrap().reward;
        let r12 = rm.step(u1, &[q]).unwrap().reward;
        assert!((r01 + 0.9 * r12 - b[0].1).abs() < 1e-12 && (r12 - b[1].1).abs() < 1e-12);
        // A positive reward that does not enter a goal leaves no finite upper bound.
        rm.add_transition(u1, StateId(0), Guard::proposition(PropositionId(0)), 0.5)
            .unwrap();
        assert!(value_bounds(&rm, 0.9).unwrap()[0].1.is_infinite());
    }

    #[test]
    fn td_target_bootstraps_except_past_termination() {
        // Termination: the reward alone.
        assert_eq!(td_target(1.0, 0.9, true, 5.0), 1.0);
        // Not terminated (a plain step, or a truncated one): r + gamma V(s').
        assert!((td_target(-0.081, 0.9, false, 0.9) - (-0.081 + 0.81)).abs() < 1e-12);
        assert!((td_target(0.0, 0.9, false, -1.0) + 0.9).abs() < 1e-12);
    }
}

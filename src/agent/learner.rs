//! The learner: an update round's losses over the replay buffers, the TD targets of eq. 2 (cross-state bootstrapping, double DQN) and DQfD's large-margin samples, for any Q-function (the networks, or a fake in tests).
use std::sync::Arc;
use std::time::Instant;

use ndarray::{Array3, ArrayView3};
use rand_chacha::ChaCha8Rng;

use super::policy::{row_col, Shown};
use super::qfunction::{td_target, Losses, QFunction};
use super::replay::{FrameId, ReplayBuffer, Transition};
use crate::rm::StateId;
use crate::{Error, Result};

/// The settings of the losses and the time they took.
#[derive(Debug, Clone)]
pub struct Learner {
    /// The RM's discount.
    pub gamma: f64,
    pub batch: usize,
    /// The margin `l` of DQfD's large-margin loss (0: off).
    pub demo_margin: f32,
    /// The range of returns from each state ([`super::qfunction::value_bounds`]):
    /// bootstrapped values are clipped to it.
    pub bounds: Vec<(f64, f64)>,
    pub timing: UpdateTiming,
}

pub fn check_loss(u: usize, head: &str, l: f32) -> Result<()> {
    if l.is_finite() {
        return Ok(());
    }
    Err(Error::Usage(format!(
        "the TD loss of state u{u}'s {head} network is {l}: training diverged; lower --lr"
    )))
}

/// The distance (Chebyshev, pixels) from a demonstrated action beyond which the large
/// margin is whole: [`margin`] grows linearly up to it (a pixel is about 2.7 mm on the table,
/// a block's top face about 18 pixels wide in a 256-pixel top image).
pub const MARGIN_RADIUS: usize = 4;

/// The most large-margin samples one demonstration frame gives per batch.
pub const MARGIN_SAMPLES: usize = 8;

/// The least distance (Chebyshev, pixels) between the margin samples of one frame.
pub const MARGIN_SPACING: usize = 2;

/// DQfD's margin `l(a_E, a)` for pixel actions: 0 at the demonstrated pixel, `l * d / R`
/// at Chebyshev distance `d` up to `R` = [`MARGIN_RADIUS`], `l` beyond. Graded rather than
/// DQfD's constant `l` for every other action because neighbouring pixels are nearly the same
/// action: a constant margin one pixel away would ask a smooth map for a step it cannot
/// make, and none within a radius would leave the greedy action anywhere in it (placements
/// up to a centimetre off).
pub fn margin(l: f32, demo: (usize, usize), a: (usize, usize)) -> f32 {
    let d = demo.0.abs_diff(a.0).max(demo.1.abs_diff(a.1));
    l * (d.min(MARGIN_RADIUS) as f32 / MARGIN_RADIUS as f32)
}

/// Per round: (state, head, frame, candidate, pick, demonstrated pixel) -> (`Q(s, a_E)`,
/// violators).
type MarginMaps = std::collections::HashMap<
    (usize, bool, FrameId, usize, (usize, usize), (usize, usize)),
    (f32, Vec<Violator>),
>;

/// A margin violator: its candidate (always the demonstration's own for the pick head) and
/// pixel.
type Violator = (usize, (usize, usize));

/// One sample of an update batch.
struct Sample {
    frame: Arc<Array3<u8>>,
    /// The goal candidate (place head).
    goal: usize,
    /// The executed pick (what a pick-conditioned place head sees).
    pick: (usize, usize),
    px: (usize, usize),
    y: f32,
}

/// Where the update rounds' time went, summed over the run (for `rmi bench train`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateTiming {
    /// Computing TD targets: `V^{u'}(s')` of next frames not yet cached this round.
    pub targets_s: f64,
    /// Values computed for targets (two forward passes each, double DQN).
    pub target_values: usize,
    /// Finding the large-margin samples of demonstration frames.
    pub margin_s: f64,
    /// Q maps computed for margins (one forward pass each, batched over candidates).
    pub margin_maps: usize,
    /// The windowed Adam steps themselves.
    pub steps_s: f64,
    /// Adam steps taken.
    pub steps: usize,
}

impl Learner {
    /// TD targets of a batch (eq. 2 with cross-state bootstrapping): `V^{u'}(s')` from the
    /// networks of each transition's own next RM state (double DQN), clipped to the returns
    /// the RM can pay from `u'` ([`value_bounds`]), cached per round.
    fn targets<Q: QFunction>(
        &mut self,
        qs: &mut [Option<Q>],
        shown: &Shown<'_>,
        batch: &[Transition],
        cache: &mut std::collections::HashMap<(usize, FrameId), f32>,
    ) -> Result<Vec<f32>> {
        let mut targets = Vec::with_capacity(batch.len());
        for t in batch {
            let v = if t.terminated {
                0.0
            } else {
                let key = (t.next_state.0, t.next.id);
                match cache.get(&key) {
                    Some(&v) => v,
                    None => {
                        let q = qs[t.next_state.0].as_mut().ok_or_else(|| {
                            Error::Usage(format!(
                                "a transition into u{} is not terminal but u{} has no Q-function",
                                t.next_state.0, t.next_state.0
                            ))
                        })?;
                        let v = q.value(t.next.rgb.view(), shown.mask)?;
                        self.timing.target_values += 1;
                        cache.insert(key, v);
                        v
                    }
                }
            };
            let (lo, hi) = self.bounds[t.next_state.0];
            let v = (v as f64).clamp(lo, hi);
            targets.push(td_target(t.reward, self.gamma, t.terminated, v) as f32);
        }
        Ok(targets)
    }

    /// The large-margin samples of DQfD (Hester et al. 2018) for a batch: on each
    /// demonstration frame of the batch, the acting network's masked pixels `a != a_E` that
    /// violate the margin, `Q(s, a) + l(a_E, a) > Q(s, a_E)` ([`margin`], `l` =
    /// `--demo-margin`), best first and each more than [`MARGIN_SPACING`] from the ones
    /// before: the k-th occurrence of a demonstration in the batch gives a sample that
    /// regresses its k-th violator to `Q(s, a_E) - l(a_E, a)`, the subgradient of
    /// `max_a [Q(s, a) + l(a_E, a)] - Q(s, a_E)` there, through the same one-pixel loss. Each
    /// replaces one of the batch's agent samples (in a demonstrations-only batch of
    /// pre-training, one of its second half). The TD loss alone only lowers pixels the agent
    /// has tried; this lowers, on the frames a demonstrator showed, whatever pixels the
    /// network wrongly prefers.
    ///
    /// The place head's actions are (goal candidate, pixel) pairs, so its violators come from
    /// every candidate's map after the demonstrated pick: the greedy place maximises over
    /// candidates too, and the margin of DQfD is over the whole action set. A pixel of
    /// another candidate's map is the same physical place as on the demonstration's, so its
    /// margin is graded by the pixel distance alone. Without this a candidate never shown
    /// after a pick (Place-2: the first block's goal after the second block's pick) is never
    /// lowered there, and the greedy place sends the block to the other block's goal.
    #[allow(clippy::too_many_arguments)]
    fn apply_margin<Q: QFunction>(
        &mut self,
        qs: &mut [Option<Q>],
        shown: &Shown<'_>,
        u: usize,
        place: bool,
        batch: &[Transition],
        samples: &mut [Sample],
        maps: &mut MarginMaps,
    ) -> Result<()> {
        let l = self.demo_margin;
        if l <= 0.0 {
            return Ok(());
        }
        // The samples a margin sample may replace (taken from the back) and the
        // demonstration samples that give them.
        let agent: Vec<usize> = (0..batch.len()).filter(|&k| !batch[k].demo).collect();
        let mut slots: Vec<usize> = if agent.is_empty() {
            (batch.len() / 2..batch.len()).collect()
        } else {
            agent
        };
        let sources: Vec<usize> = (0..batch.len())
            .filter(|&k| batch[k].demo && !slots.contains(&k))
            .collect();
        let goals = shown.goals_of(StateId(u));
        let mut seen: std::collections::HashMap<_, usize> = std::collections::HashMap::new();
        for i in sources {
            let t = &batch[i];
            if slots.is_empty() {
                break;
            }
            // The acting networks do not change within a round: one list of violators per
            // demonstration frame, head, candidate and demonstrated pixel.
            let (er, ec) = samples[i].px;
            let pick = row_col(t.action.pick);
            let key = (u, place, t.s.id, t.goal, pick, (er, ec));
            if let std::collections::hash_map::Entry::Vacant(slot) = maps.entry(key) {
                let q = qs[u].as_mut().expect("a non-goal state");
                let own = t.goal.min(goals.len() - 1);
                let all: Vec<Vec<f32>> = if place {
                    let g: Vec<&Array3<u8>> = goals.iter().map(|g| g.as_ref()).collect();
                    q.place_q(t.s.rgb.view(), &g, pick)?
                } else {
                    vec![q.pick_q(t.s.rgb.view())?]
                };
                self.timing.margin_maps += 1;
                let w = shown.mask.shape().1;
                let mine = if place { own } else { 0 };
                let demo_q = all[mine][er * w + ec];
                let e = (er, ec);
                // Per map, its violators; then the worst over all maps, by how far each
                // exceeds its floor.
                let mut vs: Vec<(f32, Violator)> = Vec::new();
                for (k, map) in all.iter().enumerate() {
                    let floor = |r: usize, c: usize| {
                        ((k, (r, c)) != (mine, e)).then(|| demo_q - margin(l, e, (r, c)))
                    };
                    for px in shown
                        .mask
                        .violators(map, floor, MARGIN_SPACING, MARGIN_SAMPLES)
                    {
                        let excess = map[px.0 * w + px.1] - floor(px.0, px.1).unwrap_or(demo_q);
                        vs.push((excess, (if place { k } else { own }, px)));
                    }
                }
                vs.sort_by(|a, b| b.0.total_cmp(&a.0));
                vs.truncate(MARGIN_SAMPLES);
                let vs: Vec<Violator> = vs.into_iter().map(|(_, v)| v).collect();
                tracing::trace!(u, place, demo = ?(er, ec), demo_q, violators = vs.len(), "margin samples");
                slot.insert((demo_q, vs));
            }
            let (demo_q, violators) = &maps[&key];
            let k = seen.entry((t.s.id, t.goal)).or_insert(0);
            if let Some(&(goal, px)) = violators.get(*k) {
                *k += 1;
                let j = slots.pop().expect("checked above");
                samples[j] = Sample {
                    frame: t.s.rgb.clone(),
                    goal,
                    pick,
                    px,
                    y: demo_q - margin(l, (er, ec), px),
                };
            }
        }
        Ok(())
    }

    /// K update steps of the Q-functions of every non-goal state `u` with `states[u]`, from
    /// its own buffer: the pick head on a batch of all its transitions, the place head on a
    /// batch of those whose place was executed, each with its large-margin samples. TD
    /// targets come from the acting networks, which hold the parameters as they were before
    /// this round.
    #[allow(clippy::too_many_arguments)]
    pub fn round<Q: QFunction>(
        &mut self,
        qs: &mut [Option<Q>],
        buffers: &[ReplayBuffer],
        shown: &Shown<'_>,
        rng: &mut ChaCha8Rng,
        steps: usize,
        frac: f64,
        states: &[bool],
    ) -> Result<Losses> {
        let mut total = Losses::default();
        let mut cache = std::collections::HashMap::new();
        let mut maps = MarginMaps::new();
        let n = self.batch;
        for u in 0..qs.len() {
            if !states[u] || qs[u].is_none() || buffers[u].is_empty() {
                continue;
            }
            for _ in 0..steps {
                let picks: Vec<Transition> = buffers[u]
                    .sample(n, frac, rng)
                    .into_iter()
                    .cloned()
                    .collect();
                let places: Vec<Transition> = buffers[u]
                    .sample_where(n, frac, rng, |t| t.place_executed)
                    .into_iter()
                    .cloned()
                    .collect();
                for (place, batch) in [(false, &picks), (true, &places)] {
                    if batch.is_empty() {
                        continue;
                    }
                    let clock = Instant::now();
                    let y = self.targets(qs, shown, batch, &mut cache)?;
                    self.timing.targets_s += clock.elapsed().as_secs_f64();
                    let mut samples: Vec<Sample> = batch
                        .iter()
                        .zip(y)
                        .map(|(t, y)| Sample {
                            frame: t.s.rgb.clone(),
                            goal: t.goal.min(shown.candidates[u].len() - 1),
                            pick: row_col(t.action.pick),
                            px: row_col(if place { t.action.place } else { t.action.pick }),
                            y,
                        })
                        .collect();
                    let clock = Instant::now();
                    self.apply_margin(qs, shown, u, place, batch, &mut samples, &mut maps)?;
                    self.timing.margin_s += clock.elapsed().as_secs_f64();
                    let clock = Instant::now();
                    let frames: Vec<ArrayView3<'_, u8>> =
                        samples.iter().map(|s| s.frame.view()).collect();
                    let px: Vec<(usize, usize)> = samples.iter().map(|s| s.px).collect();
                    let y: Vec<f32> = samples.iter().map(|s| s.y).collect();
                    let goals: Vec<ArrayView3<'_, u8>> = samples
                        .iter()
                        .map(|s| shown.goal_images[shown.candidates[u][s.goal].0].view())
                        .collect();
                    let q = qs[u].as_mut().expect("checked above");
                    if place {
                        let picks: Vec<(usize, usize)> = samples.iter().map(|s| s.pick).collect();
                        let l = q.update_place(&frames, &goals, &picks, &px, &y)?;
                        check_loss(u, "place", l)?;
                        total.place += l as f64;
                        total.place_steps += 1;
                    } else {
                        let l = q.update_pick(&frames, &px, &y)?;
                        check_loss(u, "pick", l)?;
                        total.pick += l as f64;
                        total.pick_steps += 1;
                    }
                    self.timing.steps_s += clock.elapsed().as_secs_f64();
                    self.timing.steps += 1;
                }
            }
        }
        Ok(total)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::mask::ActionMask;
    use crate::agent::qfunction::Pixel;
    use crate::agent::replay::Frame;
    use crate::env::PickPlace;
    use rand::SeedableRng;

    const H: usize = 8;

    /// A Q-function of fixed maps and value that records every update it is asked for.
    #[derive(Default)]
    struct FakeQ {
        pick: Vec<f32>,
        place: Vec<f32>,
        value: f32,
        pick_updates: Vec<(Vec<Pixel>, Vec<f32>)>,
        place_updates: Vec<(Vec<Pixel>, Vec<f32>)>,
    }

    impl FakeQ {
        fn new(value: f32) -> Self {
            FakeQ {
                pick: vec![0.0; H * H],
                place: vec![0.0; H * H],
                value,
                ..FakeQ::default()
            }
        }
    }

    impl QFunction for FakeQ {
        fn pick_q(&mut self, _: ArrayView3<'_, u8>) -> Result<Vec<f32>> {
            Ok(self.pick.clone())
        }
        fn place_q(
            &mut self,
            _: ArrayView3<'_, u8>,
            goals: &[&Array3<u8>],
            _: Pixel,
        ) -> Result<Vec<Vec<f32>>> {
            Ok(vec![self.place.clone(); goals.len()])
        }
        fn value(&mut self, _: ArrayView3<'_, u8>, _: &ActionMask) -> Result<f32> {
            Ok(self.value)
        }
        fn update_pick(
            &mut self,
            _: &[ArrayView3<'_, u8>],
            picks: &[Pixel],
            targets: &[f32],
        ) -> Result<f32> {
            self.pick_updates.push((picks.to_vec(), targets.to_vec()));
            Ok(0.0)
        }
        fn update_place(
            &mut self,
            _: &[ArrayView3<'_, u8>],
            _: &[ArrayView3<'_, u8>],
            _: &[Pixel],
            places: &[Pixel],
            targets: &[f32],
        ) -> Result<f32> {
            self.place_updates.push((places.to_vec(), targets.to_vec()));
            Ok(0.0)
        }
    }

    fn frame(id: usize) -> Frame {
        Frame {
            id: FrameId::Agent(id),
            rgb: Arc::new(Array3::zeros((H, H, 3))),
        }
    }

    /// u0 -> u1 -> u2 (goal): a transition of u0 to u1 picking at `pick` and placing at
    /// `place` (row, col).
    fn transition(
        pick: Pixel,
        place: Pixel,
        reward: f64,
        terminated: bool,
        demo: bool,
    ) -> Transition {
        Transition {
            s: frame(0),
            action: PickPlace {
                pick: [pick.1 as i64, pick.0 as i64],
                place: [place.1 as i64, place.0 as i64],
            },
            goal: 0,
            reward,
            next: frame(1),
            next_state: StateId(1),
            terminated,
            labels: vec![],
            place_executed: true,
            demo,
        }
    }

    struct World {
        goal_images: Vec<Arc<Array3<u8>>>,
        candidates: Vec<Vec<StateId>>,
        mask: ActionMask,
    }

    fn world() -> World {
        World {
            goal_images: (0..3).map(|_| Arc::new(Array3::zeros((H, H, 3)))).collect(),
            candidates: vec![vec![StateId(1)], vec![StateId(2)], vec![]],
            mask: ActionMask::from_fn(H, H, |_, _| true).unwrap(),
        }
    }

    fn learner(batch: usize, demo_margin: f32) -> Learner {
        Learner {
            gamma: 0.9,
            batch,
            demo_margin,
            bounds: vec![(-1.0, 1.0), (-1.0, 0.8), (0.0, 0.0)],
            timing: UpdateTiming::default(),
        }
    }

    fn round(
        l: &mut Learner,
        qs: &mut [Option<FakeQ>],
        buffer: Vec<Transition>,
        frac: f64,
        states: &[bool],
    ) -> Losses {
        let w = world();
        let shown = Shown {
            goal_images: &w.goal_images,
            candidates: &w.candidates,
            mask: &w.mask,
        };
        let mut buffers = vec![ReplayBuffer::new(10); 3];
        for t in buffer {
            buffers[0].push(t);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        l.round(qs, &buffers, &shown, &mut rng, 1, frac, states)
            .unwrap()
    }

    #[test]
    fn td_targets_bootstrap_from_the_next_states_value_clipped_to_its_bounds() {
        let mut qs = vec![Some(FakeQ::new(0.0)), Some(FakeQ::new(5.0)), None];
        let t = transition((2, 2), (5, 5), 0.1, false, false);
        let l = round(
            &mut learner(1, 0.0),
            &mut qs,
            vec![t],
            0.0,
            &[true, true, false],
        );
        assert_eq!(
            (l.pick_steps, l.place_steps),
            (1, 1),
            "u1's buffer is empty"
        );
        let q0 = qs[0].as_ref().unwrap();
        // y = r + gamma * clip(V^{u1}(s'), u1's bounds) = 0.1 + 0.9 * 0.8, not 0.1 + 0.9 * 5.
        let y = 0.1 + 0.9 * 0.8;
        assert_eq!(q0.pick_updates.len(), 1);
        assert_eq!(q0.pick_updates[0].0, vec![(2, 2)]);
        assert!(
            (q0.pick_updates[0].1[0] - y as f32).abs() < 1e-6,
            "{:?}",
            q0.pick_updates
        );
        assert_eq!(q0.place_updates[0].0, vec![(5, 5)]);
        assert!((q0.place_updates[0].1[0] - y as f32).abs() < 1e-6);
        // A terminal transition's target is its reward.
        let mut qs = vec![Some(FakeQ::new(0.0)), Some(FakeQ::new(5.0)), None];
        let t = transition((2, 2), (5, 5), 1.0, true, false);
        round(
            &mut learner(1, 0.0),
            &mut qs,
            vec![t],
            0.0,
            &[true, true, false],
        );
        assert_eq!(qs[0].as_ref().unwrap().pick_updates[0].1, vec![1.0]);
        // A state the round does not train gets no step.
        let mut qs = vec![Some(FakeQ::new(0.0)), Some(FakeQ::new(5.0)), None];
        let t = transition((2, 2), (5, 5), 0.1, false, false);
        let l = round(
            &mut learner(1, 0.0),
            &mut qs,
            vec![t],
            0.0,
            &[false, true, false],
        );
        assert_eq!((l.pick_steps, l.place_steps), (0, 0));
        assert!(qs[0].as_ref().unwrap().pick_updates.is_empty());
    }

    #[test]
    fn a_pixel_preferred_to_the_demonstrated_one_gets_a_large_margin_sample() {
        // The pick map prefers (6, 6) (1.0) to the demonstrated (2, 2) (0.5).
        let mut q = FakeQ::new(0.0);
        q.pick[2 * H + 2] = 0.5;
        q.pick[6 * H + 6] = 1.0;
        // The place map's best pixel is the demonstrated one.
        q.place[5 * H + 5] = 1.0;
        let mut qs = vec![Some(q), Some(FakeQ::new(0.0)), None];
        let demo = transition((2, 2), (5, 5), 1.0, true, true);
        // A demonstrations-only batch of two: the first half gives the TD sample, the
        // second half takes the margin sample, regressed to Q(s, a_E) - l = 0.5 - 0.1.
        round(
            &mut learner(2, 0.1),
            &mut qs,
            vec![demo.clone()],
            1.0,
            &[true, false, false],
        );
        let (px, y) = &qs[0].as_ref().unwrap().pick_updates[0];
        assert_eq!(px, &vec![(2, 2), (6, 6)]);
        assert!(
            (y[0] - 1.0).abs() < 1e-6 && (y[1] - 0.4).abs() < 1e-6,
            "{y:?}"
        );
        // The place map prefers nothing to the demonstration: two TD samples.
        let (px, _) = &qs[0].as_ref().unwrap().place_updates[0];
        assert_eq!(px, &vec![(5, 5), (5, 5)]);
        // Control: without the margin, both pick samples are the demonstration's.
        let mut q = FakeQ::new(0.0);
        q.pick[6 * H + 6] = 1.0;
        let mut qs = vec![Some(q), Some(FakeQ::new(0.0)), None];
        round(
            &mut learner(2, 0.0),
            &mut qs,
            vec![demo],
            1.0,
            &[true, false, false],
        );
        assert_eq!(
            qs[0].as_ref().unwrap().pick_updates[0].0,
            vec![(2, 2), (2, 2)]
        );
    }
}

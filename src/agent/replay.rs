//! Experience replay: one buffer per RM state, holding demonstration transitions (never evicted) and the agent's own (a bounded queue), with counterfactual copies (CRM).
use std::collections::VecDeque;
use std::sync::Arc;

use ndarray::Array3;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::env::PickPlace;
use crate::rm::{PropositionId, RewardMachine, StateId};

/// Which frame a transition's image is: the key of the caches of an update round.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameId {
    /// An agent frame: its PNG in the run's `frames/` folder (checkpoints refer to it
    /// instead of copying it).
    Agent(usize),
    /// Frame `frame` of the dataset's demonstration `demo` (re-read from the dataset).
    Demo { demo: usize, frame: usize },
}

/// A top-down frame of a transition.
#[derive(Debug, Clone)]
pub struct Frame {
    pub id: FrameId,
    pub rgb: Arc<Array3<u8>>,
}

impl Frame {
    /// The frame's number in the run's `frames/` folder (`None` for a demonstration frame).
    pub fn agent_id(&self) -> Option<usize> {
        match self.id {
            FrameId::Agent(id) => Some(id),
            FrameId::Demo { .. } => None,
        }
    }
}

/// One transition `(s, u, a, r, s', u')` of the MDPRM, stored in the buffer of `u`.
#[derive(Debug, Clone)]
pub struct Transition {
    pub s: Frame,
    pub action: PickPlace,
    /// The place network's goal candidate the action was chosen for (index into the
    /// candidates of the buffer's state).
    pub goal: usize,
    /// `delta_r(u, u')`.
    pub reward: f64,
    pub next: Frame,
    /// `u' = delta_u(u, L(s'))`.
    pub next_state: StateId,
    /// `u'` is a goal state: nothing is bootstrapped past it. A time-limit truncation is
    /// not termination and is bootstrapped.
    pub terminated: bool,
    /// `L(s')`, kept for counterfactual copies.
    pub labels: Vec<PropositionId>,
    /// Whether the place was executed: the pick grasped a block (the robot's own grasp
    /// detection, no pose). A failed grasp says nothing about the place pixel, so only
    /// these transitions train the place network.
    pub place_executed: bool,
    /// Whether it comes from a demonstration (never evicted, never checkpointed).
    pub demo: bool,
}

/// What a checkpoint keeps of an agent transition (frames by id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredTransition {
    pub s: usize,
    pub action: PickPlace,
    pub goal: usize,
    pub reward: f64,
    pub next: usize,
    pub next_state: usize,
    pub terminated: bool,
    pub labels: Vec<usize>,
    pub place_executed: bool,
}

impl Transition {
    /// The checkpoint form of an agent transition (`None` for demonstrations).
    pub fn stored(&self) -> Option<StoredTransition> {
        if self.demo {
            return None;
        }
        Some(StoredTransition {
            s: self.s.agent_id()?,
            action: self.action,
            goal: self.goal,
            reward: self.reward,
            next: self.next.agent_id()?,
            next_state: self.next_state.0,
            terminated: self.terminated,
            labels: self.labels.iter().map(|p| p.0).collect(),
            place_executed: self.place_executed,
        })
    }
}

/// The replay buffer of one RM state.
#[derive(Debug, Clone, Default)]
pub struct ReplayBuffer {
    demos: Vec<Transition>,
    agent: VecDeque<Transition>,
    capacity: usize,
}

impl ReplayBuffer {
    /// An empty buffer keeping at most `capacity` agent transitions (the oldest go first).
    pub fn new(capacity: usize) -> Self {
        ReplayBuffer {
            demos: Vec::new(),
            agent: VecDeque::new(),
            capacity,
        }
    }

    /// Adds a transition: demonstrations are kept forever, agent transitions evict the oldest.
    pub fn push(&mut self, t: Transition) {
        if t.demo {
            self.demos.push(t);
        } else {
            if self.agent.len() == self.capacity {
                self.agent.pop_front();
            }
            if self.capacity > 0 {
                self.agent.push_back(t);
            }
        }
    }

    /// Transitions held (demonstrations and the agent's).
    pub fn len(&self) -> usize {
        self.demos.len() + self.agent.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Demonstration transitions held.
    pub fn demo_len(&self) -> usize {
        self.demos.len()
    }

    /// The demonstration transitions.
    pub fn demos(&self) -> &[Transition] {
        &self.demos
    }

    /// The agent's transitions, oldest first.
    pub fn agent(&self) -> impl Iterator<Item = &Transition> {
        self.agent.iter()
    }

    /// Transition `i` of the concatenation demonstrations ++ agent.
    pub fn get(&self, i: usize) -> &Transition {
        if i < self.demos.len() {
            &self.demos[i]
        } else {
            &self.agent[i - self.demos.len()]
        }
    }

    /// `n` transitions drawn with replacement: `round(n * demo_fraction)` of them from the
    /// demonstrations (when there are any; so that a few demonstrations are not drowned by the
    /// agent's own transitions as the buffer grows, as in DQfD), the rest uniformly from the
    /// whole buffer. Empty for an empty buffer.
    pub fn sample(&self, n: usize, demo_fraction: f64, rng: &mut impl Rng) -> Vec<&Transition> {
        self.sample_where(n, demo_fraction, rng, |_| true)
    }

    /// As [`ReplayBuffer::sample`], among the transitions `keep` accepts (empty when none is).
    pub fn sample_where(
        &self,
        n: usize,
        demo_fraction: f64,
        rng: &mut impl Rng,
        keep: impl Fn(&Transition) -> bool,
    ) -> Vec<&Transition> {
        let demos: Vec<&Transition> = self.demos.iter().filter(|t| keep(t)).collect();
        let all: Vec<&Transition> = demos
            .iter()
            .copied()
            .chain(self.agent.iter().filter(|t| keep(t)))
            .collect();
        if all.is_empty() {
            return Vec::new();
        }
        let k = if demos.is_empty() {
            0
        } else {
            ((n as f64 * demo_fraction.clamp(0.0, 1.0)).round() as usize).min(n)
        };
        let mut out: Vec<&Transition> = (0..k)
            .map(|_| demos[rng.random_range(0..demos.len())])
            .collect();
        out.extend((k..n).map(|_| all[rng.random_range(0..all.len())]));
        out
    }
}

/// The goal candidates of state `u` for the place network: the targets of its outgoing
/// transitions other than self-loops, in the machine's order, without repeats (a state with
/// none has itself as its only candidate).
pub fn goal_candidates(rm: &RewardMachine, u: StateId) -> crate::Result<Vec<StateId>> {
    let mut out: Vec<StateId> = Vec::new();
    for (v, _) in rm.outgoing(u)? {
        if v != u && !out.contains(&v) {
            out.push(v);
        }
    }
    if out.is_empty() {
        out.push(u);
    }
    Ok(out)
}

/// The candidate index for a transition from `u` that reached `next`: `next` itself when
/// it is one of `u`'s candidates, else `fallback`.
pub fn candidate_index(candidates: &[StateId], next: StateId, fallback: usize) -> usize {
    candidates
        .iter()
        .position(|&c| c == next)
        .unwrap_or(fallback)
}

/// Counterfactual experiences (CRM, Toro Icarte et al. 2022): labels depend only on `s'`, so a
/// transition observed in one RM state is also a valid transition of every other
/// non-terminal state `v`, with `v`'s own `u' = delta_u(v, L(s'))` and reward. Returns
/// `(v, transition)` for every non-terminal `v != u`; the goal candidate is `v`'s candidate
/// for the reached state, or its first.
pub fn counterfactuals(
    rm: &RewardMachine,
    u: StateId,
    t: &Transition,
) -> crate::Result<Vec<(StateId, Transition)>> {
    let mut out = Vec::new();
    for (v, _) in rm.states() {
        if v == u || rm.is_goal(v) {
            continue;
        }
        let step = rm.step(v, &t.labels)?;
        let candidates = goal_candidates(rm, v)?;
        out.push((
            v,
            Transition {
                goal: candidate_index(&candidates, step.next, 0),
                reward: step.reward,
                next_state: step.next,
                terminated: step.done,
                ..t.clone()
            },
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rm::{Guard, State};
    use rand::SeedableRng;

    fn frame() -> Frame {
        Frame {
            id: FrameId::Agent(0),
            rgb: Arc::new(Array3::zeros((2, 2, 3))),
        }
    }

    fn transition(demo: bool, reward: f64) -> Transition {
        Transition {
            s: frame(),
            action: PickPlace {
                pick: [0, 0],
                place: [1, 1],
            },
            goal: 0,
            reward,
            next: frame(),
            next_state: StateId(0),
            terminated: false,
            labels: vec![],
            place_executed: true,
            demo,
        }
    }

    /// u0 --p1--> u1 --p2--> u2 (goal), shaped with gamma 0.9.
    fn chain() -> RewardMachine {
        let st = |n: &str, p| State {
            name: n.into(),
            proposition: Some(PropositionId(p)),
            prototype: None,
        };
        let mut rm = RewardMachine::new(st("u0", 0));
        for p in ["p0", "p1", "p2"] {
            rm.add_proposition(p);
        }
        let u1 = rm.add_state(st("u1", 1)).unwrap();
        let u2 = rm.add_state(st("u2", 2)).unwrap();
        rm.add_transition(StateId(0), u1, Guard::proposition(PropositionId(1)), 0.0)
            .unwrap();
        rm.add_transition(u1, u2, Guard::proposition(PropositionId(2)), 1.0)
            .unwrap();
        rm.add_goal(u2).unwrap();
        rm.with_shaping(0.9).unwrap()
    }

    #[test]
    fn demonstrations_are_never_evicted() {
        let mut b = ReplayBuffer::new(2);
        b.push(transition(true, 1.0));
        for k in 0..5 {
            b.push(transition(false, k as f64));
        }
        assert_eq!(b.len(), 3);
        assert_eq!(b.demo_len(), 1);
        let kept: Vec<f64> = b.agent().map(|t| t.reward).collect();
        assert_eq!(kept, vec![3.0, 4.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        assert_eq!(b.sample(16, 0.0, &mut rng).len(), 16);
        assert!(ReplayBuffer::new(4).sample(3, 0.5, &mut rng).is_empty());
        // A quarter of the batch comes from the demonstrations, the rest from everything.
        let s = b.sample(16, 0.25, &mut rng);
        assert!(s[..4].iter().all(|t| t.demo));
        // Filtered: only what the predicate keeps.
        let mut mixed = ReplayBuffer::new(8);
        let mut failed = transition(false, -1.0);
        failed.place_executed = false;
        mixed.push(failed);
        mixed.push(transition(false, 2.0));
        let s = mixed.sample_where(8, 0.25, &mut rng, |t| t.place_executed);
        assert!(s.len() == 8 && s.iter().all(|t| t.reward == 2.0));
        assert!(mixed.sample_where(8, 0.25, &mut rng, |_| false).is_empty());
        let mut only_agent = ReplayBuffer::new(8);
        only_agent.push(transition(false, 0.0));
        assert_eq!(only_agent.sample(4, 0.5, &mut rng).len(), 4);
    }

    #[test]
    fn candidates_are_the_outgoing_targets_without_self_loops() {
        let rm = chain();
        assert_eq!(goal_candidates(&rm, StateId(0)).unwrap(), vec![StateId(1)]);
        assert_eq!(goal_candidates(&rm, StateId(1)).unwrap(), vec![StateId(2)]);
        // A state with no way out is its own candidate.
        assert_eq!(goal_candidates(&rm, StateId(2)).unwrap(), vec![StateId(2)]);
        assert_eq!(candidate_index(&[StateId(1), StateId(3)], StateId(3), 0), 1);
        assert_eq!(candidate_index(&[StateId(1), StateId(3)], StateId(0), 0), 0);
    }

    #[test]
    fn counterfactuals_relabel_with_each_states_own_step() {
        let rm = chain();
        // Observed in u0 with L(s') = {p2}: u0 stays (no u0 -p2-> edge), but in u1 the same
        // s' reaches the goal u2 and pays 1.
        let mut t = transition(false, 0.0);
        t.labels = vec![PropositionId(2)];
        let cf = counterfactuals(&rm, StateId(0), &t).unwrap();
        assert_eq!(cf.len(), 1, "only u1 (u2 is a goal, u0 is the source)");
        let (v, c) = &cf[0];
        assert_eq!(*v, StateId(1));
        assert_eq!(c.next_state, StateId(2));
        assert!(c.terminated);
        assert!((c.reward - 1.0).abs() < 1e-12, "{}", c.reward);
        assert_eq!(c.goal, 0);
    }
}

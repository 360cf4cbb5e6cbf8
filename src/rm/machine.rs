//! The `RewardMachine` type: states and guarded transitions on a petgraph graph, stepping, d_goal and shaping.

use std::collections::VecDeque;

use petgraph::graph::{DiGraph, EdgeIndex, NodeIndex};
use petgraph::visit::EdgeRef;
use petgraph::Direction;
use serde::{Deserialize, Serialize};

use super::{Error, Result};

/// Index of an RM state `u` in [`RewardMachine::states`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct StateId(pub usize);

/// Index of an atomic proposition `p` in [`RewardMachine::propositions`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct PropositionId(pub usize);

impl std::fmt::Display for StateId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "u{}", self.0)
    }
}

impl std::fmt::Display for PropositionId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "p{}", self.0)
    }
}

/// An atomic proposition of `AP`: a Boolean fact about the environment state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Proposition {
    /// Human-readable name (`p3`, `red+green`, ...).
    pub name: String,
}

/// Where the prototypical state `s_i*` of an RM state was recorded (eq. 4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct PrototypeRef {
    /// Index of the demonstration in the dataset.
    pub demo: usize,
    /// Index of the frame in that demonstration.
    pub frame: usize,
}

/// An RM state `u_i`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct State {
    /// Human-readable name.
    pub name: String,
    /// The proposition `p_i` that stands for this state (the paper defines one per
    /// state); `None` for machines imported from formats without that convention.
    pub proposition: Option<PropositionId>,
    /// The prototype frame of this state, for inferred machines.
    pub prototype: Option<PrototypeRef>,
}

/// A literal of a guard: `p` or `!p`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Literal {
    pub proposition: PropositionId,
    pub negated: bool,
}

impl Literal {
    fn holds(&self, true_props: &[PropositionId]) -> bool {
        true_props.contains(&self.proposition) != self.negated
    }
}

/// A guard in disjunctive normal form: the transition is enabled when at least one
/// clause has all its literals true. No clause means `False`; one empty clause means `True`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Guard {
    pub clauses: Vec<Vec<Literal>>,
}

impl Guard {
    /// The guard `p`: the paper's transitions `delta_u(u, p_i)` use exactly these.
    pub fn proposition(p: PropositionId) -> Self {
        Guard {
            clauses: vec![vec![Literal {
                proposition: p,
                negated: false,
            }]],
        }
    }

    /// The guard that always holds.
    pub fn always() -> Self {
        Guard {
            clauses: vec![vec![]],
        }
    }

    /// The guard that never holds.
    pub fn never() -> Self {
        Guard { clauses: vec![] }
    }

    /// Whether the guard holds when exactly `true_props` are true.
    pub fn holds(&self, true_props: &[PropositionId]) -> bool {
        self.clauses
            .iter()
            .any(|c| c.iter().all(|l| l.holds(true_props)))
    }

    /// The single proposition of a guard of the form `p`, if it is one.
    pub fn as_proposition(&self) -> Option<PropositionId> {
        match self.clauses.as_slice() {
            [c] => match c.as_slice() {
                [l] if !l.negated => Some(l.proposition),
                _ => None,
            },
            _ => None,
        }
    }

    /// Conjunction of two DNF guards (distributes the clauses, drops contradictions).
    pub fn and(&self, other: &Guard) -> Guard {
        let mut clauses = Vec::new();
        for a in &self.clauses {
            for b in &other.clauses {
                let mut c: Vec<Literal> = a.iter().chain(b.iter()).copied().collect();
                c.sort();
                c.dedup();
                let contradiction = c.windows(2).any(|w| w[0].proposition == w[1].proposition);
                if !contradiction && !clauses.contains(&c) {
                    clauses.push(c);
                }
            }
        }
        Guard { clauses }
    }

    /// Negation, rewritten to DNF; `None` when that would exceed `max_clauses`.
    pub fn not(&self, max_clauses: usize) -> Option<Guard> {
        // not(c1 | c2 | ...) = not(c1) & not(c2) & ..., not(l1 & l2) = !l1 | !l2.
        let mut acc = Guard::always();
        for clause in &self.clauses {
            let negated = Guard {
                clauses: clause
                    .iter()
                    .map(|l| {
                        vec![Literal {
                            proposition: l.proposition,
                            negated: !l.negated,
                        }]
                    })
                    .collect(),
            };
            acc = acc.and(&negated);
            if acc.clauses.len() > max_clauses {
                return None;
            }
        }
        Some(acc)
    }

    /// Propositions the guard mentions.
    pub fn propositions(&self) -> impl Iterator<Item = PropositionId> + '_ {
        self.clauses.iter().flatten().map(|l| l.proposition)
    }
}

/// A transition `u -> u'` with its guard and its sparse reward `delta_r'(u, u')`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    pub guard: Guard,
    /// The original sparse reward `delta_r'(u, u')` of eq. 7 (1 on entering the goal in
    /// the paper's machines, 0 otherwise).
    pub reward: f64,
}

/// Result of [`RewardMachine::step`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// The next RM state `u'`.
    pub next: StateId,
    /// `delta_r(u, u')`: the shaped reward of eq. 7 when shaping is on, else `delta_r'(u, u')`.
    pub reward: f64,
    /// Whether `u'` is a goal state.
    pub done: bool,
}

/// A reward machine `<U, u0, delta_u, delta_r>` with goal states and optional shaping.
///
/// Semantics of [`step`](Self::step): the transitions leaving `u` are tried in the
/// order they were added; the first whose guard holds gives `u'`. When none holds the
/// machine stays in `u` with sparse reward 0 (an implicit self-loop), which is what
/// Algorithm 1 of the paper assumes for propositions it never saw in state `u`.
/// The paper requires at most one proposition true per frame; when several are,
/// the first matching transition wins, deterministically.
#[derive(Clone, Debug)]
pub struct RewardMachine {
    pub(super) graph: DiGraph<State, Transition>,
    pub(super) propositions: Vec<Proposition>,
    pub(super) initial: StateId,
    pub(super) goals: Vec<StateId>,
    /// Discount factor gamma of the shaping, when shaping is on.
    pub(super) shaping_gamma: Option<f64>,
    /// `Psi(u)` for each state, kept up to date when shaping is on.
    potentials: Vec<f64>,
}

impl RewardMachine {
    /// A machine with one state, which is its initial state `u0`; no goal yet.
    pub fn new(initial: State) -> Self {
        let mut graph = DiGraph::new();
        graph.add_node(initial);
        RewardMachine {
            graph,
            propositions: Vec::new(),
            initial: StateId(0),
            goals: Vec::new(),
            shaping_gamma: None,
            potentials: Vec::new(),
        }
    }

    /// Adds a proposition to `AP` and returns its id.
    pub fn add_proposition(&mut self, name: impl Into<String>) -> PropositionId {
        self.propositions.push(Proposition { name: name.into() });
        PropositionId(self.propositions.len() - 1)
    }

    /// Adds a state and returns its id.
    pub fn add_state(&mut self, state: State) -> Result<StateId> {
        if let Some(p) = state.proposition {
            self.check_proposition(p)?;
        }
        let id = StateId(self.graph.add_node(state).index());
        self.refresh();
        Ok(id)
    }

    /// Adds the transition `from --guard--> to` with sparse reward `delta_r'(from, to) = reward`.
    pub fn add_transition(
        &mut self,
        from: StateId,
        to: StateId,
        guard: Guard,
        reward: f64,
    ) -> Result<()> {
        self.check_state(from)?;
        self.check_state(to)?;
        for p in guard.propositions() {
            self.check_proposition(p)?;
        }
        if !reward.is_finite() {
            return Err(Error::InvalidReward {
                from: from.0,
                to: to.0,
                reward,
            });
        }
        self.graph
            .add_edge(node(from), node(to), Transition { guard, reward });
        self.refresh();
        Ok(())
    }

    /// Sets the initial state `u0`.
    pub fn set_initial(&mut self, u: StateId) -> Result<()> {
        self.check_state(u)?;
        self.initial = u;
        Ok(())
    }

    /// Marks `u` as a goal state (idempotent).
    pub fn add_goal(&mut self, u: StateId) -> Result<()> {
        self.check_state(u)?;
        if !self.goals.contains(&u) {
            self.goals.push(u);
            self.goals.sort();
        }
        self.refresh();
        Ok(())
    }

    /// Turns on the potential-based shaping of eq. 6-7 with discount factor `gamma`.
    pub fn with_shaping(mut self, gamma: f64) -> Result<Self> {
        self.set_shaping(Some(gamma))?;
        Ok(self)
    }

    /// Sets or clears the shaping discount factor.
    pub fn set_shaping(&mut self, gamma: Option<f64>) -> Result<()> {
        if let Some(g) = gamma {
            if !(0.0..=1.0).contains(&g) {
                return Err(Error::InvalidGamma { gamma: g });
            }
        }
        self.shaping_gamma = gamma;
        self.refresh();
        Ok(())
    }

    /// The shaping discount factor, when shaping is on.
    pub fn shaping_gamma(&self) -> Option<f64> {
        self.shaping_gamma
    }

    /// Number of states `|U|`.
    pub fn num_states(&self) -> usize {
        self.graph.node_count()
    }

    /// Number of transitions, self-loops included.
    pub fn num_transitions(&self) -> usize {
        self.graph.edge_count()
    }

    /// The state with id `u`.
    pub fn state(&self, u: StateId) -> Result<&State> {
        self.check_state(u)?;
        Ok(&self.graph[node(u)])
    }

    /// Mutable access to a state's name, proposition link and prototype.
    pub fn state_mut(&mut self, u: StateId) -> Result<&mut State> {
        self.check_state(u)?;
        Ok(&mut self.graph[node(u)])
    }

    /// All states in id order.
    pub fn states(&self) -> impl Iterator<Item = (StateId, &State)> + '_ {
        self.graph
            .node_indices()
            .map(|n| (StateId(n.index()), &self.graph[n]))
    }

    /// All propositions in id order.
    pub fn propositions(&self) -> &[Proposition] {
        &self.propositions
    }

    /// The initial state `u0`.
    pub fn initial(&self) -> StateId {
        self.initial
    }

    /// The goal states.
    pub fn goals(&self) -> &[StateId] {
        &self.goals
    }

    /// Whether `u` is a goal state.
    pub fn is_goal(&self, u: StateId) -> bool {
        self.goals.contains(&u)
    }

    /// The state whose proposition is `p`, if one is linked to it.
    pub fn state_of_proposition(&self, p: PropositionId) -> Option<StateId> {
        self.states()
            .find(|(_, s)| s.proposition == Some(p))
            .map(|(u, _)| u)
    }

    /// Every transition as `(from, to, transition)`, in insertion order.
    pub fn transitions(&self) -> impl Iterator<Item = (StateId, StateId, &Transition)> + '_ {
        self.graph.edge_indices().map(|e| {
            let (a, b) = self
                .graph
                .edge_endpoints(e)
                .expect("edge index from this graph");
            (StateId(a.index()), StateId(b.index()), &self.graph[e])
        })
    }

    /// The transitions leaving `u`, in insertion order (the order [`step`](Self::step) tries them).
    pub fn outgoing(&self, u: StateId) -> Result<Vec<(StateId, &Transition)>> {
        self.check_state(u)?;
        let mut edges: Vec<(EdgeIndex, StateId)> = self
            .graph
            .edges_directed(node(u), Direction::Outgoing)
            .map(|e| (e.id(), StateId(e.target().index())))
            .collect();
        edges.sort_by_key(|(e, _)| *e);
        Ok(edges
            .into_iter()
            .map(|(e, v)| (v, &self.graph[e]))
            .collect())
    }

    /// `delta_u(u, L(s))`: the next state when exactly `true_props` are true.
    pub fn next_state(&self, u: StateId, true_props: &[PropositionId]) -> Result<(StateId, f64)> {
        for (v, t) in self.outgoing(u)? {
            if t.guard.holds(true_props) {
                return Ok((v, t.reward));
            }
        }
        Ok((u, 0.0))
    }

    /// One RM step from `u` on the truth assignment `true_props`: `(u', delta_r(u, u'), done)`.
    pub fn step(&self, u: StateId, true_props: &[PropositionId]) -> Result<StepOutcome> {
        for &p in true_props {
            self.check_proposition(p)?;
        }
        let (next, sparse) = self.next_state(u, true_props)?;
        let reward = match self.shaping_gamma {
            Some(gamma) => sparse + gamma * self.potentials[next.0] - self.potentials[u.0],
            None => sparse,
        };
        Ok(StepOutcome {
            next,
            reward,
            done: self.is_goal(next),
        })
    }

    /// A move from `u` to `v` that is no transition of the machine: the labeling function
    /// found the scene back in `v`'s configuration (a block moved back). No sparse reward;
    /// with shaping, `gamma Psi(v) - Psi(u)` (eq. 7 with `delta_r' = 0`), so the shaping
    /// still telescopes over the episode and moving away from the goal costs what moving
    /// toward it paid.
    pub fn jump(&self, u: StateId, v: StateId) -> Result<StepOutcome> {
        self.check_state(u)?;
        self.check_state(v)?;
        let reward = match self.shaping_gamma {
            Some(gamma) => gamma * self.potentials[v.0] - self.potentials[u.0],
            None => 0.0,
        };
        Ok(StepOutcome {
            next: v,
            reward,
            done: self.is_goal(v),
        })
    }

    /// `d_goal(u)` for every state: the length in edges of the shortest path to a goal
    /// state (breadth-first search backwards from the goals). `None` when no goal is
    /// reachable from `u` (or the machine has no goal).
    pub fn goal_distances(&self) -> Vec<Option<usize>> {
        let mut dist = vec![None; self.num_states()];
        let mut queue = VecDeque::new();
        for &g in &self.goals {
            dist[g.0] = Some(0);
            queue.push_back(node(g));
        }
        while let Some(n) = queue.pop_front() {
            let d = dist[n.index()].expect("queued nodes have a distance");
            for pred in self.graph.neighbors_directed(n, Direction::Incoming) {
                if dist[pred.index()].is_none() {
                    dist[pred.index()] = Some(d + 1);
                    queue.push_back(pred);
                }
            }
        }
        dist
    }

    /// The potential `Psi(u) = gamma^d_goal(u)` of eq. 6.
    ///
    /// A state from which no goal is reachable has `d_goal = infinity` and, by the
    /// limit of `gamma^d` for `gamma < 1`, potential 0 (we use 0 for `gamma = 1` too):
    /// entering such a dead end from a state with potential `Psi(u) > 0` is then
    /// penalised by `-Psi(u)`, and staying in it earns 0.
    pub fn potential(gamma: f64, d_goal: Option<usize>) -> f64 {
        match d_goal {
            Some(d) => gamma.powi(i32::try_from(d).unwrap_or(i32::MAX)),
            None => 0.0,
        }
    }

    /// `Psi(u)` of every state for discount factor `gamma`.
    pub fn potentials(&self, gamma: f64) -> Result<Vec<f64>> {
        if !(0.0..=1.0).contains(&gamma) {
            return Err(Error::InvalidGamma { gamma });
        }
        Ok(self
            .goal_distances()
            .into_iter()
            .map(|d| Self::potential(gamma, d))
            .collect())
    }

    /// The shaped reward of eq. 7, `delta_r(u, u') = delta_r'(u, u') + gamma Psi(u') - Psi(u)`.
    pub fn shaped_reward(
        &self,
        gamma: f64,
        u: StateId,
        u_next: StateId,
        sparse: f64,
    ) -> Result<f64> {
        self.check_state(u)?;
        self.check_state(u_next)?;
        let psi = self.potentials(gamma)?;
        Ok(sparse + gamma * psi[u_next.0] - psi[u.0])
    }

    /// Checks that `u` is a state of this machine.
    pub fn check_state(&self, u: StateId) -> Result<()> {
        if u.0 >= self.num_states() {
            return Err(Error::UnknownState {
                state: u.0,
                count: self.num_states(),
            });
        }
        Ok(())
    }

    /// Checks that `p` is a proposition of this machine.
    pub fn check_proposition(&self, p: PropositionId) -> Result<()> {
        if p.0 >= self.propositions.len() {
            return Err(Error::UnknownProposition {
                proposition: p.0,
                count: self.propositions.len(),
            });
        }
        Ok(())
    }

    fn refresh(&mut self) {
        self.potentials = match self.shaping_gamma {
            Some(g) => self
                .goal_distances()
                .into_iter()
                .map(|d| Self::potential(g, d))
                .collect(),
            None => Vec::new(),
        };
    }
}

fn node(u: StateId) -> NodeIndex {
    NodeIndex::new(u.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(name: &str, p: usize) -> State {
        State {
            name: name.into(),
            proposition: Some(PropositionId(p)),
            prototype: None,
        }
    }

    /// u0 -> u1 -> u2 (goal), a way back u1 -> u0, and a dead end u3 reachable from u0.
    fn chain() -> RewardMachine {
        let mut rm = RewardMachine::new(State {
            name: "u0".into(),
            proposition: None,
            prototype: None,
        });
        let p: Vec<_> = (0..4)
            .map(|i| rm.add_proposition(format!("p{i}")))
            .collect();
        rm.state_mut(StateId(0)).unwrap().proposition = Some(p[0]);
        let u1 = rm.add_state(st("u1", 1)).unwrap();
        let u2 = rm.add_state(st("u2", 2)).unwrap();
        let u3 = rm.add_state(st("u3", 3)).unwrap();
        let u0 = StateId(0);
        for u in [u0, u1, u2, u3] {
            let q = rm.state(u).unwrap().proposition.unwrap();
            rm.add_transition(u, u, Guard::proposition(q), 0.0).unwrap();
        }
        rm.add_transition(u0, u1, Guard::proposition(p[1]), 0.0)
            .unwrap();
        rm.add_transition(u1, u2, Guard::proposition(p[2]), 1.0)
            .unwrap();
        rm.add_transition(u1, u0, Guard::proposition(p[0]), 0.0)
            .unwrap();
        rm.add_transition(u0, u3, Guard::proposition(p[3]), 0.0)
            .unwrap();
        rm.add_goal(u2).unwrap();
        rm
    }

    #[test]
    fn d_goal_is_the_shortest_path_and_none_when_unreachable() {
        assert_eq!(
            chain().goal_distances(),
            vec![Some(2), Some(1), Some(0), None]
        );
    }

    #[test]
    fn shaping_has_the_properties_the_paper_states() {
        let rm = chain().with_shaping(0.9).unwrap();
        let (u0, u1, u2, u3) = (StateId(0), StateId(1), StateId(2), StateId(3));
        let p = |i| PropositionId(i);
        // Staying (no proposition, or the state's own): (gamma - 1) gamma^d, slightly negative.
        let stay = rm.step(u0, &[]).unwrap();
        assert_eq!(stay.next, u0);
        assert!(
            (stay.reward - (0.9 * 0.81 - 0.81)).abs() < 1e-12,
            "{}",
            stay.reward
        );
        assert!((rm.step(u0, &[p(0)]).unwrap().reward - (-0.081)).abs() < 1e-12);
        // Moving closer: exactly zero.
        let closer = rm.step(u0, &[p(1)]).unwrap();
        assert_eq!(closer.next, u1);
        assert!(closer.reward.abs() < 1e-12, "{}", closer.reward);
        // Moving away: gamma^(d+2) - gamma^d, more negative than staying.
        let away = rm.step(u1, &[p(0)]).unwrap();
        assert_eq!(away.next, u0);
        assert!((away.reward - (0.9 * 0.81 - 0.9)).abs() < 1e-12);
        assert!(away.reward < rm.step(u1, &[]).unwrap().reward);
        // Reaching the goal: 1 + gamma * 1 - gamma = 1, and done.
        let goal = rm.step(u1, &[p(2)]).unwrap();
        assert_eq!(goal.next, u2);
        assert!(goal.done);
        assert!((goal.reward - 1.0).abs() < 1e-12);
        // Entering the dead end: -Psi(u0); staying in it: 0.
        let dead = rm.step(u0, &[p(3)]).unwrap();
        assert_eq!(dead.next, u3);
        assert!((dead.reward + 0.81).abs() < 1e-12);
        assert_eq!(rm.step(u3, &[]).unwrap().reward, 0.0);
    }

    #[test]
    fn without_shaping_step_returns_the_sparse_reward() {
        let rm = chain();
        assert_eq!(
            rm.step(StateId(1), &[PropositionId(2)]).unwrap().reward,
            1.0
        );
        assert_eq!(rm.step(StateId(0), &[]).unwrap().reward, 0.0);
    }

    #[test]
    fn bad_ids_and_gamma_are_errors() {
        let rm = chain();
        assert!(rm.step(StateId(9), &[]).is_err());
        assert!(rm.step(StateId(0), &[PropositionId(9)]).is_err());
        assert!(chain().with_shaping(1.5).is_err());
        let mut rm = chain();
        assert!(rm
            .add_transition(StateId(0), StateId(1), Guard::always(), f64::NAN)
            .is_err());
    }

    #[test]
    fn guard_negation_is_exact() {
        let (a, b, c) = (PropositionId(0), PropositionId(1), PropositionId(2));
        let l = |p, negated| Literal {
            proposition: p,
            negated,
        };
        // (a & !b) | c
        let g = Guard {
            clauses: vec![vec![l(a, false), l(b, true)], vec![l(c, false)]],
        };
        let n = g.not(64).unwrap();
        for mask in 0..8u32 {
            let props: Vec<_> = [a, b, c]
                .into_iter()
                .filter(|p| mask & (1 << p.0) != 0)
                .collect();
            assert_eq!(g.holds(&props), !n.holds(&props), "mask {mask}");
        }
        assert!(Guard::never().not(4).unwrap().holds(&[]));
        assert!(!Guard::always().not(4).unwrap().holds(&[a]));
    }
}

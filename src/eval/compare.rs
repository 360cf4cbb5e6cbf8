//! Comparing an inferred reward machine with a ground-truth one through a state mapping.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use super::Error;
use crate::rm::{RewardMachine, StateId};

/// One way the inferred machine differs from the ground truth (state ids are indices:
/// `inferred` in the inferred machine, `ground_truth` in the ground-truth one).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Difference {
    /// An inferred state the mapping sends nowhere.
    UnmappedState { inferred: usize },
    /// Several inferred states stand for one ground-truth state.
    SharedState {
        ground_truth: usize,
        inferred: Vec<usize>,
    },
    /// A ground-truth state no inferred state stands for.
    MissingState { ground_truth: usize },
    /// The initial states do not correspond.
    InitialState {
        inferred: usize,
        maps_to: Option<usize>,
        expected: usize,
    },
    /// A ground-truth goal no inferred goal stands for.
    MissingGoal { ground_truth: usize },
    /// An inferred goal whose ground-truth state is not a goal.
    ExtraGoal {
        inferred: usize,
        maps_to: Option<usize>,
    },
    /// An inferred transition with no ground-truth counterpart.
    ExtraTransition {
        from: usize,
        to: usize,
        maps_from: Option<usize>,
        maps_to: Option<usize>,
    },
    /// A ground-truth transition with no inferred counterpart.
    MissingTransition { from: usize, to: usize },
}

impl std::fmt::Display for Difference {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let m =
            |o: &Option<usize>| o.map_or("nothing".to_string(), |v| format!("ground-truth u{v}"));
        match self {
            Difference::UnmappedState { inferred } => {
                write!(f, "inferred u{inferred} maps to no ground-truth state")
            }
            Difference::SharedState {
                ground_truth,
                inferred,
            } => {
                write!(
                    f,
                    "inferred states {inferred:?} all map to ground-truth u{ground_truth}"
                )
            }
            Difference::MissingState { ground_truth } => {
                write!(f, "ground-truth u{ground_truth} has no inferred state")
            }
            Difference::InitialState {
                inferred,
                maps_to,
                expected,
            } => {
                write!(
                    f,
                    "inferred initial u{inferred} maps to {}, ground-truth initial is u{expected}",
                    m(maps_to)
                )
            }
            Difference::MissingGoal { ground_truth } => write!(
                f,
                "ground-truth goal u{ground_truth} is not an inferred goal"
            ),
            Difference::ExtraGoal { inferred, maps_to } => {
                write!(
                    f,
                    "inferred goal u{inferred} maps to {}, which is not a goal",
                    m(maps_to)
                )
            }
            Difference::ExtraTransition {
                from,
                to,
                maps_from,
                maps_to,
            } => write!(
                f,
                "inferred transition u{from} -> u{to} ({} -> {}) is not in the ground truth",
                m(maps_from),
                m(maps_to)
            ),
            Difference::MissingTransition { from, to } => {
                write!(
                    f,
                    "ground-truth transition u{from} -> u{to} was not inferred"
                )
            }
        }
    }
}

/// The verdict `rmi compare` prints: `{"isomorphic": bool, "differences": [...]}`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Verdict {
    pub isomorphic: bool,
    pub differences: Vec<Difference>,
}

impl Verdict {
    /// The verdict as one line of JSON.
    pub fn to_json_line(&self) -> String {
        serde_json::to_string(self).expect("plain data serialises")
    }
}

/// Decides whether `inferred` is isomorphic to `ground_truth` under `mapping`
/// (`mapping[i]` is the ground-truth state inferred state `u_i` stands for, e.g. from
/// the object poses at its prototype frame), and lists every difference: states,
/// initial state, goal states and transitions, compared as `(from, to)` pairs. Self-loops
/// are compared too unless `self_loops` is false.
pub fn compare(
    inferred: &RewardMachine,
    ground_truth: &RewardMachine,
    mapping: &[Option<StateId>],
    self_loops: bool,
) -> crate::eval::Result<Verdict> {
    if mapping.len() != inferred.num_states() {
        return Err(Error::MappingLength {
            got: mapping.len(),
            expected: inferred.num_states(),
        });
    }
    for v in mapping.iter().flatten() {
        if v.0 >= ground_truth.num_states() {
            return Err(Error::MappingTarget {
                state: v.0,
                count: ground_truth.num_states(),
            });
        }
    }
    let mut diffs = Vec::new();
    let map = |u: StateId| mapping[u.0];
    for (i, m) in mapping.iter().enumerate() {
        if m.is_none() {
            diffs.push(Difference::UnmappedState { inferred: i });
        }
    }
    for (g, _) in ground_truth.states() {
        let pre: Vec<usize> = (0..mapping.len())
            .filter(|&i| mapping[i] == Some(g))
            .collect();
        match pre.len() {
            0 => diffs.push(Difference::MissingState { ground_truth: g.0 }),
            1 => {}
            _ => diffs.push(Difference::SharedState {
                ground_truth: g.0,
                inferred: pre,
            }),
        }
    }
    if map(inferred.initial()) != Some(ground_truth.initial()) {
        diffs.push(Difference::InitialState {
            inferred: inferred.initial().0,
            maps_to: map(inferred.initial()).map(|s| s.0),
            expected: ground_truth.initial().0,
        });
    }
    let mapped_goals: BTreeSet<StateId> = inferred.goals().iter().filter_map(|&g| map(g)).collect();
    for &g in ground_truth.goals() {
        if !mapped_goals.contains(&g) {
            diffs.push(Difference::MissingGoal { ground_truth: g.0 });
        }
    }
    for &g in inferred.goals() {
        if !map(g).is_some_and(|v| ground_truth.is_goal(v)) {
            diffs.push(Difference::ExtraGoal {
                inferred: g.0,
                maps_to: map(g).map(|s| s.0),
            });
        }
    }
    let gt_edges: BTreeSet<(StateId, StateId)> = ground_truth
        .transitions()
        .filter(|(a, b, _)| self_loops || a != b)
        .map(|(a, b, _)| (a, b))
        .collect();
    let inf_edges: BTreeSet<(StateId, StateId)> = inferred
        .transitions()
        .filter(|(a, b, _)| self_loops || a != b)
        .map(|(a, b, _)| (a, b))
        .collect();
    let mut covered = BTreeSet::new();
    for &(a, b) in &inf_edges {
        match (map(a), map(b)) {
            (Some(x), Some(y)) if gt_edges.contains(&(x, y)) => {
                covered.insert((x, y));
            }
            (x, y) => diffs.push(Difference::ExtraTransition {
                from: a.0,
                to: b.0,
                maps_from: x.map(|s| s.0),
                maps_to: y.map(|s| s.0),
            }),
        }
    }
    for &(x, y) in &gt_edges {
        if !covered.contains(&(x, y)) {
            diffs.push(Difference::MissingTransition { from: x.0, to: y.0 });
        }
    }
    Ok(Verdict {
        isomorphic: diffs.is_empty(),
        differences: diffs,
    })
}

/// Whether some state mapping makes `a` and `b` isomorphic (same number of states,
/// transitions as `(from, to)` pairs, initial and goal states), found by petgraph's VF2
/// search. Use [`compare`] to list differences under a known mapping.
pub fn structurally_isomorphic(a: &RewardMachine, b: &RewardMachine, self_loops: bool) -> bool {
    fn graph(rm: &RewardMachine, self_loops: bool) -> petgraph::graph::DiGraph<(bool, bool), ()> {
        let mut g = petgraph::graph::DiGraph::new();
        for (u, _) in rm.states() {
            g.add_node((u == rm.initial(), rm.is_goal(u)));
        }
        let edges: BTreeSet<(StateId, StateId)> = rm
            .transitions()
            .filter(|(x, y, _)| self_loops || x != y)
            .map(|(x, y, _)| (x, y))
            .collect();
        for (x, y) in edges {
            g.add_edge(
                petgraph::graph::NodeIndex::new(x.0),
                petgraph::graph::NodeIndex::new(y.0),
                (),
            );
        }
        g
    }
    petgraph::algo::is_isomorphic_matching(
        &graph(a, self_loops),
        &graph(b, self_loops),
        |x, y| x == y,
        |_, _| true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_machines_under_a_permutation_are_isomorphic() {
        let gt = RewardMachine::from_subgoal_order(&["a", "b"], &[]).unwrap();
        // The same machine, compared with itself through the identity.
        let id: Vec<_> = (0..4).map(|i| Some(StateId(i))).collect();
        let v = compare(&gt, &gt, &id, true).unwrap();
        assert!(v.isomorphic, "{v:?}");
        assert_eq!(v.to_json_line(), r#"{"isomorphic":true,"differences":[]}"#);
    }

    #[test]
    fn structural_isomorphism_finds_the_mapping_itself() {
        let place2 = RewardMachine::from_subgoal_order(&["a", "b"], &[]).unwrap();
        let swapped = RewardMachine::from_subgoal_order(&["b", "a"], &[]).unwrap();
        let stack2 = RewardMachine::from_subgoal_order(&["a", "b"], &[(0, 1)]).unwrap();
        let pyramid =
            RewardMachine::from_subgoal_order(&["a", "b", "c"], &[(0, 2), (1, 2)]).unwrap();
        let chain4 =
            RewardMachine::from_subgoal_order(&["a", "b", "c", "d"], &[(0, 1), (1, 2), (2, 3)])
                .unwrap();
        assert!(structurally_isomorphic(&place2, &swapped, true));
        assert!(!structurally_isomorphic(&place2, &stack2, true));
        // Same counts (5 states), different shape.
        assert_eq!(pyramid.num_states(), chain4.num_states());
        assert!(!structurally_isomorphic(&pyramid, &chain4, false));
    }

    #[test]
    fn every_difference_is_listed() {
        let gt = RewardMachine::from_subgoal_order(&["a", "b"], &[]).unwrap(); // place-2: 4 states
        let stack = RewardMachine::from_subgoal_order(&["a", "b"], &[(0, 1)]).unwrap(); // 3 states
                                                                                        // stack's u0, u1 ({a}), u2 ({a,b}) stand for gt's u0, u1, u3.
        let mapping = [Some(StateId(0)), Some(StateId(1)), Some(StateId(3))];
        let v = compare(&stack, &gt, &mapping, false).unwrap();
        assert!(!v.isomorphic);
        assert!(v
            .differences
            .contains(&Difference::MissingState { ground_truth: 2 }));
        assert!(v
            .differences
            .contains(&Difference::MissingTransition { from: 0, to: 2 }));
        assert!(v
            .differences
            .contains(&Difference::MissingTransition { from: 2, to: 3 }));
        assert_eq!(v.differences.len(), 3, "{:?}", v.differences);
        let wrong = [Some(StateId(1)), Some(StateId(1)), None];
        let v = compare(&stack, &gt, &wrong, true).unwrap();
        let kinds: Vec<String> = v.differences.iter().map(|d| d.to_string()).collect();
        assert!(
            kinds
                .iter()
                .any(|k| k.contains("maps to no ground-truth state")),
            "{kinds:?}"
        );
        assert!(kinds
            .iter()
            .any(|k| k.contains("all map to ground-truth u1")));
        assert!(kinds.iter().any(|k| k.contains("initial")));
        assert!(compare(&stack, &gt, &mapping[..2], true).is_err());
    }
}

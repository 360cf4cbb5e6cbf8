//! The ground-truth reward machine of a task, from the partial order over its sub-goals.

use std::collections::{BTreeMap, VecDeque};

use super::machine::{Guard, RewardMachine, State, StateId};
use super::{Error, Result};

/// Most sub-goals [`RewardMachine::from_subgoal_order`] accepts (the machine can have
/// up to 2^n states).
pub const MAX_SUBGOALS: usize = 16;

/// The reachable sets of achieved sub-goals, in the order of the states of
/// [`RewardMachine::from_subgoal_order`]: breadth-first from the empty set, each level
/// sorted by the bit pattern of the set. Each set lists sub-goal indices ascending.
///
/// `before` holds pairs `(a, b)`: sub-goal `a` must be achieved before sub-goal `b`.
pub fn subgoal_sets(num_subgoals: usize, before: &[(usize, usize)]) -> Result<Vec<Vec<usize>>> {
    Ok(reachable_masks(num_subgoals, before)?
        .into_iter()
        .map(|m| bits(m, num_subgoals))
        .collect())
}

fn bits(mask: u32, n: usize) -> Vec<usize> {
    (0..n).filter(|i| mask & (1 << i) != 0).collect()
}

fn reachable_masks(n: usize, before: &[(usize, usize)]) -> Result<Vec<u32>> {
    if n == 0 {
        return Err(Error::SubgoalOrder {
            reason: "a task needs at least one sub-goal".into(),
        });
    }
    if n > MAX_SUBGOALS {
        return Err(Error::SubgoalOrder {
            reason: format!("{n} sub-goals; at most {MAX_SUBGOALS} are supported"),
        });
    }
    let mut preds = vec![0u32; n];
    for &(a, b) in before {
        if a >= n || b >= n {
            return Err(Error::SubgoalOrder {
                reason: format!("constraint ({a} before {b}) names a sub-goal outside 0..{n}"),
            });
        }
        if a == b {
            return Err(Error::SubgoalOrder {
                reason: format!("sub-goal {a} cannot come before itself"),
            });
        }
        preds[b] |= 1 << a;
    }
    let full: u32 = (1 << n) - 1;
    // Breadth-first over the sets closed under the order: add g when all its predecessors are in.
    let mut levels: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    let mut seen = std::collections::HashSet::new();
    let mut queue = VecDeque::from([0u32]);
    seen.insert(0u32);
    while let Some(m) = queue.pop_front() {
        levels.entry(m.count_ones()).or_default().push(m);
        for (g, &pg) in preds.iter().enumerate() {
            let bit = 1 << g;
            if m & bit == 0 && pg & !m == 0 && seen.insert(m | bit) {
                queue.push_back(m | bit);
            }
        }
    }
    if !seen.contains(&full) {
        return Err(Error::SubgoalOrder {
            reason: "the ordering constraints contain a cycle: not every sub-goal can be achieved"
                .into(),
        });
    }
    Ok(levels
        .into_values()
        .flat_map(|mut v| {
            v.sort();
            v
        })
        .collect())
}

impl RewardMachine {
    /// The ground-truth RM of a task whose sub-goals `names` must be achieved respecting
    /// `before` (pairs `(a, b)`: `a` before `b`).
    ///
    /// One RM state per reachable set of achieved sub-goals (Place-3: 8, Pyramid-3: 5,
    /// Stack-3: 4), in the order of [`subgoal_sets`]; state 0 (nothing achieved) is
    /// `u0`, the set of all sub-goals is the goal. Each state `u` has its own proposition
    /// `p_u` ("the scene is in the configuration of `u`", the paper's ground-truth
    /// propositions), a transition `S -> S + {g}` guarded by the target's proposition for
    /// every sub-goal `g` whose predecessors are in `S`, with sparse reward 1 into the
    /// goal and 0 otherwise, and a self-loop guarded by its own proposition (the shape
    /// Algorithm 1 produces while a demonstration dwells in a state).
    pub fn from_subgoal_order(
        names: &[impl AsRef<str>],
        before: &[(usize, usize)],
    ) -> Result<Self> {
        let n = names.len();
        let masks = reachable_masks(n, before)?;
        let name_of = |m: u32| -> String {
            if m == 0 {
                "start".to_string()
            } else {
                bits(m, n)
                    .iter()
                    .map(|&i| names[i].as_ref())
                    .collect::<Vec<_>>()
                    .join("+")
            }
        };
        let mut rm = RewardMachine::new(State {
            name: name_of(0),
            proposition: None,
            prototype: None,
        });
        let mut index: BTreeMap<u32, StateId> = BTreeMap::new();
        for (i, &m) in masks.iter().enumerate() {
            let p = rm.add_proposition(name_of(m));
            let u = if i == 0 {
                rm.state_mut(StateId(0))?.proposition = Some(p);
                StateId(0)
            } else {
                rm.add_state(State {
                    name: name_of(m),
                    proposition: Some(p),
                    prototype: None,
                })?
            };
            index.insert(m, u);
        }
        let full = *masks.last().expect("at least the empty and the full set");
        for &m in &masks {
            let u = index[&m];
            let pu = rm.state(u)?.proposition.expect("set above");
            rm.add_transition(u, u, Guard::proposition(pu), 0.0)?;
            for g in 0..n {
                let next = m | (1 << g);
                if next != m {
                    if let Some(&v) = index.get(&next) {
                        let pv = rm.state(v)?.proposition.expect("set above");
                        let reward = if next == full { 1.0 } else { 0.0 };
                        rm.add_transition(u, v, Guard::proposition(pv), reward)?;
                    }
                }
            }
        }
        rm.add_goal(index[&full])?;
        Ok(rm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn non_loops(rm: &RewardMachine) -> usize {
        rm.transitions().filter(|(a, b, _)| a != b).count()
    }

    #[test]
    fn place3_has_8_states_and_12_transitions() {
        let rm = RewardMachine::from_subgoal_order(&["r", "g", "b"], &[]).unwrap();
        assert_eq!(rm.num_states(), 8);
        assert_eq!(non_loops(&rm), 12);
        assert_eq!(rm.goals(), &[StateId(7)]);
        assert_eq!(rm.state(StateId(7)).unwrap().name, "r+g+b");
        assert_eq!(rm.goal_distances()[0], Some(3));
    }

    #[test]
    fn pyramid3_has_5_states() {
        let rm = RewardMachine::from_subgoal_order(&["a", "b", "top"], &[(0, 2), (1, 2)]).unwrap();
        assert_eq!(rm.num_states(), 5);
        assert_eq!(non_loops(&rm), 5);
        assert_eq!(
            subgoal_sets(3, &[(0, 2), (1, 2)]).unwrap(),
            vec![vec![], vec![0], vec![1], vec![0, 1], vec![0, 1, 2]]
        );
    }

    #[test]
    fn stack3_has_4_states_and_stack2_3() {
        let rm = RewardMachine::from_subgoal_order(&["a", "b", "c"], &[(0, 1), (1, 2)]).unwrap();
        assert_eq!(rm.num_states(), 4);
        assert_eq!(non_loops(&rm), 3);
        assert_eq!(rm.num_transitions(), 7);
        let rm = RewardMachine::from_subgoal_order(&["a", "b"], &[(0, 1)]).unwrap();
        assert_eq!(rm.num_states(), 3);
        let rm = RewardMachine::from_subgoal_order(&["a", "b"], &[]).unwrap();
        assert_eq!(rm.num_states(), 4);
    }

    #[test]
    fn bad_orders_are_errors() {
        assert!(RewardMachine::from_subgoal_order(&["a", "b"], &[(0, 1), (1, 0)]).is_err());
        assert!(RewardMachine::from_subgoal_order(&["a"], &[(0, 3)]).is_err());
        assert!(RewardMachine::from_subgoal_order(&["a"], &[(0, 0)]).is_err());
        assert!(RewardMachine::from_subgoal_order(&[] as &[&str], &[]).is_err());
    }
}

//! Algorithm 1 (inferring delta_u from the abstract demonstrations) and the reward machine built from it.

use std::collections::BTreeMap;

use crate::rm::{Guard, PropositionId, PrototypeRef, RewardMachine, State, StateId};

/// An abstract demonstration: the truth assignment `p_t = L(s_t)` of every frame.
pub type AbstractDemo = Vec<Vec<PropositionId>>;

/// Algorithm 1 of the paper, as written: for every abstract demonstration, start in
/// `u0`; for every proposition `p_i` of every truth assignment, define
/// `delta_u(u, p_i) = u_i` if it is undefined, then move to `delta_u(u, p_i)`.
///
/// `state_of(p_i)` is `u_i`, the state of proposition `p_i`. Returns the defined
/// entries `(u, p_i, delta_u(u, p_i))` in the order they were defined.
pub fn infer_delta_u(
    abstract_demos: &[AbstractDemo],
    u0: StateId,
    state_of: impl Fn(PropositionId) -> StateId,
) -> Vec<(StateId, PropositionId, StateId)> {
    let mut delta_u: BTreeMap<(StateId, PropositionId), StateId> = BTreeMap::new();
    let mut order = Vec::new();
    for d in abstract_demos {
        let mut u = u0;
        for p in d {
            for &p_i in p {
                // if delta_u(u, p_i) = undefined: delta_u(u, p_i) <- u_i
                let next = *delta_u.entry((u, p_i)).or_insert_with(|| {
                    order.push((u, p_i, state_of(p_i)));
                    state_of(p_i)
                });
                // u <- delta_u(u, p_i)
                u = next;
            }
        }
    }
    order
}

/// The reward machine of the paper's section "Constructing the Reward Machine": one
/// state `u_i` and one proposition `p_i` per prototype (state `i` has proposition `i`),
/// `u0 = initial`, the transitions of [`infer_delta_u`] guarded by their proposition,
/// and sparse reward `delta_r'(u, u') = 1` on entering a goal from a non-goal state,
/// 0 otherwise (eq. 7 adds the shaping on top when it is turned on).
pub fn build_reward_machine(
    num_states: usize,
    prototypes: &[PrototypeRef],
    initial: StateId,
    goals: &[StateId],
    delta_u: &[(StateId, PropositionId, StateId)],
) -> crate::infer::Result<RewardMachine> {
    let state = |i: usize| State {
        name: format!("u{i}"),
        proposition: Some(PropositionId(i)),
        prototype: prototypes.get(i).copied(),
    };
    let mut rm = RewardMachine::new(State {
        proposition: None,
        ..state(0)
    });
    for i in 0..num_states {
        rm.add_proposition(format!("p{i}"));
    }
    rm.state_mut(StateId(0))?.proposition = Some(PropositionId(0));
    for i in 1..num_states {
        rm.add_state(state(i))?;
    }
    rm.set_initial(initial)?;
    for &g in goals {
        rm.add_goal(g)?;
    }
    for &(u, p, v) in delta_u {
        let reward = if rm.is_goal(v) && !rm.is_goal(u) {
            1.0
        } else {
            0.0
        };
        rm.add_transition(u, v, Guard::proposition(p), reward)?;
    }
    Ok(rm)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(i: usize) -> Vec<PropositionId> {
        vec![PropositionId(i)]
    }

    #[test]
    fn algorithm1_follows_each_demo_from_u0() {
        // Place-2-like: 0 -> 1 -> 3 and 0 -> 2 -> 3, with dwells and unlabelled transit frames.
        let d1 = vec![p(0), p(0), vec![], p(1), p(1), vec![], p(3)];
        let d2 = vec![p(0), vec![], p(2), vec![], p(3), p(3)];
        let delta = infer_delta_u(&[d1, d2], StateId(0), |q| StateId(q.0));
        let pairs: Vec<(usize, usize)> = delta.iter().map(|(u, _, v)| (u.0, v.0)).collect();
        assert_eq!(
            pairs,
            vec![(0, 0), (0, 1), (1, 1), (1, 3), (0, 2), (2, 3), (3, 3)]
        );
        let rm = build_reward_machine(4, &[], StateId(0), &[StateId(3)], &delta).unwrap();
        assert_eq!(rm.num_transitions(), 7);
        let into_goal: Vec<f64> = rm
            .transitions()
            .filter(|(_, b, _)| b.0 == 3)
            .map(|(_, _, t)| t.reward)
            .collect();
        assert_eq!(into_goal, vec![1.0, 1.0, 0.0]);
    }

    #[test]
    fn an_already_defined_transition_is_followed_not_redefined() {
        // Two propositions in one frame are applied in turn, as the inner loop says.
        let d = vec![vec![PropositionId(1), PropositionId(2)]];
        let delta = infer_delta_u(&[d.clone(), d], StateId(0), |q| StateId(q.0));
        assert_eq!(delta.len(), 2);
        assert_eq!((delta[1].0, delta[1].2), (StateId(1), StateId(2)));
    }
}

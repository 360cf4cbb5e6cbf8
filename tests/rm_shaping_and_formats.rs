//! Reward machine properties over whole ground-truth machines, and files written and read back.

use rmi::rm::{DotOptions, PropositionId, RewardMachine};

/// The paper's properties of eq. 7 on every edge of the five tasks' ground-truth machines.
#[test]
fn shaped_rewards_on_every_edge_of_the_five_tasks() {
    type Task<'a> = (&'a [&'a str], &'a [(usize, usize)]);
    let tasks: [Task; 5] = [
        (&["a", "b"], &[(0, 1)]),
        (&["a", "b"], &[]),
        (&["a", "b", "c"], &[(0, 2), (1, 2)]),
        (&["a", "b", "c"], &[(0, 1), (1, 2)]),
        (&["a", "b", "c"], &[]),
    ];
    let gamma = 0.9;
    for (names, before) in tasks {
        let rm = RewardMachine::from_subgoal_order(names, before)
            .unwrap()
            .with_shaping(gamma)
            .unwrap();
        let d = rm.goal_distances();
        for (u, v, t) in rm.transitions() {
            let p = t.guard.as_proposition().unwrap();
            let step = rm.step(u, &[p]).unwrap();
            assert_eq!(step.next, v);
            let (du, dv) = (d[u.0].unwrap() as i32, d[v.0].unwrap() as i32);
            if rm.is_goal(v) && !rm.is_goal(u) {
                assert!(
                    (step.reward - 1.0).abs() < 1e-12,
                    "into the goal: {}",
                    step.reward
                );
            } else if dv == du - 1 {
                assert!(step.reward.abs() < 1e-12, "closer: {}", step.reward);
            } else if u == v && !rm.is_goal(u) {
                let expected = (gamma - 1.0) * gamma.powi(du);
                assert!((step.reward - expected).abs() < 1e-12 && step.reward < 0.0);
            }
        }
        // Nothing true: stay, slightly negative.
        let stay = rm.step(rm.initial(), &[]).unwrap();
        assert_eq!(stay.next, rm.initial());
        assert!(stay.reward < 0.0 && stay.reward > -0.2);
        // With gamma = 1 the shaping terms telescope: a path from u0 to the goal collects exactly 1.
        let rm1 = RewardMachine::from_subgoal_order(names, before)
            .unwrap()
            .with_shaping(1.0)
            .unwrap();
        let mut u = rm1.initial();
        let mut total = 0.0;
        while !rm1.is_goal(u) {
            let (v, t) = rm1
                .outgoing(u)
                .unwrap()
                .into_iter()
                .find(|(v, _)| *v != u)
                .unwrap();
            let s = rm1.step(u, &[t.guard.as_proposition().unwrap()]).unwrap();
            assert_eq!(s.next, v);
            total += s.reward;
            u = v;
        }
        assert!((total - 1.0).abs() < 1e-12, "{total}");
    }
}

#[test]
fn files_round_trip_through_disk() {
    let dir = tempfile::tempdir().unwrap();
    let rm = RewardMachine::from_subgoal_order(&["red", "green", "blue"], &[])
        .unwrap()
        .with_shaping(0.99)
        .unwrap();
    let json = dir.path().join("rm.json");
    std::fs::write(&json, rm.to_json()).unwrap();
    let back = RewardMachine::from_json(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(back.to_json(), rm.to_json());
    let txt = dir.path().join("rm.txt");
    std::fs::write(&txt, rm.to_reward_machines_text().unwrap()).unwrap();
    let t =
        RewardMachine::from_reward_machines_text(&std::fs::read_to_string(&txt).unwrap()).unwrap();
    assert_eq!(t.num_states(), 8);
    // Letter i is proposition i; from u0, proposition 3 ({blue}) leads to state 3.
    assert_eq!(t.step(t.initial(), &[PropositionId(3)]).unwrap().next.0, 3);
    let dot = rm.to_dot(DotOptions::default());
    assert_eq!(dot.matches(" -> u").count(), 12 + 1);
}

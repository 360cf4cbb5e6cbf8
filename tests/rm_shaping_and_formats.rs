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

/// The exported text loads the way the `reward_machines` project loads it (each line a
/// Python literal evaluated with `ConstantRewardFunction` in scope, formulas evaluated
/// as DNF over single-letter propositions, first satisfied formula wins, no match falls
/// to the terminal state) and gives the same next states and rewards as our `step`.
#[test]
fn exported_text_behaves_the_same_under_python_evaluation() {
    let Ok(python) = std::env::var("RMI_PYTHON") else {
        eprintln!("RMI_PYTHON is not set (source ~/.cache/rmi/env.sh): skipping");
        return;
    };
    let rm = RewardMachine::from_subgoal_order(&["a", "b", "c"], &[(0, 2), (1, 2)]).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pyramid.txt");
    std::fs::write(&path, rm.to_reward_machines_text().unwrap()).unwrap();
    // Our own reading of the format, written for this test.
    let program = r##"
import itertools, json, sys
def ConstantRewardFunction(r):
    return float(r)
def holds(formula, true_props):
    for clause in formula.split("|"):
        ok = True
        for lit in clause.split("&"):
            neg = lit.startswith("!")
            name = lit[1:] if neg else lit
            value = True if name == "True" else False if name == "False" else name in true_props
            if value == neg:
                ok = False
        if ok:
            return True
    return False
lines = [l.split("#")[0].strip() for l in open(sys.argv[1])]
lines = [l for l in lines if l]
u0, terminal = eval(lines[0]), eval(lines[1])
delta = {}
for l in lines[2:]:
    u1, u2, f, r = eval(l)
    delta.setdefault(u1, []).append((f, u2, r))
letters = sys.argv[2]
out = {}
for u in delta:
    for k in range(0, 3):
        for props in itertools.combinations(letters, k):
            props = "".join(props)
            nxt = [(u2, r) for f, u2, r in delta[u] if holds(f, props)]
            out[f"{u}:{props}"] = nxt[0] if nxt else None
print(json.dumps({"u0": u0, "terminal": terminal, "steps": out}))
"##;
    let letters: String = (0..rm.propositions().len())
        .map(|i| (b'a' + i as u8) as char)
        .collect();
    let o = std::process::Command::new(python)
        .arg("-c")
        .arg(program)
        .arg(&path)
        .arg(&letters)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["u0"], 0);
    assert_eq!(v["terminal"], serde_json::json!([4]));
    let steps = v["steps"].as_object().unwrap();
    assert!(!steps.is_empty());
    for (key, got) in steps {
        let (u, props) = key.split_once(':').unwrap();
        let u = rmi::rm::StateId(u.parse().unwrap());
        let props: Vec<PropositionId> = props
            .bytes()
            .map(|b| PropositionId((b - b'a') as usize))
            .collect();
        let ours = rm.step(u, &props).unwrap();
        // Every valuation matches exactly one exported formula (no fall-through).
        let got = got
            .as_array()
            .unwrap_or_else(|| panic!("{key}: no formula holds"));
        assert_eq!(got[0].as_u64().unwrap() as usize, ours.next.0, "{key}");
        assert_eq!(got[1].as_f64().unwrap(), ours.reward, "{key}");
    }
}

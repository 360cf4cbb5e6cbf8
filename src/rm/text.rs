//! The text format of Toro Icarte's `reward_machines` project: export and import.
//!
//! That format is: line 1 the initial state id, line 2 a list of terminal state ids,
//! then one transition per line, `(u1,u2,'formula',ConstantRewardFunction(r))`, where
//! `formula` is a DNF over single-letter propositions (`a&!b|c`, `True`, `False`) and
//! `#` starts a comment. Its semantics differ from ours in two ways the export
//! bridges: the first satisfied formula wins there only by convention ("at most one
//! formula should be satisfied"), so each exported formula is conjoined with the
//! negation of the ones before it; and a valuation no formula satisfies sends that
//! project's machine to its terminal state, so each state gets an explicit self-loop
//! for "no transition enabled", which is our implicit self-loop.

use std::collections::BTreeMap;

use super::machine::{Guard, Literal, PropositionId, RewardMachine, State, StateId};
use super::{Error, Result};

/// Letters naming our propositions 0, 1, 2, ... in the text format.
const LETTERS: &[u8] = b"abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ";
/// Cap on the clauses of a negated guard (the DNF of a negation can grow exponentially).
const MAX_CLAUSES: usize = 4096;

fn formula(guard: &Guard) -> String {
    if guard.clauses.is_empty() {
        return "False".into();
    }
    guard
        .clauses
        .iter()
        .map(|c| {
            if c.is_empty() {
                "True".to_string()
            } else {
                c.iter()
                    .map(|l| {
                        let letter = LETTERS[l.proposition.0] as char;
                        if l.negated {
                            format!("!{letter}")
                        } else {
                            letter.to_string()
                        }
                    })
                    .collect::<Vec<_>>()
                    .join("&")
            }
        })
        .collect::<Vec<_>>()
        .join("|")
}

fn number(r: f64) -> String {
    if r.fract() == 0.0 && r.abs() < 1e15 {
        format!("{}", r as i64)
    } else {
        format!("{r}")
    }
}

impl RewardMachine {
    /// The machine in the text format of the `reward_machines` project.
    ///
    /// Proposition `i` is written as the letter `a`, `b`, ... `z`, `A` ... `Z` (at most
    /// 52); state ids are ours; goal states are the terminal states and their outgoing
    /// transitions are left out (that project ignores them). Rewards are the sparse
    /// `delta_r'`: that project computes its own shaping potentials.
    pub fn to_reward_machines_text(&self) -> Result<String> {
        if self.propositions.len() > LETTERS.len() {
            return Err(Error::TooManyPropositionsForText {
                count: self.propositions.len(),
                max: LETTERS.len(),
            });
        }
        let mut out = String::new();
        out.push_str(&format!("{} # initial state\n", self.initial.0));
        let goals: Vec<String> = self.goals.iter().map(|g| g.0.to_string()).collect();
        out.push_str(&format!("[{}] # terminal state\n", goals.join(",")));
        for (u, _) in self.states() {
            if self.is_goal(u) {
                continue;
            }
            let mut earlier = Guard::never();
            for (v, t) in self.outgoing(u)? {
                let not_earlier = earlier.not(MAX_CLAUSES).ok_or(Error::GuardTooLarge {
                    state: u.0,
                    max: MAX_CLAUSES,
                })?;
                let exclusive = t.guard.and(&not_earlier);
                if !exclusive.clauses.is_empty() {
                    out.push_str(&format!(
                        "({},{},'{}',ConstantRewardFunction({}))\n",
                        u.0,
                        v.0,
                        formula(&exclusive),
                        number(t.reward)
                    ));
                }
                earlier.clauses.extend(t.guard.clauses.iter().cloned());
            }
            let rest = earlier.not(MAX_CLAUSES).ok_or(Error::GuardTooLarge {
                state: u.0,
                max: MAX_CLAUSES,
            })?;
            if !rest.clauses.is_empty() {
                out.push_str(&format!(
                    "({},{},'{}',ConstantRewardFunction(0))\n",
                    u.0,
                    u.0,
                    formula(&rest)
                ));
            }
        }
        Ok(out)
    }

    /// Reads a machine in the `reward_machines` text format.
    ///
    /// States are named `u<id>` and renumbered in ascending id order; propositions are
    /// the names in the formulas, sorted; terminal states become goal states and, as in
    /// that project, transitions leaving them are ignored. Only `ConstantRewardFunction`
    /// rewards are supported. Valuations no formula satisfies keep the machine in its
    /// state here (that project would send it to its terminal state instead).
    pub fn from_reward_machines_text(text: &str) -> Result<Self> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, strip_comment(l).trim().to_string()))
            .filter(|(_, l)| !l.is_empty());
        let (line, first) = lines.next().ok_or(Error::Text {
            line: 1,
            reason: "empty file; expected the initial state id".into(),
        })?;
        let initial: i64 = first.parse().map_err(|_| Error::Text {
            line,
            reason: format!("expected the initial state id, found {first:?}"),
        })?;
        let (line, second) = lines.next().ok_or(Error::Text {
            line: line + 1,
            reason: "missing the list of terminal states, e.g. [3]".into(),
        })?;
        let terminal = parse_list(&second).ok_or(Error::Text {
            line,
            reason: format!("expected the list of terminal states, e.g. [3], found {second:?}"),
        })?;
        struct Raw {
            from: i64,
            to: i64,
            dnf: Vec<Vec<(String, bool)>>,
            reward: f64,
        }
        let mut raws = Vec::new();
        for (line, l) in lines {
            let (from, to, dnf_text, reward) =
                parse_transition(&l).map_err(|reason| Error::Text { line, reason })?;
            let dnf = parse_dnf(&dnf_text).map_err(|reason| Error::Text { line, reason })?;
            raws.push(Raw {
                from,
                to,
                dnf,
                reward,
            });
        }
        let mut ids: Vec<i64> = raws
            .iter()
            .flat_map(|r| [r.from, r.to])
            .chain([initial])
            .chain(terminal.iter().copied())
            .collect();
        ids.sort();
        ids.dedup();
        let mut names: Vec<String> = raws
            .iter()
            .flat_map(|r| r.dnf.iter().flatten().map(|(n, _)| n.clone()))
            .collect();
        names.sort();
        names.dedup();

        let state_of: BTreeMap<i64, StateId> = ids
            .iter()
            .enumerate()
            .map(|(i, &id)| (id, StateId(i)))
            .collect();
        let named = |id: i64| State {
            name: format!("u{id}"),
            proposition: None,
            prototype: None,
        };
        let mut rm = RewardMachine::new(named(ids[0]));
        for &id in &ids[1..] {
            rm.add_state(named(id))?;
        }
        let prop_of: BTreeMap<String, PropositionId> = names
            .iter()
            .map(|n| (n.clone(), rm.add_proposition(n.clone())))
            .collect();
        for r in raws {
            if terminal.contains(&r.from) {
                continue;
            }
            let guard = Guard {
                clauses: r
                    .dnf
                    .iter()
                    .map(|c| {
                        c.iter()
                            .map(|(n, neg)| Literal {
                                proposition: prop_of[n],
                                negated: *neg,
                            })
                            .collect()
                    })
                    .collect(),
            };
            rm.add_transition(state_of[&r.from], state_of[&r.to], guard, r.reward)?;
        }
        rm.set_initial(state_of[&initial])?;
        for t in terminal {
            rm.add_goal(state_of[&t])?;
        }
        Ok(rm)
    }
}

fn strip_comment(l: &str) -> &str {
    // '#' never occurs inside a formula, so the first one starts the comment.
    l.split('#').next().unwrap_or("")
}

fn parse_list(s: &str) -> Option<Vec<i64>> {
    let inner = s.strip_prefix('[')?.strip_suffix(']')?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .map(|t| t.parse().ok())
        .collect()
}

fn parse_transition(l: &str) -> Result<(i64, i64, String, f64), String> {
    let bad = || format!("expected (u1,u2,'formula',ConstantRewardFunction(r)), found {l:?}");
    let inner = l
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(bad)?;
    let q1 = inner.find('\'').ok_or_else(bad)?;
    let q2 = inner[q1 + 1..]
        .find('\'')
        .map(|i| i + q1 + 1)
        .ok_or_else(bad)?;
    let head: Vec<&str> = inner[..q1].split(',').map(str::trim).collect();
    if head.len() != 3 || !head[2].is_empty() {
        return Err(bad());
    }
    let from = head[0].parse().map_err(|_| bad())?;
    let to = head[1].parse().map_err(|_| bad())?;
    let tail = inner[q2 + 1..]
        .trim()
        .strip_prefix(',')
        .ok_or_else(bad)?
        .trim();
    let arg = tail
        .strip_prefix("ConstantRewardFunction(")
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| {
            format!("only ConstantRewardFunction(r) rewards are supported, found {tail:?}")
        })?;
    let reward: f64 = arg
        .trim()
        .parse()
        .map_err(|_| format!("reward {arg:?} is not a number"))?;
    if !reward.is_finite() {
        return Err(format!("reward {arg:?} is not finite"));
    }
    Ok((from, to, inner[q1 + 1..q2].to_string(), reward))
}

fn parse_dnf(f: &str) -> Result<Vec<Vec<(String, bool)>>, String> {
    let mut clauses = Vec::new();
    for clause in f.split('|') {
        let mut lits = Vec::new();
        let mut always_false = false;
        for lit in clause.split('&') {
            let lit = lit.trim();
            let (neg, name) = match lit.strip_prefix('!') {
                Some(rest) => (true, rest.trim()),
                None => (false, lit),
            };
            match (name, neg) {
                ("True", false) | ("False", true) => {}
                ("False", false) | ("True", true) => always_false = true,
                _ => {
                    if name.is_empty()
                        || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
                    {
                        return Err(format!("bad proposition {name:?} in formula {f:?}"));
                    }
                    lits.push((name.to_string(), neg));
                }
            }
        }
        if !always_false {
            clauses.push(lits);
        }
    }
    Ok(clauses)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every valuation with at most two true propositions gives the same step.
    fn same_behaviour(
        a: &RewardMachine,
        b: &RewardMachine,
        map_prop: impl Fn(PropositionId) -> PropositionId,
    ) {
        let n = a.propositions().len();
        let mut sets: Vec<Vec<PropositionId>> = vec![vec![]];
        for i in 0..n {
            sets.push(vec![PropositionId(i)]);
            for j in i + 1..n {
                sets.push(vec![PropositionId(i), PropositionId(j)]);
            }
        }
        for (u, _) in a.states() {
            if a.is_goal(u) {
                continue;
            }
            for s in &sets {
                let mapped: Vec<_> = s.iter().map(|&p| map_prop(p)).collect();
                let x = a.step(u, s).unwrap();
                let y = b.step(u, &mapped).unwrap();
                assert_eq!(
                    (x.next, x.reward, x.done),
                    (y.next, y.reward, y.done),
                    "state {u}, props {s:?}"
                );
            }
        }
    }

    #[test]
    fn export_then_import_keeps_the_behaviour() {
        let rm = RewardMachine::from_subgoal_order(&["r", "g", "b"], &[]).unwrap();
        let text = rm.to_reward_machines_text().unwrap();
        assert!(
            text.starts_with("0 # initial state\n[7] # terminal state\n"),
            "{text}"
        );
        assert!(
            text.contains("(0,1,'!a&b',ConstantRewardFunction(0))"),
            "{text}"
        );
        let back = RewardMachine::from_reward_machines_text(&text).unwrap();
        assert_eq!(back.num_states(), 8);
        assert_eq!(back.goals(), &[StateId(7)]);
        // Imported propositions are the letters, sorted: letter i is our proposition i.
        same_behaviour(&rm, &back, |p| p);
    }

    #[test]
    fn imports_a_hand_written_office_style_machine() {
        let text = "0 # initial state\n[3] # terminal state\n\
            (0,0,'!c&!o',ConstantRewardFunction(0))\n\
            (0,1,'c&!o',ConstantRewardFunction(0))\n\
            (1,1,'!m&!o',ConstantRewardFunction(0))\n\
            (1,2,'m&!o',ConstantRewardFunction(0))\n\
            (2,2,'!g&!o',ConstantRewardFunction(0))\n\
            (2,3,'g&!o',ConstantRewardFunction(1))\n";
        let rm = RewardMachine::from_reward_machines_text(text).unwrap();
        assert_eq!(rm.num_states(), 4);
        let names: Vec<_> = rm.propositions().iter().map(|p| p.name.as_str()).collect();
        assert_eq!(names, ["c", "g", "m", "o"]);
        let (c, g, m, o) = (
            PropositionId(0),
            PropositionId(1),
            PropositionId(2),
            PropositionId(3),
        );
        assert_eq!(rm.step(StateId(0), &[c]).unwrap().next, StateId(1));
        assert_eq!(rm.step(StateId(0), &[c, o]).unwrap().next, StateId(0));
        assert_eq!(rm.step(StateId(1), &[m]).unwrap().next, StateId(2));
        let last = rm.step(StateId(2), &[g]).unwrap();
        assert!(last.done);
        assert_eq!(last.reward, 1.0);
        // And it exports to an equivalent machine.
        let again =
            RewardMachine::from_reward_machines_text(&rm.to_reward_machines_text().unwrap())
                .unwrap();
        same_behaviour(&rm, &again, |p| p);
    }

    #[test]
    fn malformed_text_names_the_line() {
        let err = RewardMachine::from_reward_machines_text("0\n[1]\n(0,1,'a',RewardControl())\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("line 3") && err.contains("ConstantRewardFunction"),
            "{err}"
        );
        let err = RewardMachine::from_reward_machines_text("zero\n[1]\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 1"), "{err}");
        assert!(RewardMachine::from_reward_machines_text("0\n1\n").is_err());
        assert!(RewardMachine::from_reward_machines_text(
            "0\n[1]\n(0,1,'a b',ConstantRewardFunction(0))"
        )
        .is_err());
    }
}

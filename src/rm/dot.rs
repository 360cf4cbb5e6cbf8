//! Graphviz DOT form of a reward machine.

use super::machine::{Guard, RewardMachine};

/// What [`RewardMachine::to_dot`] draws.
#[derive(Clone, Copy, Debug)]
pub struct DotOptions {
    /// Draw self-loops (the paper's figures omit them).
    pub self_loops: bool,
    /// Write the sparse reward after each guard (`p2 / 1`).
    pub rewards: bool,
}

impl Default for DotOptions {
    fn default() -> Self {
        DotOptions {
            self_loops: false,
            rewards: true,
        }
    }
}

fn escape(s: &str) -> String {
    s.replace('\\', "\\\\").replace('"', "\\\"")
}

impl RewardMachine {
    fn guard_text(&self, g: &Guard) -> String {
        if g.clauses.is_empty() {
            return "false".into();
        }
        g.clauses
            .iter()
            .map(|c| {
                if c.is_empty() {
                    "true".into()
                } else {
                    c.iter()
                        .map(|l| {
                            let name = &self.propositions[l.proposition.0].name;
                            if l.negated {
                                format!("!{name}")
                            } else {
                                name.clone()
                            }
                        })
                        .collect::<Vec<_>>()
                        .join(" & ")
                }
            })
            .collect::<Vec<_>>()
            .join(" | ")
    }

    /// The machine as a DOT digraph: goal states are double circles, an arrow from a
    /// point marks `u0`, edges are labelled with their guard (and sparse reward).
    pub fn to_dot(&self, options: DotOptions) -> String {
        let mut out =
            String::from("digraph reward_machine {\n  rankdir=LR;\n  node [shape=circle];\n");
        out.push_str("  start [shape=point, label=\"\"];\n");
        for (u, s) in self.states() {
            let shape = if self.is_goal(u) {
                "doublecircle"
            } else {
                "circle"
            };
            out.push_str(&format!(
                "  u{} [label=\"u{}\\n{}\", shape={}];\n",
                u.0,
                u.0,
                escape(&s.name),
                shape
            ));
        }
        out.push_str(&format!("  start -> u{};\n", self.initial.0));
        for (a, b, t) in self.transitions() {
            if a == b && !options.self_loops {
                continue;
            }
            let mut label = self.guard_text(&t.guard);
            if options.rewards {
                label.push_str(&format!(" / {}", t.reward));
            }
            out.push_str(&format!(
                "  u{} -> u{} [label=\"{}\"];\n",
                a.0,
                b.0,
                escape(&label)
            ));
        }
        out.push_str("}\n");
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_marks_initial_goal_and_edges() {
        let rm = RewardMachine::from_subgoal_order(&["a", "b"], &[(0, 1)]).unwrap();
        let dot = rm.to_dot(DotOptions::default());
        assert!(dot.contains("start -> u0;"));
        assert!(
            dot.contains("u2 [label=\"u2\\na+b\", shape=doublecircle];"),
            "{dot}"
        );
        assert!(dot.contains("u1 -> u2 [label=\"a+b / 1\"];"), "{dot}");
        assert!(!dot.contains("u1 -> u1"));
        assert!(rm
            .to_dot(DotOptions {
                self_loops: true,
                rewards: false
            })
            .contains("u1 -> u1 [label=\"a\"];"));
    }
}

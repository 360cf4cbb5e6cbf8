//! Graphviz DOT form of a reward machine.

use super::machine::{Guard, RewardMachine, StateId};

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
    /// point marks `u0`, edges are labelled with their guard (and sparse reward). Each state
    /// is labelled `u<i>` once, with its name below where that says more (`a+b`).
    pub fn to_dot(&self, options: DotOptions) -> String {
        self.to_dot_with_images(options, |_| None)
    }

    /// [`to_dot`](Self::to_dot) with a picture in each state `image` names a file for (a
    /// path as Graphviz resolves it: relative to the folder `dot` runs in): a rounded box
    /// with the picture scaled to fit and the state's label below it, a double border for a
    /// goal state. States without a picture are circles as in `to_dot`.
    pub fn to_dot_with_images(
        &self,
        options: DotOptions,
        image: impl Fn(StateId) -> Option<String>,
    ) -> String {
        let mut out =
            String::from("digraph reward_machine {\n  rankdir=LR;\n  node [shape=circle];\n");
        out.push_str("  start [shape=point, label=\"\"];\n");
        for (u, s) in self.states() {
            let id = format!("u{}", u.0);
            let label = if s.name.is_empty() || s.name == id {
                id.clone()
            } else {
                format!("{id}\\n{}", escape(&s.name))
            };
            let goal = self.is_goal(u);
            let attrs = match image(u) {
                Some(path) => format!(
                    "label=\"{label}\", image=\"{}\", imagescale=true, imagepos=tc, \
                     labelloc=b, shape=box, style=rounded, fixedsize=true, width=1.3, \
                     height=1.55, peripheries={}",
                    escape(&path),
                    if goal { 2 } else { 1 }
                ),
                None => format!(
                    "label=\"{label}\", shape={}",
                    if goal { "doublecircle" } else { "circle" }
                ),
            };
            out.push_str(&format!("  {id} [{attrs}];\n"));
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

    #[test]
    fn each_state_is_labelled_once_and_pictured_where_it_has_an_image() {
        // States named after their id (as inference names them) are labelled once.
        let mut rm = RewardMachine::from_subgoal_order(&["a", "b"], &[(0, 1)]).unwrap();
        for i in 0..rm.num_states() {
            rm.state_mut(StateId(i)).unwrap().name = format!("u{i}");
        }
        let plain = rm.to_dot(DotOptions::default());
        assert!(
            plain.contains("u1 [label=\"u1\", shape=circle];"),
            "{plain}"
        );
        assert!(!plain.contains("image="), "{plain}");
        let pictured = rm.to_dot_with_images(DotOptions::default(), |u| {
            (u.0 != 1).then(|| format!("prototypes/u{}_front.png", u.0))
        });
        assert!(
            pictured
                .contains("u2 [label=\"u2\", image=\"prototypes/u2_front.png\", imagescale=true"),
            "{pictured}"
        );
        assert!(pictured.contains("labelloc=b"), "{pictured}");
        // The goal keeps a double border; a state without a picture stays a circle.
        let goal = pictured.lines().find(|l| l.starts_with("  u2 [")).unwrap();
        assert!(goal.contains("peripheries=2"), "{goal}");
        assert!(
            pictured.contains("u1 [label=\"u1\", shape=circle];"),
            "{pictured}"
        );
        // The edges are the same in both.
        let edges = |d: &str| {
            d.lines()
                .filter(|l| l.contains(" -> "))
                .map(String::from)
                .collect::<Vec<_>>()
        };
        assert_eq!(edges(&plain), edges(&pictured));
    }
}

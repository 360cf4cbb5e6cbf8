//! The agent's policy: a pick and a place Q-network per non-goal RM state, each state's goal candidates and their top-down goal images, and the action mask; epsilon-greedy actions from them.
use std::sync::Arc;

use ndarray::{Array3, ArrayView3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::mask::ActionMask;
use super::qfunction::StateQ;
use crate::env::PickPlace;
use crate::rm::StateId;
use crate::{Error, Result};

/// What the agent remembers of its episode, from its own actions, the RM states its labeling
/// function gave and its gripper's report (never the simulator's poses).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Memory {
    /// Picks (row, col) that closed on nothing since the scene last changed: the same
    /// greedy pick in the same scene would do it again.
    pub empty_picks: Vec<(usize, usize)>,
    /// Those of them on bare table: the top depth image shows nothing raised at the pick
    /// (`runner::on_bare_table`). The others were on something that did not come.
    pub bare_picks: Vec<(usize, usize)>,
    /// Goal candidates of the current RM state whose greedy attempt left the RM where it
    /// was, since the agent entered that state.
    pub failed_candidates: Vec<usize>,
}

/// An action, the goal candidate it was chosen for, and whether it was the greedy one (an
/// exploratory action's failure says nothing about its candidate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    pub action: PickPlace,
    pub goal: usize,
    pub greedy: bool,
}

/// What acts: the Q-functions of every RM state and what their place networks are shown.
pub struct Policy {
    /// Q-functions of every non-goal state (`None` for goal states).
    pub qs: Vec<Option<StateQ>>,
    /// The top-down goal image of every state.
    pub goal_images: Vec<Arc<Array3<u8>>>,
    /// The goal candidates of every state (the targets of its transitions).
    pub candidates: Vec<Vec<StateId>>,
    pub mask: ActionMask,
}

/// What the place networks are shown: every state's goal image, every state's goal
/// candidates, and the action mask.
pub struct Shown<'a> {
    pub goal_images: &'a [Arc<Array3<u8>>],
    pub candidates: &'a [Vec<StateId>],
    pub mask: &'a ActionMask,
}

impl Shown<'_> {
    /// The goal images of state `u`'s candidates, in candidate order.
    pub fn goals_of(&self, u: StateId) -> Vec<Arc<Array3<u8>>> {
        self.candidates[u.0]
            .iter()
            .map(|v| self.goal_images[v.0].clone())
            .collect()
    }
}

/// `(row, col)` as the environment's pixel `[u, v]`.
pub fn pixel(rc: (usize, usize)) -> [i64; 2] {
    [rc.1 as i64, rc.0 as i64]
}

/// The environment's pixel `[u, v]` as `(row, col)`.
pub fn row_col(px: [i64; 2]) -> (usize, usize) {
    (px[1].max(0) as usize, px[0].max(0) as usize)
}

impl Policy {
    /// The goal images of state `u`'s candidates, in candidate order.
    pub fn goals_of(&self, u: StateId) -> Vec<Arc<Array3<u8>>> {
        Shown {
            goal_images: &self.goal_images,
            candidates: &self.candidates,
            mask: &self.mask,
        }
        .goals_of(u)
    }

    /// Epsilon-greedy: with probability `eps` a random pick and place inside the mask (and a
    /// random goal candidate), else the greedy action under `rule` ([`PathRule`]), from the
    /// episode's `memory`.
    pub fn act(
        &mut self,
        u: StateId,
        frame: ArrayView3<'_, u8>,
        eps: f64,
        rule: PathRule,
        memory: &Memory,
        rng: &mut ChaCha8Rng,
    ) -> Result<Choice> {
        let goals = self.goals_of(u);
        if eps > 0.0 && rng.random::<f64>() < eps {
            let pick = self.mask.sample(rng);
            let place = self.mask.sample(rng);
            let goal = rng.random_range(0..goals.len());
            return Ok(Choice {
                action: PickPlace {
                    pick: pixel(pick),
                    place: pixel(place),
                },
                goal,
                greedy: false,
            });
        }
        let gref: Vec<&Array3<u8>> = goals.iter().map(|g| g.as_ref()).collect();
        let q = self.qs[u.0].as_mut().ok_or_else(|| {
            Error::Usage(format!(
                "state u{} is a goal state: no action to choose",
                u.0
            ))
        })?;
        let empty = &memory.empty_picks;
        let (pick, place, goal) = match rule {
            PathRule::Repeat => q.greedy(frame, &gref, &self.mask)?,
            PathRule::AvoidEmptyPicks => q.greedy_avoiding(frame, &gref, &self.mask, empty)?,
            PathRule::KeepPaths => {
                match open_candidates(rule, goals.len(), &memory.failed_candidates) {
                    Some(open) => q.greedy_among(frame, &gref, &self.mask, empty, &open)?,
                    // No other transition to take: wait for this one, as the paper's does,
                    // only never picking bare table again.
                    None => q.greedy_avoiding(frame, &gref, &self.mask, &memory.bare_picks)?,
                }
            }
        };
        Ok(Choice {
            action: PickPlace {
                pick: pixel(pick),
                place: pixel(place),
            },
            goal,
            greedy: true,
        })
    }
}

/// What the greedy policy does after an action that left the reward machine where it was.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PathRule {
    /// The paper's DQRM: the argmax action of the state's Q-functions, whatever happened
    /// before; in an unchanged scene it repeats the same action.
    Repeat,
    /// The argmax, its pick leaving out the neighbourhood of every pick that closed on
    /// nothing since the scene last changed (the robot felt its gripper close on nothing).
    #[default]
    AvoidEmptyPicks,
    /// Once the greedy attempt at one of the state's outgoing transitions (a goal candidate)
    /// has left the RM where it was, the best action toward another transition of the state,
    /// ranked by the place network's values for each candidate, away from the picks that
    /// closed on nothing; when no other transition is open (one path, or every one tried),
    /// the argmax again, as the paper's policy (the block it needs may come free), leaving
    /// out only the picks that closed on bare table.
    KeepPaths,
}

impl PathRule {
    /// `repeat`, `avoid-empty-picks` or `keep-paths`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "repeat" => Ok(PathRule::Repeat),
            "avoid-empty-picks" => Ok(PathRule::AvoidEmptyPicks),
            "keep-paths" => Ok(PathRule::KeepPaths),
            other => Err(Error::Usage(format!(
                "path rule {other:?}: expected repeat (the paper's greedy policy), avoid-empty-picks or keep-paths"
            ))),
        }
    }

    /// The name `parse` reads.
    pub fn name(self) -> &'static str {
        match self {
            PathRule::Repeat => "repeat",
            PathRule::AvoidEmptyPicks => "avoid-empty-picks",
            PathRule::KeepPaths => "keep-paths",
        }
    }
}

/// The goal candidates (of `n`) the greedy action may aim at under `rule`, given the ones
/// whose attempt failed in this visit of the state: `None` for all of them (every rule but
/// keep-paths, no failure yet, or every candidate failed: try them all again).
pub fn open_candidates(rule: PathRule, n: usize, failed: &[usize]) -> Option<Vec<usize>> {
    if rule != PathRule::KeepPaths || failed.is_empty() {
        return None;
    }
    let open: Vec<usize> = (0..n).filter(|k| !failed.contains(k)).collect();
    (!open.is_empty()).then_some(open)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keep_paths_opens_the_transitions_that_have_not_failed_and_all_once_every_one_has() {
        // No failure yet, or another rule: the plain argmax over every candidate.
        assert_eq!(open_candidates(PathRule::KeepPaths, 3, &[]), None);
        assert_eq!(open_candidates(PathRule::AvoidEmptyPicks, 3, &[0]), None);
        assert_eq!(open_candidates(PathRule::Repeat, 3, &[0, 1]), None);
        // Place-3's first state: two failed, the third open.
        assert_eq!(
            open_candidates(PathRule::KeepPaths, 3, &[2, 0]),
            Some(vec![1])
        );
        // One path (Stack-2): its only transition failed; it is tried again.
        assert_eq!(open_candidates(PathRule::KeepPaths, 1, &[0]), None);
        assert_eq!(open_candidates(PathRule::KeepPaths, 2, &[1, 0]), None);
        for r in [
            PathRule::Repeat,
            PathRule::AvoidEmptyPicks,
            PathRule::KeepPaths,
        ] {
            assert_eq!(PathRule::parse(r.name()).unwrap(), r);
        }
        assert!(PathRule::parse("greedy")
            .unwrap_err()
            .to_string()
            .contains("keep-paths"));
    }
}

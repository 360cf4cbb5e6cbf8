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
    /// random goal candidate), else the greedy action, whose pick leaves out the
    /// neighbourhood of every pick in `avoid` (picks that closed on nothing since the scene
    /// last changed: the robot felt its gripper close on nothing, and the same greedy pick in
    /// the same scene would do it again). Returns the action and its candidate.
    pub fn act(
        &mut self,
        u: StateId,
        frame: ArrayView3<'_, u8>,
        eps: f64,
        avoid: &[(usize, usize)],
        rng: &mut ChaCha8Rng,
    ) -> Result<(PickPlace, usize)> {
        let goals = self.goals_of(u);
        if eps > 0.0 && rng.random::<f64>() < eps {
            let pick = self.mask.sample(rng);
            let place = self.mask.sample(rng);
            let goal = rng.random_range(0..goals.len());
            return Ok((
                PickPlace {
                    pick: pixel(pick),
                    place: pixel(place),
                },
                goal,
            ));
        }
        let gref: Vec<&Array3<u8>> = goals.iter().map(|g| g.as_ref()).collect();
        let q = self.qs[u.0].as_mut().ok_or_else(|| {
            Error::Usage(format!(
                "state u{} is a goal state: no action to choose",
                u.0
            ))
        })?;
        let (pick, place, goal) = q.greedy_avoiding(frame, &gref, &self.mask, avoid)?;
        Ok((
            PickPlace {
                pick: pixel(pick),
                place: pixel(place),
            },
            goal,
        ))
    }
}

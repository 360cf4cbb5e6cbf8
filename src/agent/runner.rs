//! One episode runner: an episode of an agent's environment from one seed, acting through a policy and handing every step to its caller; shared by training, evaluation and `rmi eval`.
use std::time::Instant;

use super::policy::{Choice, Memory};
use crate::env::{Env, Observation, Outcome, PickPlace, Step, WithRmState};
use crate::rm::StateId;
use crate::Result;

/// How an episode went. Placement error and success come from the last step's info (the
/// simulator's poses): they judge, and never reach the agent.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeEnd {
    /// The RM's rewards summed.
    pub total_reward: f64,
    /// Mean distance of the blocks to their goals at the end (m).
    pub placement_error: f64,
    /// Every block within the task's tolerance of its goal at the end.
    pub success: bool,
    /// Actions taken.
    pub steps: usize,
    /// Wall seconds in the environment's reset and steps (labeling included) and in choosing
    /// actions.
    pub env_s: f64,
    pub act_s: f64,
    /// The environment's perturbation of the episode, as its last info said: evaluation only.
    pub perturbation: Option<String>,
}

/// One step as the runner hands it over: the RM state it was taken in, the action and the
/// goal candidate it was chosen for, and what the environment returned.
pub struct StepSeen<'a> {
    pub u: StateId,
    pub action: PickPlace,
    pub goal: usize,
    pub step: &'a Step<WithRmState<Observation>>,
}

/// Chooses an action from the RM state, the observation and the episode's memory.
pub type Chooser<'a> = dyn FnMut(StateId, &Observation, &Memory) -> Result<Choice> + 'a;

/// Runs one episode of `env` from `seed`: `on_reset` sees the first observation, `act`
/// chooses each action (and its goal candidate) from the RM state, the observation and the
/// episode's [`Memory`], `on_step` sees each step; the episode ends when the environment
/// terminates (the RM's goal) or truncates it (the time limit).
pub fn run_episode<E>(
    env: &mut E,
    seed: u64,
    act: &mut Chooser<'_>,
    on_reset: &mut dyn FnMut(&Observation) -> Result<()>,
    on_step: &mut dyn FnMut(StepSeen<'_>) -> Result<()>,
) -> Result<EpisodeEnd>
where
    E: Env<Action = PickPlace, Obs = WithRmState<Observation>>,
{
    let mut end = EpisodeEnd {
        total_reward: 0.0,
        placement_error: f64::NAN,
        success: false,
        steps: 0,
        env_s: 0.0,
        act_s: 0.0,
        perturbation: None,
    };
    let t = Instant::now();
    let (obs, _) = env.reset(Some(seed))?;
    end.env_s += t.elapsed().as_secs_f64();
    on_reset(&obs.obs)?;
    let mut u = StateId(obs.rm_state);
    let mut current = obs.obs;
    let mut memory = Memory::default();
    loop {
        let t = Instant::now();
        let Choice {
            action,
            goal,
            greedy,
        } = act(u, &current, &memory)?;
        end.act_s += t.elapsed().as_secs_f64();
        let t = Instant::now();
        let step = env.step(&action)?;
        end.env_s += t.elapsed().as_secs_f64();
        end.steps += 1;
        end.total_reward += step.reward;
        // The gripper's own report, not the simulator's poses: a grasp that closed on nothing
        // left the scene as it was.
        if step.info.outcome == Some(Outcome::NothingGrasped) {
            let px = super::policy::row_col(action.pick);
            memory.empty_picks.push(px);
            if on_bare_table(&current.top_depth, px) {
                memory.bare_picks.push(px);
            }
        } else {
            memory.empty_picks.clear();
            memory.bare_picks.clear();
        }
        if step.obs.rm_state != u.0 {
            memory.failed_candidates.clear();
        } else if greedy && !memory.failed_candidates.contains(&goal) {
            memory.failed_candidates.push(goal);
        }
        end.perturbation.clone_from(&step.info.perturbation);
        on_step(StepSeen {
            u,
            action,
            goal,
            step: &step,
        })?;
        if step.terminated || step.truncated {
            end.placement_error = step.info.placement_error;
            end.success = step.info.success;
            return Ok(end);
        }
        u = StateId(step.obs.rm_state);
        current = step.obs.obs;
    }
}

/// Half the side (pixels) of the square of the top depth image [`on_bare_table`] looks at:
/// about 4 cm on the table, so it holds bare table beside any block.
const BARE_WINDOW: usize = 15;

/// Whether pixel `(row, col)` of a top depth image shows bare table: nothing in the square
/// around it lies more than [`BARE_MARGIN`] farther from the camera than it (a block's top
/// face is a block's height above the table beside it).
pub fn on_bare_table(depth: &ndarray::Array2<f32>, (r, c): (usize, usize)) -> bool {
    let (h, w) = depth.dim();
    if r >= h || c >= w {
        return false;
    }
    let d = depth[(r, c)];
    let (r0, r1) = (r.saturating_sub(BARE_WINDOW), (r + BARE_WINDOW).min(h - 1));
    let (c0, c1) = (c.saturating_sub(BARE_WINDOW), (c + BARE_WINDOW).min(w - 1));
    let farthest = depth
        .slice(ndarray::s![r0..=r1, c0..=c1])
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(f32::NEG_INFINITY, f32::max);
    farthest - d < BARE_MARGIN
}

/// Metres: less than this between a pixel's depth and the farthest around it is bare table.
pub const BARE_MARGIN: f32 = 0.015;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_raised_square_is_not_bare_table_and_the_table_beside_it_is() {
        // A table 1 m from the camera with a 5 cm block on it.
        let mut depth = ndarray::Array2::from_elem((64, 64), 1.0f32);
        depth.slice_mut(ndarray::s![20..30, 20..30]).fill(0.95);
        assert!(!on_bare_table(&depth, (25, 25)), "the block's top");
        assert!(on_bare_table(&depth, (50, 50)), "bare table");
        assert!(
            on_bare_table(&depth, (25, 32)),
            "the table right beside the block"
        );
        assert!(!on_bare_table(&depth, (64, 0)), "outside the image");
    }
}

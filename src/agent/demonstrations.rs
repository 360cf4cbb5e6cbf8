//! Demonstration transitions for the replay buffers: each recorded primitive's before and after top frames, its pick and place pixels, and the RM states the agent's labeling function assigns.
use std::sync::Arc;

use super::replay::{candidate_index, goal_candidates, Frame, FrameId, Transition};
use super::rm_source::AgentLabeler;
use crate::demo::{Dataset, Demo};
use crate::env::Outcome;
use crate::rm::{RewardMachine, StateId};
use crate::task::Task;
use crate::{Error, Result};

/// Checks that `data` holds demonstrations of `task` at the environment's image size.
pub fn check_dataset(data: &Dataset, task: &Task, size: usize) -> Result<()> {
    for d in &data.demos {
        if d.meta.task_spec != task.spec {
            return Err(Error::Usage(format!(
                "{}: a demonstration of task {:?}, but the agent trains on {:?}; pass --demos with recordings of this task (rmi demos --task {})",
                d.dir.join("meta.json").display(),
                d.meta.task,
                task.id,
                task.id
            )));
        }
        if d.meta.image_size != size {
            return Err(Error::Usage(format!(
                "{}: frames of {}x{} pixels, the environment renders {size}x{size}; record the demonstrations at the environment's size",
                d.dir.join("meta.json").display(),
                d.meta.image_size,
                d.meta.image_size
            )));
        }
    }
    Ok(())
}

/// The frame of rest just before primitive `k` of `demo` and the one just after it: the last
/// frame of each rest (the arm at its rest pose, as the environment observes after a step).
fn primitive_frames(demo: &Demo, k: usize) -> (usize, usize) {
    let m = &demo.meta;
    let last = m.num_frames.saturating_sub(1);
    // Rest r (0: the opening one, r: after sub-goal r) starts at `start`.
    let rest_end = |start: usize, r: usize| (start + m.rest_length(r)).saturating_sub(1).min(last);
    let before = if k == 0 {
        rest_end(0, 0)
    } else {
        rest_end(m.subgoal_frames[k - 1], k)
    };
    let after = m
        .subgoal_frames
        .get(k)
        .map_or(last, |&s| rest_end(s, k + 1));
    (before, after)
}

/// The demonstration transitions of every state: for each completed primitive, the RM
/// steps on `L(after frame)` exactly as the environment wrapper does after an action, so a
/// transition is `(s_before, u, a, delta_r(u, u'), s_after, u')`. Returns `(u, transition)`.
pub fn demo_transitions(
    data: &Dataset,
    task: &Task,
    rm: &RewardMachine,
    labeler: &mut AgentLabeler,
) -> Result<Vec<(StateId, Transition)>> {
    let mut out = Vec::new();
    for (d, demo) in data.demos.iter().enumerate() {
        let done = demo
            .meta
            .results
            .iter()
            .take_while(|r| r.outcome == Outcome::Done)
            .count()
            .min(demo.meta.subgoal_frames.len());
        let frames: Vec<(usize, usize)> = (0..done).map(|k| primitive_frames(demo, k)).collect();
        let afters: Vec<usize> = frames.iter().map(|f| f.1).collect();
        let labels = labeler.label_demo(task, demo, &afters)?;
        let mut u = rm.initial();
        for (k, ((before, after), l)) in frames.into_iter().zip(labels).enumerate() {
            if rm.is_goal(u) {
                break;
            }
            let step = rm.step(u, &l)?;
            let candidates = goal_candidates(rm, u)?;
            let t = Transition {
                s: Frame {
                    id: FrameId::Demo {
                        demo: d,
                        frame: before,
                    },
                    rgb: Arc::new(demo.frame("top", before)?),
                },
                action: demo.meta.results[k].action,
                goal: candidate_index(&candidates, step.next, 0),
                reward: step.reward,
                next: Frame {
                    id: FrameId::Demo {
                        demo: d,
                        frame: after,
                    },
                    rgb: Arc::new(demo.frame("top", after)?),
                },
                next_state: step.next,
                terminated: step.done,
                labels: l,
                place_executed: true,
                demo: true,
            };
            out.push((u, t));
            u = step.next;
        }
    }
    Ok(out)
}

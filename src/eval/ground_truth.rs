//! Maps an inferred reward machine onto the ground truth of its demonstrations through the simulator's object poses at each prototype frame.
use crate::demo::Dataset;
use crate::rm::{RewardMachine, StateId};
use crate::task::Task;

/// How one inferred state was matched.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StateMatch {
    pub inferred: usize,
    /// The ground-truth state whose configuration is closest to the prototype's object
    /// poses, when within the task's proposition threshold.
    pub ground_truth: Option<usize>,
    /// Placement error (m) between the prototype frame and that configuration.
    pub placement_error: f64,
}

/// The ground-truth RM of the dataset's task and, for each inferred state, the
/// ground-truth state it stands for: the state whose configuration (for that
/// demonstration's start layout) has the smallest placement error to the object poses
/// at the prototype frame, if below the task's proposition threshold (eq. of the paper's
/// ground-truth propositions).
pub fn map_to_ground_truth(
    inferred: &RewardMachine,
    data: &Dataset,
) -> crate::eval::Result<(Task, Vec<StateMatch>)> {
    let first = &data.demos[0];
    let task = Task::new(&first.meta.task, first.meta.task_spec.clone())?;
    let mut matches = Vec::new();
    for (u, s) in inferred.states() {
        let Some(p) = s.prototype else {
            matches.push(StateMatch {
                inferred: u.0,
                ground_truth: None,
                placement_error: f64::INFINITY,
            });
            continue;
        };
        let demo = data.demos.get(p.demo).ok_or_else(|| {
            crate::eval::Error::Prototype(format!(
                "state u{} has its prototype in demonstration {}, but {} holds {} demonstrations: compare against the dataset it was inferred from",
                u.0, p.demo, data.dir.display(), data.demos.len()
            ))
        })?;
        if p.frame >= demo.meta.num_frames {
            return Err(crate::eval::Error::Prototype(format!(
                "state u{}: prototype frame {} is beyond the {} frames of {}",
                u.0,
                p.frame,
                demo.meta.num_frames,
                demo.dir.display()
            )));
        }
        let pos = demo.positions(p.frame);
        let starts = demo.positions(0);
        let best = task
            .reward_machine()
            .states()
            .map(|(g, _)| {
                (
                    g,
                    Task::placement_error(&pos, &task.configuration(g, &starts)),
                )
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("a task RM has states");
        let ok = best.1 < task.spec.proposition_threshold;
        matches.push(StateMatch {
            inferred: u.0,
            ground_truth: ok.then_some(best.0 .0),
            placement_error: best.1,
        });
    }
    Ok((task, matches))
}

/// The mapping in the form [`super::compare::compare`] takes.
pub fn mapping_of(matches: &[StateMatch]) -> Vec<Option<StateId>> {
    matches
        .iter()
        .map(|m| m.ground_truth.map(StateId))
        .collect()
}

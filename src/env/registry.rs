//! Environment ids (`rmi/Place3-v0`, ...): each built-in task's pick-and-place environment with its ground-truth reward machine (shaped) and a time limit.
use super::{EnvConfig, GroundTruthLabeler, PickPlaceEnv, RewardMachineEnv, TimeLimit};
use crate::task::Task;

/// A registered environment: the task's [`PickPlaceEnv`], the ground-truth RM with
/// potential-based shaping (eq. 6-7, [`DEFAULT_GAMMA`]) on the ground-truth labeling
/// function, truncated after [`max_steps`] actions.
pub type RegisteredEnv = TimeLimit<RewardMachineEnv<PickPlaceEnv, GroundTruthLabeler>>;

/// Discount factor of the shaping of registered environments.
pub const DEFAULT_GAMMA: f64 = 0.9;

/// Actions per episode of a task with `blocks` blocks: three attempts per block.
pub fn max_steps(blocks: usize) -> usize {
    3 * blocks
}

/// The ids of every registered environment.
pub fn ids() -> Vec<String> {
    Task::builtin_ids()
        .iter()
        .filter_map(|t| Task::load(t).ok())
        .map(|t| t.env_id())
        .collect()
}

/// The task behind an env id (`rmi/Place3-v0` -> `place3`).
pub fn task_of(id: &str) -> crate::env::Result<Task> {
    for t in Task::builtin_ids() {
        let task = Task::load(t)?;
        if task.env_id() == id {
            return Ok(task);
        }
    }
    Err(super::Error::UnknownId {
        id: id.into(),
        known: ids().join(", "),
    })
}

/// Makes a registered environment with the default configuration.
pub fn make(id: &str) -> crate::env::Result<RegisteredEnv> {
    make_with(id, EnvConfig::default())
}

/// Makes a registered environment with a given configuration. Its episodes end on the
/// reward machine's goal state alone (or the time limit): `cfg.end_on_success` is turned off,
/// so the simulator's pose-based success, which can come while the machine has not reached its
/// goal, never ends an episode the machine goes on with.
pub fn make_with(id: &str, mut cfg: EnvConfig) -> crate::env::Result<RegisteredEnv> {
    cfg.end_on_success = false;
    let task = task_of(id)?;
    let rm = task.reward_machine().clone().with_shaping(DEFAULT_GAMMA)?;
    let steps = max_steps(task.num_blocks());
    TimeLimit::new(
        RewardMachineEnv::new(PickPlaceEnv::new(task, cfg)?, rm, GroundTruthLabeler),
        steps,
    )
}

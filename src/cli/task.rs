//! Task arguments of the command line: a built-in task name or a task file, and its start scene.
use rmi::scene::SceneSpec;
use rmi::task::Task;
use rmi::Result;

/// The default task of the main job.
pub const DEFAULT_TASK: &str = "pyramid3";

/// The start scene of a task (built-in name or `.toml` path), optionally jittered.
pub fn scene_jittered(name: &str, seed: u64, jitter: f64) -> Result<SceneSpec> {
    Ok(Task::load(name)?.scene(seed, jitter)?)
}

/// The fixed start scene of a task.
pub fn scene(name: &str) -> Result<SceneSpec> {
    scene_jittered(name, 0, 0.0)
}

//! Task arguments of the command line: a built-in task name or a task file, and its start scene.
use rmi::scene::SceneSpec;
use rmi::task::Task;
use rmi::Result;

/// The default task of the main job.
pub const DEFAULT_TASK: &str = "pyramid3";

/// The start scene of a task (built-in name or `.toml` path) drawn with `seed` from its
/// start distribution of radius `radius` (0: the task's layout).
pub fn scene_drawn(name: &str, seed: u64, radius: f64) -> Result<SceneSpec> {
    Ok(Task::load(name)?.scene(seed, radius)?)
}

/// The fixed start scene of a task.
pub fn scene(name: &str) -> Result<SceneSpec> {
    scene_drawn(name, 0, 0.0)
}

/// `--jitter`, the old name of `--start-radius`: accepted by the parser only to be refused
/// with a pointer to the new name (its meaning changed from a square to a disc).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RenamedJitter {
    #[arg(
        long = "jitter",
        hide = true,
        value_name = "M",
        allow_hyphen_values = true
    )]
    jitter: Option<String>,
}

impl RenamedJitter {
    /// An error when `--jitter` was given.
    pub fn refuse(&self) -> Result<()> {
        match &self.jitter {
            None => Ok(()),
            Some(v) => Err(rmi::Error::Usage(format!(
                "--jitter was renamed --start-radius: pass --start-radius {v} (metres; every block's start is drawn uniformly in a disc of that radius around the task's start)"
            ))),
        }
    }
}

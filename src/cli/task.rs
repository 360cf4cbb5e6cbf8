//! Task names accepted on the command line and the workcell scene each one starts from.
use crate::scene::SceneSpec;
use crate::{Error, Result};

/// The paper's five tasks, by their names (case and dashes ignored: `Place-3`, `place3`).
pub const TASKS: [(&str, usize); 5] = [
    ("stack2", 2),
    ("place2", 2),
    ("pyramid3", 3),
    ("stack3", 3),
    ("place3", 3),
];

/// The default task of the main job.
pub const DEFAULT_TASK: &str = "pyramid3";

/// The canonical name of a task (`Place-3` -> `place3`), or a usage error listing them.
pub fn canonical(name: &str) -> Result<&'static str> {
    let key: String = name
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect::<String>()
        .to_ascii_lowercase();
    TASKS
        .iter()
        .find(|(n, _)| *n == key)
        .map(|(n, _)| *n)
        .ok_or_else(|| {
            Error::Usage(format!(
                "unknown task {name:?}: choose one of {}",
                TASKS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
            ))
        })
}

/// The initial scene of a task: its blocks in the default layout.
pub fn scene(name: &str) -> Result<SceneSpec> {
    scene_jittered(name, 0, 0.0)
}

/// The initial scene of a task with each block shifted in x and y by up to `jitter`
/// metres, drawn from a ChaCha8 RNG seeded with `seed` (`jitter = 0`: the fixed layout).
pub fn scene_jittered(name: &str, seed: u64, jitter: f64) -> Result<SceneSpec> {
    use rand::{Rng, SeedableRng};
    if !(0.0..=0.02).contains(&jitter) {
        return Err(Error::Usage(format!(
            "--jitter {jitter} m is out of range: use 0..=0.02"
        )));
    }
    let name = canonical(name)?;
    let n = TASKS
        .iter()
        .find(|(t, _)| *t == name)
        .map(|(_, n)| *n)
        .unwrap_or(3);
    let mut spec = SceneSpec::with_blocks(n);
    if jitter > 0.0 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        for b in &mut spec.blocks {
            b.pos[0] += rng.random_range(-jitter..=jitter);
            b.pos[1] += rng.random_range(-jitter..=jitter);
        }
    }
    Ok(spec)
}

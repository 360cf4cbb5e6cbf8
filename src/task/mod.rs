//! Tasks as data: blocks, start layout, goal poses and the partial order of sub-goals, with the ground-truth reward machine each one defines.
//!
//! A task file (`tasks/*.toml`, see `tasks/place3.toml`) lists the blocks, each with a
//! start position on the table and a goal position, and `before` pairs: `["a", "b"]` means
//! block `a` must reach its goal before block `b` does. Sub-goal `i` is "block `i` is at
//! its goal". The ground-truth RM has one state per reachable set of achieved sub-goals
//! ([`RewardMachine::from_subgoal_order`]); the configuration of a state puts the achieved
//! blocks at their goals and the others at their start, and the state's proposition is
//! true when the placement error to that configuration (the mean distance of every block
//! to its position there) is below `proposition_threshold` (0.05 m, as in the paper).
use std::path::Path;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::rm::{PropositionId, RewardMachine, StateId};
use crate::scene::{BlockSpec, SceneSpec, BLOCK_HALF_SIZE, PALETTE, TABLE_TOP_Z};

/// The built-in task files, embedded so the binary works from any directory.
const BUILTIN: [(&str, &str); 5] = [
    ("stack2", include_str!("../../tasks/stack2.toml")),
    ("place2", include_str!("../../tasks/place2.toml")),
    ("pyramid3", include_str!("../../tasks/pyramid3.toml")),
    ("stack3", include_str!("../../tasks/stack3.toml")),
    ("place3", include_str!("../../tasks/place3.toml")),
];

/// `Result` with this module's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of task files.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("cannot parse task file {source_name}: {message}")]
    Parse {
        source_name: String,
        message: String,
    },
    #[error("task {task}: {message}")]
    Invalid { task: String, message: String },
    #[error("unknown task {name:?}: use one of {} or the path of a task file (.toml)", known.join(", "))]
    Unknown { name: String, known: Vec<String> },
    /// A start radius that is no distance or too large a one.
    #[error("start radius {radius} m is out of range: use 0..={max} (metres)", max = MAX_START_RADIUS)]
    BadStartRadius { radius: f64 },
    #[error("{context}: {source}")]
    Io {
        context: String,
        #[source]
        source: std::io::Error,
    },
    /// The task's ground-truth RM could not be built.
    #[error(transparent)]
    Rm(#[from] crate::rm::Error),
    /// The task's scene is not a valid workcell.
    #[error(transparent)]
    Scene(#[from] crate::scene::Error),
    /// The reachability check's kinematic model failed.
    #[error(transparent)]
    Robot(#[from] crate::robot::Error),
}

/// One block of a task file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskBlock {
    /// Label, and colour when `rgba` is absent (a palette name: red, green, blue, yellow,
    /// magenta, cyan).
    pub name: String,
    /// Explicit colour, RGBA in 0..1.
    #[serde(default)]
    pub rgba: Option<[f32; 4]>,
    /// Edge length of the cube in metres.
    #[serde(default = "default_size")]
    pub size: f64,
    /// Start position (x, y) on the table.
    pub start: [f64; 2],
    /// Goal position of the block's centre (x, y, z).
    pub goal: [f64; 3],
}

fn default_size() -> f64 {
    2.0 * BLOCK_HALF_SIZE
}
fn default_threshold() -> f64 {
    0.05
}
fn default_success() -> f64 {
    0.02
}

/// A task file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskSpec {
    /// Display name, e.g. `Place-3`.
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub blocks: Vec<TaskBlock>,
    /// Ordering constraints: `[a, b]` = block `a` reaches its goal before block `b`.
    #[serde(default)]
    pub before: Vec<[String; 2]>,
    /// Placement error below which a ground-truth proposition holds (metres).
    #[serde(default = "default_threshold")]
    pub proposition_threshold: f64,
    /// Distance within which every block must end for an episode to succeed (metres).
    #[serde(default = "default_success")]
    pub success_tolerance: f64,
    /// Radius of the start distribution (metres): each episode draws every block's start
    /// uniformly in a disc of this radius around its `start`. Absent:
    /// [`DEFAULT_START_RADIUS`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_radius: Option<f64>,
}

/// The start distribution's radius when neither the task file nor the caller gives one
/// (metres): every block uniform in a 3 cm disc around its task start.
pub const DEFAULT_START_RADIUS: f64 = 0.03;

/// The largest start radius accepted (metres).
pub const MAX_START_RADIUS: f64 = 0.08;

/// The gap kept between two blocks of a drawn layout (metres): their centres lie at least
/// the wider one's edge plus this apart, so the fingers, which close along x, fit between them.
pub const START_MARGIN: f64 = 0.01;

/// Layouts drawn before a start radius is refused as one whose discs leave no room.
const START_DRAWS: usize = 1000;

/// A validated task with its ground-truth reward machine.
#[derive(Debug, Clone)]
pub struct Task {
    /// Short identifier (`place3`), from the file name.
    pub id: String,
    pub spec: TaskSpec,
    before: Vec<(usize, usize)>,
    /// For each RM state (index = `StateId.0`), the achieved sub-goals.
    achieved: Vec<Vec<usize>>,
    rm: RewardMachine,
}

impl Task {
    /// A built-in task by name (`Place-3`, `place3`: case and dashes ignored), or a task file.
    pub fn load(name_or_path: &str) -> Result<Task> {
        if name_or_path.ends_with(".toml") || Path::new(name_or_path).is_file() {
            return Task::from_file(name_or_path);
        }
        let key = canonical_name(name_or_path);
        match BUILTIN.iter().find(|(n, _)| *n == key) {
            Some((id, text)) => Task::from_toml(id, text, &format!("tasks/{id}.toml")),
            None => Err(Error::Unknown {
                name: name_or_path.into(),
                known: BUILTIN.iter().map(|(n, _)| n.to_string()).collect(),
            }),
        }
    }

    /// The ids of the built-in tasks.
    pub fn builtin_ids() -> Vec<&'static str> {
        BUILTIN.iter().map(|(n, _)| *n).collect()
    }

    /// Loads a task file; its id is the file stem.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Task> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            context: format!("reading task file {}", path.display()),
            source,
        })?;
        let id = path
            .file_stem()
            .map(|s| canonical_name(&s.to_string_lossy()))
            .unwrap_or_default();
        Task::from_toml(&id, &text, &path.display().to_string())
    }

    /// Parses and validates a task from TOML text.
    pub fn from_toml(id: &str, text: &str, source_name: &str) -> Result<Task> {
        let spec: TaskSpec = toml::from_str(text).map_err(|e| Error::Parse {
            source_name: source_name.into(),
            message: e.to_string(),
        })?;
        Task::new(id, spec)
    }

    /// Validates a spec and builds its ground-truth RM.
    pub fn new(id: &str, spec: TaskSpec) -> Result<Task> {
        let invalid = |message: String| Error::Invalid {
            task: spec.name.clone(),
            message,
        };
        if spec.blocks.is_empty() {
            return Err(invalid("a task needs at least one block".into()));
        }
        for b in &spec.blocks {
            let numbers = b
                .start
                .iter()
                .chain(&b.goal)
                .copied()
                .chain([b.size])
                .chain(b.rgba.iter().flatten().map(|&c| c as f64));
            if numbers.into_iter().any(|v| !v.is_finite()) {
                return Err(invalid(format!(
                    "block {:?} has a number that is not finite (NaN or infinite) in its start, goal, size or rgba",
                    b.name
                )));
            }
        }
        if !(spec.proposition_threshold.is_finite() && spec.success_tolerance.is_finite()) {
            return Err(invalid(
                "proposition_threshold and success_tolerance must be finite numbers".into(),
            ));
        }
        for (i, b) in spec.blocks.iter().enumerate() {
            if spec.blocks[..i].iter().any(|o| o.name == b.name) {
                return Err(invalid(format!("two blocks are named {:?}", b.name)));
            }
            if b.rgba.is_none() && !PALETTE.iter().any(|(n, _)| *n == b.name) {
                return Err(invalid(format!(
                    "block {:?} has no rgba and is not a palette colour ({})",
                    b.name,
                    PALETTE
                        .iter()
                        .map(|(n, _)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            if b.goal[2] < TABLE_TOP_Z + 0.5 * b.size - 1e-9 {
                return Err(invalid(format!(
                    "block {:?} has its goal below the table top",
                    b.name
                )));
            }
        }
        if !(spec.proposition_threshold > 0.0 && spec.success_tolerance > 0.0) {
            return Err(invalid(
                "proposition_threshold and success_tolerance must be positive".into(),
            ));
        }
        let index = |n: &str| {
            spec.blocks
                .iter()
                .position(|b| b.name == n)
                .ok_or_else(|| invalid(format!("`before` names {n:?}, which is not a block")))
        };
        let mut before = Vec::new();
        for [a, b] in &spec.before {
            before.push((index(a)?, index(b)?));
        }
        let names: Vec<&str> = spec.blocks.iter().map(|b| b.name.as_str()).collect();
        let rm = RewardMachine::from_subgoal_order(&names, &before)?;
        let achieved = crate::rm::subgoal_sets(names.len(), &before)?;
        let task = Task {
            id: id.to_string(),
            spec,
            before,
            achieved,
            rm,
        };
        // The start scene must be valid (inside the workspace, no overlaps).
        crate::scene::workcell_xml(&task.scene(0, 0.0)?)?;
        task.check_configurations()?;
        task.check_reachable()?;
        if let Some(r) = task.spec.start_radius {
            task.check_start_region(r, "start_radius")?;
            task.scene(0, r)?;
        }
        Ok(task)
    }

    /// Every RM state's configuration (the blocks of its achieved sub-goals at their goals,
    /// the others at their starts) is a valid scene: inside the workspace, no two blocks in
    /// one place (a goal on another block's start would be a place into an occupied spot).
    fn check_configurations(&self) -> Result<()> {
        let starts = self.scene(0, 0.0)?;
        let start_pos: Vec<Vector3<f64>> =
            starts.blocks.iter().map(|b| Vector3::from(b.pos)).collect();
        for u in 0..self.achieved.len() {
            let mut spec = starts.clone();
            for (b, p) in spec
                .blocks
                .iter_mut()
                .zip(self.configuration(StateId(u), &start_pos))
            {
                b.pos = [p.x, p.y, p.z];
            }
            spec.validate().map_err(|e| Error::Invalid {
                task: self.spec.name.clone(),
                message: format!(
                    "the configuration with {} at their goals is not a valid scene: {e}",
                    self.names_of(&self.achieved[u])
                ),
            })?;
        }
        Ok(())
    }

    fn names_of(&self, blocks: &[usize]) -> String {
        if blocks.is_empty() {
            return "no block".into();
        }
        blocks
            .iter()
            .map(|&i| self.spec.blocks[i].name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The arm can grasp every block at its start and release it at its goal: the inverse
    /// kinematics of the kinematic twin solves the top-down hand poses at each point and
    /// at the skills' approach height above it, from the home pose.
    fn check_reachable(&self) -> Result<()> {
        self.check_reachable_with(&crate::robot::IkConfig::default())
    }

    fn check_reachable_with(&self, ik: &crate::robot::IkConfig) -> Result<()> {
        use crate::robot::{top_down, ArmQ, Kinematics, SkillConfig, GRASP_YAW};
        let mut kin = Kinematics::new()?;
        let home = ArmQ::from(crate::scene::HOME_ARM_QPOS);
        let above = Vector3::new(0.0, 0.0, SkillConfig::default().approach_height);
        let starts = self.scene(0, 0.0)?;
        for (b, s) in self.spec.blocks.iter().zip(&starts.blocks) {
            for (what, p) in [
                ("start", Vector3::from(s.pos)),
                ("goal", Vector3::from(b.goal)),
            ] {
                for target in [p, p + above] {
                    if let Err(e) = kin.solve(&top_down(target, GRASP_YAW), &home, ik) {
                        return Err(Error::Invalid {
                            task: self.spec.name.clone(),
                            message: format!(
                                "the arm cannot reach block {:?}'s {what} ({:.3}, {:.3}, {:.3}) with the hand pointing down: {e}; move it closer to the robot base (the workspace is x {:.2}..{:.2}, y {:.2}..{:.2} m)",
                                b.name, p.x, p.y, p.z,
                                crate::scene::WORKSPACE_MIN[0], crate::scene::WORKSPACE_MAX[0],
                                crate::scene::WORKSPACE_MIN[1], crate::scene::WORKSPACE_MAX[1],
                            ),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// The ground-truth reward machine.
    pub fn reward_machine(&self) -> &RewardMachine {
        &self.rm
    }

    /// Number of blocks (= sub-goals).
    pub fn num_blocks(&self) -> usize {
        self.spec.blocks.len()
    }

    /// The ordering constraints as index pairs.
    pub fn before(&self) -> &[(usize, usize)] {
        &self.before
    }

    /// The sub-goals achieved in RM state `u`.
    pub fn achieved(&self, u: StateId) -> &[usize] {
        &self.achieved[u.0]
    }

    /// Every valid order of sub-goals (the linear extensions of the partial order).
    pub fn orders(&self) -> Vec<Vec<usize>> {
        linear_extensions(self.num_blocks(), &self.before)
    }

    /// The env id of the task (`rmi/Place3-v0`).
    pub fn env_id(&self) -> String {
        let stem: String = self
            .spec
            .name
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect();
        format!("rmi/{stem}-v0")
    }

    /// The start distribution's radius: the task file's `start_radius`, else
    /// [`DEFAULT_START_RADIUS`].
    pub fn start_radius(&self) -> f64 {
        self.spec.start_radius.unwrap_or(DEFAULT_START_RADIUS)
    }

    /// The start scene drawn with `seed` from the start distribution of radius `radius`
    /// (metres): each block uniform in the disc of that radius around its task start, no two
    /// centres closer than the wider block's edge plus [`START_MARGIN`], every block inside
    /// the workspace (the top camera's table region); layouts breaking a rule are drawn
    /// again. Radius 0 is the task's exact layout for every seed.
    pub fn scene(&self, seed: u64, radius: f64) -> Result<SceneSpec> {
        use rand::{Rng, SeedableRng};
        check_start_radius(radius)?;
        let mut spec = SceneSpec::with_blocks(self.num_blocks());
        spec.blocks = self
            .spec
            .blocks
            .iter()
            .map(|b| {
                let rgba = b.rgba.unwrap_or_else(|| {
                    PALETTE
                        .iter()
                        .find(|(n, _)| *n == b.name)
                        .map(|(_, c)| *c)
                        .unwrap_or([0.5, 0.5, 0.5, 1.0])
                });
                BlockSpec {
                    name: b.name.clone(),
                    rgba,
                    half_size: 0.5 * b.size,
                    pos: [b.start[0], b.start[1], TABLE_TOP_Z + 0.5 * b.size],
                }
            })
            .collect();
        if radius == 0.0 {
            return Ok(spec);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut last = String::new();
        for _ in 0..START_DRAWS {
            let mut drawn = spec.clone();
            for (d, b) in drawn.blocks.iter_mut().zip(&self.spec.blocks) {
                // Uniform in the disc: the radius as the square root of a uniform draw.
                let r = radius * rng.random::<f64>().sqrt();
                let a = std::f64::consts::TAU * rng.random::<f64>();
                d.pos[0] = b.start[0] + r * a.cos();
                d.pos[1] = b.start[1] + r * a.sin();
            }
            match self.layout_problem(&drawn) {
                None => return Ok(drawn),
                Some(p) => last = p,
            }
        }
        Err(Error::Invalid {
            task: self.spec.name.clone(),
            message: format!(
                "no valid start layout in {START_DRAWS} draws with start radius {radius} m (seed {seed}; the last one: {last}); give a smaller radius (--start-radius, or start_radius in the task file) or space the blocks' starts further apart"
            ),
        })
    }

    /// What is wrong with a drawn start layout: two blocks too close for the fingers, or a
    /// block outside the workspace.
    fn layout_problem(&self, spec: &SceneSpec) -> Option<String> {
        let b = &spec.blocks;
        for i in 0..b.len() {
            for j in i + 1..b.len() {
                let d = ((b[i].pos[0] - b[j].pos[0]).powi(2) + (b[i].pos[1] - b[j].pos[1]).powi(2))
                    .sqrt();
                let least = 2.0 * b[i].half_size.max(b[j].half_size) + START_MARGIN;
                if d < least {
                    return Some(format!(
                        "{} and {} {:.3} m apart, closer than {least:.3} m",
                        b[i].name, b[j].name, d
                    ));
                }
            }
        }
        spec.validate().err().map(|e| e.to_string())
    }

    /// Every start the distribution of radius `radius` can draw is inside the workspace and
    /// reachable with the hand pointing down: the discs' four extreme points of every block,
    /// and the approach pose above each, solve the inverse kinematics. `field` names where the
    /// radius came from, for the error.
    pub fn check_start_region(&self, radius: f64, field: &str) -> Result<()> {
        use crate::robot::{top_down, ArmQ, Kinematics, SkillConfig, GRASP_YAW};
        check_start_radius(radius).map_err(|_| Error::Invalid {
            task: self.spec.name.clone(),
            message: format!(
                "{field} = {radius} is out of range: use 0..={MAX_START_RADIUS} (metres)"
            ),
        })?;
        if radius == 0.0 {
            return Ok(());
        }
        let ik = crate::robot::IkConfig::default();
        let mut kin = Kinematics::new()?;
        let home = ArmQ::from(crate::scene::HOME_ARM_QPOS);
        let above = Vector3::new(0.0, 0.0, SkillConfig::default().approach_height);
        for b in &self.spec.blocks {
            let h = 0.5 * b.size;
            for (dx, dy) in [(radius, 0.0), (-radius, 0.0), (0.0, radius), (0.0, -radius)] {
                let p = Vector3::new(b.start[0] + dx, b.start[1] + dy, TABLE_TOP_Z + h);
                let inside = (0..2).all(|k| {
                    p[k] - h >= crate::scene::WORKSPACE_MIN[k] - 1e-12
                        && p[k] + h <= crate::scene::WORKSPACE_MAX[k] + 1e-12
                });
                let problem = if !inside {
                    Some(format!(
                        "outside the workspace (x {:.2}..{:.2}, y {:.2}..{:.2} m)",
                        crate::scene::WORKSPACE_MIN[0],
                        crate::scene::WORKSPACE_MAX[0],
                        crate::scene::WORKSPACE_MIN[1],
                        crate::scene::WORKSPACE_MAX[1]
                    ))
                } else {
                    [p, p + above].iter().find_map(|t| {
                        kin.solve(&top_down(*t, GRASP_YAW), &home, &ik)
                            .err()
                            .map(|e| format!("out of the arm's reach ({e})"))
                    })
                };
                if let Some(problem) = problem {
                    return Err(Error::Invalid {
                        task: self.spec.name.clone(),
                        message: format!(
                            "{field} = {radius}: block {:?} can start at ({:.3}, {:.3}), {problem}; give a smaller radius or move its start",
                            b.name, p.x, p.y
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Goal positions of the blocks.
    pub fn goals(&self) -> Vec<Vector3<f64>> {
        self.spec
            .blocks
            .iter()
            .map(|b| Vector3::from(b.goal))
            .collect()
    }

    /// The block positions of RM state `u`'s configuration, for an episode that started
    /// with the blocks at `starts`.
    pub fn configuration(&self, u: StateId, starts: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        let done = &self.achieved[u.0];
        (0..self.num_blocks())
            .map(|i| {
                if done.contains(&i) {
                    Vector3::from(self.spec.blocks[i].goal)
                } else {
                    starts[i]
                }
            })
            .collect()
    }

    /// Placement error: the mean distance of every block to its position in `target`.
    pub fn placement_error(positions: &[Vector3<f64>], target: &[Vector3<f64>]) -> f64 {
        positions
            .iter()
            .zip(target)
            .map(|(p, t)| (p - t).norm())
            .sum::<f64>()
            / positions.len().max(1) as f64
    }

    /// Placement error to the final goal.
    pub fn goal_error(&self, positions: &[Vector3<f64>]) -> f64 {
        Task::placement_error(positions, &self.goals())
    }

    /// Whether every block is within `success_tolerance` of its goal.
    pub fn success(&self, positions: &[Vector3<f64>]) -> bool {
        positions
            .iter()
            .zip(self.goals())
            .all(|(p, g)| (p - g).norm() < self.spec.success_tolerance)
    }

    /// The ground-truth labeling function: the propositions of the states whose
    /// configuration is within `proposition_threshold` of `positions` (placement error).
    pub fn true_propositions(
        &self,
        positions: &[Vector3<f64>],
        starts: &[Vector3<f64>],
    ) -> Vec<PropositionId> {
        self.rm
            .states()
            .filter(|(u, _)| {
                Task::placement_error(positions, &self.configuration(*u, starts))
                    < self.spec.proposition_threshold
            })
            .filter_map(|(_, s)| s.proposition)
            .collect()
    }
}

/// A start radius must be a distance in `0..=MAX_START_RADIUS`.
pub fn check_start_radius(radius: f64) -> Result<()> {
    if radius.is_finite() && (0.0..=MAX_START_RADIUS).contains(&radius) {
        Ok(())
    } else {
        Err(Error::BadStartRadius { radius })
    }
}

/// `Place-3` -> `place3`.
pub fn canonical_name(name: &str) -> String {
    name.chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect::<String>()
        .to_ascii_lowercase()
}

/// All orders of `0..n` respecting `before` (pairs `(a, b)`: `a` comes before `b`).
pub fn linear_extensions(n: usize, before: &[(usize, usize)]) -> Vec<Vec<usize>> {
    fn go(n: usize, before: &[(usize, usize)], prefix: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
        if prefix.len() == n {
            out.push(prefix.clone());
            return;
        }
        for g in 0..n {
            let ready =
                !prefix.contains(&g) && before.iter().all(|&(a, b)| b != g || prefix.contains(&a));
            if ready {
                prefix.push(g);
                go(n, before, prefix, out);
                prefix.pop();
            }
        }
    }
    let mut out = Vec::new();
    go(n, before, &mut Vec::new(), &mut out);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_tasks_have_the_papers_rm_sizes_and_orders() {
        let expect = [
            ("stack2", 3, 1),
            ("place2", 4, 2),
            ("pyramid3", 5, 2),
            ("stack3", 4, 1),
            ("place3", 8, 6),
        ];
        for (id, states, orders) in expect {
            let t = Task::load(id).unwrap();
            assert_eq!(t.reward_machine().num_states(), states, "{id}");
            assert_eq!(t.orders().len(), orders, "{id}");
        }
        assert_eq!(Task::load("Place-3").unwrap().env_id(), "rmi/Place3-v0");
    }

    #[test]
    fn ground_truth_propositions_are_mutually_exclusive_at_every_configuration() {
        for id in Task::builtin_ids() {
            let t = Task::load(id).unwrap();
            let starts: Vec<_> = t
                .scene(0, 0.0)
                .unwrap()
                .blocks
                .iter()
                .map(|b| Vector3::from(b.pos))
                .collect();
            for (u, s) in t.reward_machine().states() {
                let conf = t.configuration(u, &starts);
                let props = t.true_propositions(&conf, &starts);
                assert_eq!(props, vec![s.proposition.unwrap()], "{id}: state {u:?}");
            }
            let goal = t.goals();
            assert!(t.success(&goal) && t.goal_error(&goal) == 0.0);
            assert!(!t.success(&starts));
        }
    }

    #[test]
    fn bad_task_files_name_the_problem() {
        let e = Task::from_toml("x", "name = 'X'\nblocks = []", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least one block"), "{e}");
        let e = Task::from_toml(
            "x",
            "name = 'X'\n[[blocks]]\nname='red'\nstart=[0.5,0]\n",
            "x.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("x.toml") && e.contains("goal"), "{e}");
        let text = "name='X'\nbefore=[['red','pink']]\n[[blocks]]\nname='red'\nstart=[0.5,0]\ngoal=[0.4,0,0.025]\n";
        let e = Task::from_toml("x", text, "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("pink"), "{e}");
        let cyc = "name='X'\nbefore=[['red','green'],['green','red']]\n[[blocks]]\nname='red'\nstart=[0.5,0.1]\ngoal=[0.4,0,0.025]\n[[blocks]]\nname='green'\nstart=[0.5,-0.1]\ngoal=[0.4,0,0.075]\n";
        assert!(Task::from_toml("x", cyc, "x.toml")
            .unwrap_err()
            .to_string()
            .contains("cycle"));
        assert!(Task::load("stack9")
            .unwrap_err()
            .to_string()
            .contains("place3"));
    }

    /// A two-block task file with `red`'s goal replaced.
    fn with_red_goal(goal: &str) -> String {
        format!(
            "name = 'T'\n[[blocks]]\nname = 'red'\nstart = [0.62, 0.10]\ngoal = {goal}\n\
             [[blocks]]\nname = 'green'\nstart = [0.62, -0.10]\ngoal = [0.40, 0.10, 0.025]\n"
        )
    }

    #[test]
    fn task_files_with_impossible_goals_are_refused() {
        // The control: the same file with a reachable goal loads.
        Task::from_toml("t", &with_red_goal("[0.40, -0.10, 0.025]"), "t.toml").unwrap();
        let err = |goal: &str| {
            Task::from_toml("t", &with_red_goal(goal), "t.toml")
                .unwrap_err()
                .to_string()
        };
        let e = err("[nan, -0.10, 0.025]");
        assert!(e.contains("not finite") && e.contains("red"), "{e}");
        let e = err("[inf, -0.10, 0.025]");
        assert!(e.contains("not finite"), "{e}");
        // 3 m away: outside the workspace.
        let e = err("[3.0, -0.10, 0.025]");
        assert!(e.contains("workspace") && e.contains("red"), "{e}");
        // On green's start: the configuration with red placed has two blocks in one spot.
        let e = err("[0.62, -0.10, 0.025]");
        assert!(
            e.contains("overlap") && e.contains("red at their goals"),
            "{e}"
        );
        // High above the table, inside the workspace's footprint, but out of the arm's reach
        // (and above the workspace top).
        let e = err("[0.40, -0.10, 0.29]");
        assert!(e.contains("red"), "{e}");
    }

    #[test]
    fn goals_the_arm_cannot_reach_are_refused_by_the_inverse_kinematics() {
        // Every point of today's workspace is within the arm's reach (its corners at the
        // workspace top plus the approach height solve), so the check guards task files
        // against the IK itself: with a solver allowed a single iteration nothing is
        // reachable, and the refusal names the block and the point.
        let t = Task::load("stack2").unwrap();
        t.check_reachable_with(&crate::robot::IkConfig::default())
            .unwrap();
        let hobbled = crate::robot::IkConfig {
            max_iterations: 1,
            ..Default::default()
        };
        let e = t.check_reachable_with(&hobbled).unwrap_err().to_string();
        assert!(
            e.contains("cannot reach block") && e.contains("start"),
            "{e}"
        );
    }

    #[test]
    fn drawn_layouts_keep_the_blocks_apart_and_refuse_discs_without_room() {
        // Two blocks 6 cm apart, just above 5 cm + the margin: a 2 cm disc often draws them
        // closer, and every layout returned keeps them apart.
        let text = "name = 'T'\n[[blocks]]\nname = 'red'\nstart = [0.5, 0.03]\ngoal = [0.40, -0.10, 0.025]\n\
                    [[blocks]]\nname = 'green'\nstart = [0.5, -0.03]\ngoal = [0.40, 0.10, 0.025]\n";
        let t = Task::from_toml("t", text, "t.toml").unwrap();
        for seed in 0..20 {
            let s = t.scene(seed, 0.02).unwrap();
            let d = ((s.blocks[0].pos[0] - s.blocks[1].pos[0]).powi(2)
                + (s.blocks[0].pos[1] - s.blocks[1].pos[1]).powi(2))
            .sqrt();
            assert!(d >= 0.05 + START_MARGIN - 1e-12, "seed {seed}: {d}");
        }
        // Touching blocks in 1 mm discs can never be 6 cm apart: refused, naming the radius.
        let close = text.replace("0.03]", "0.025]").replace("-0.03]", "-0.025]");
        let t = Task::from_toml("t", &close, "t.toml").unwrap();
        let e = t.scene(3, 0.001).unwrap_err().to_string();
        assert!(
            e.contains("start radius 0.001") && e.contains("closer than"),
            "{e}"
        );
        // The built-in tasks draw valid layouts at their default radius.
        for id in Task::builtin_ids() {
            let t = Task::load(id).unwrap();
            assert_eq!(t.start_radius(), DEFAULT_START_RADIUS);
            t.check_start_region(t.start_radius(), "--start-radius")
                .unwrap();
            for seed in 0..50 {
                t.scene(seed, t.start_radius()).unwrap();
            }
        }
    }

    #[test]
    fn starts_are_seeded_uniform_in_the_disc() {
        let t = Task::load("place3").unwrap();
        let a = t.scene(7, 0.03).unwrap();
        assert_eq!(a, t.scene(7, 0.03).unwrap());
        assert_ne!(a, t.scene(8, 0.03).unwrap());
        assert_eq!(t.scene(7, 0.0).unwrap(), t.scene(8, 0.0).unwrap());
        // Over many draws: every offset within the radius, and about a quarter of them within
        // half of it (the area of the inner disc), as a uniform draw in the disc gives (a
        // uniform radius would put half there).
        let (mut inner, mut n) = (0, 0);
        for seed in 0..400 {
            for (b, s) in t
                .scene(seed, 0.03)
                .unwrap()
                .blocks
                .iter()
                .zip(&t.spec.blocks)
            {
                let r = ((b.pos[0] - s.start[0]).powi(2) + (b.pos[1] - s.start[1]).powi(2)).sqrt();
                assert!(r <= 0.03 + 1e-12, "{r}");
                inner += usize::from(r < 0.015);
                n += 1;
            }
        }
        let share = inner as f64 / n as f64;
        assert!((0.2..0.3).contains(&share), "{share}");
    }

    #[test]
    fn a_task_files_start_radius_is_checked_and_named() {
        let base = with_red_goal("[0.40, -0.10, 0.025]");
        let t = Task::from_toml("t", &format!("start_radius = 0.05\n{base}"), "t.toml").unwrap();
        assert_eq!(t.start_radius(), 0.05);
        let e = Task::from_toml("t", &format!("start_radius = -0.01\n{base}"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("start_radius = -0.01") && e.contains("out of range"),
            "{e}"
        );
        let e = Task::from_toml("t", &format!("start_radius = nan\n{base}"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("start_radius"), "{e}");
        // 8 cm around a start at y = 0.10 reaches y = 0.205: inside; around x = 0.62 it reaches
        // 0.70 + a half block: outside the workspace, named.
        let e = Task::from_toml("t", &format!("start_radius = 0.08\n{base}"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("start_radius = 0.08") && e.contains("workspace"),
            "{e}"
        );
    }
}

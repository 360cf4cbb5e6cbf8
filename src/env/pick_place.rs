//! `PickPlaceEnv`: a task's workcell driven by the pick-and-place primitive in top-down pixel coordinates.
//!
//! Action `(u_pick, v_pick, u_place, v_place)`: pixels of the top-down image of the
//! current observation (`u` right, `v` down). The primitive maps each pixel and its
//! depth to a world point through the top camera's model, then picks at the pick point
//! (the grasp centre half a block below the seen surface), carries, places the held block
//! on the surface seen at the place pixel, releases, and goes back to the rest pose. It
//! ends in an [`Outcome`]; robot failures are outcomes, not errors. Only an unstable
//! simulation is an error (reset the environment).
use std::sync::Arc;

use nalgebra::Vector3;
use ndarray::{Array2, Array3};

use super::perturb::{EpisodePerturbation, Perturbation};
use super::{observation_space, Env, Info, Observation, Outcome, ResetOptions, Space, Step, Value};
use crate::render::{CameraModel, Renderer};
use crate::robot::{ControlConfig, Held, NoObserver, Observer, Panda, SkillConfig};
use crate::scene::{WORKSPACE_MAX, WORKSPACE_MIN};
use crate::sim::{BodyId, CameraId, Data, KeyId, Model};
use crate::task::Task;

/// Hand yaw of the primitive: the fingers close along world x (across the robot's
/// reach), so a block lowered onto two side-by-side blocks (a pyramid) is not dragged
/// sideways when the fingers open.
use crate::robot::GRASP_YAW;

/// Seconds the arm holds still at a reset (and before an expert's rest): the servos'
/// residual motion after a move decays within it.
pub const SETTLE_SECONDS: f64 = 0.5;

/// A pick-and-place action in top-down pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct PickPlace {
    pub pick: [i64; 2],
    pub place: [i64; 2],
}

/// Settings of the environment.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvConfig {
    /// Image size (square), pixels.
    pub size: usize,
    /// Radius of the start distribution in metres: each episode draws every block's start
    /// uniformly in a disc of this radius around its task start ([`Task::scene`]). `None`:
    /// the task's own ([`Task::start_radius`]: its file's `start_radius`, else 3 cm); 0: the
    /// task's exact layout.
    #[serde(default)]
    pub start_radius: Option<f64>,
    /// Controller settings.
    pub control: ControlConfig,
    /// Pick and place heights.
    pub skills: SkillConfig,
    /// End the episode when the simulator's poses say the task is done (the bare
    /// environment's own termination). An agent on an inferred reward machine turns it off:
    /// its episodes end only on the RM's goal state or the time limit, and poses stay in
    /// `info`, for evaluation only.
    #[serde(default = "yes")]
    pub end_on_success: bool,
    /// A perturbation of every episode ([`Perturbation`]): part of the environment, decided
    /// by poses, never told to an agent. `None`: none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub perturbation: Option<Perturbation>,
}

fn yes() -> bool {
    true
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            size: crate::render::DEFAULT_SIZE,
            start_radius: None,
            control: ControlConfig::default(),
            skills: SkillConfig::default(),
            end_on_success: true,
            perturbation: None,
        }
    }
}

/// The simulation behind an environment: model, state, controller, renderer, and the
/// task's bookkeeping. Shared by the environment and the expert demonstrator.
pub struct Workcell {
    pub task: Task,
    pub cfg: EnvConfig,
    pub model: Arc<Model>,
    pub data: Data,
    pub panda: Panda,
    pub renderer: Renderer,
    pub top: CameraId,
    pub front: CameraId,
    home: KeyId,
    blocks: Vec<BodyId>,
    block_qpos: Vec<usize>,
    block_dof: Vec<usize>,
    /// Block positions at the start of the episode (the unachieved sub-goals' places).
    pub starts: Vec<Vector3<f64>>,
    /// A block the primitive cannot grasp (a perturbation, [`super::Perturbation`]): a grasp on
    /// it closes on nothing and leaves it where it is.
    pub unavailable: Option<usize>,
}

impl Workcell {
    /// Builds the workcell of `task`.
    pub fn new(task: Task, cfg: EnvConfig) -> crate::env::Result<Self> {
        if let Some(r) = cfg.start_radius {
            task.check_start_region(r, "the start radius")?;
        } else {
            task.check_start_region(task.start_radius(), "the task's start radius")?;
        }
        if let Some(p) = &cfg.perturbation {
            p.check(&task)
                .map_err(|reason| super::Error::InvalidArgument {
                    what: "the perturbation".into(),
                    reason,
                })?;
        }
        let xml = crate::scene::workcell_xml(&task.scene(0, 0.0)?)?;
        let model = Arc::new(Model::from_xml_string(&xml)?);
        let mut data = Data::new(&model)?;
        let home = model.keyframe("home")?;
        data.reset_keyframe(home)?;
        let blocks: Vec<BodyId> = (0..task.num_blocks())
            .map(|i| model.body(&format!("block{i}")))
            .collect::<Result<_, _>>()?;
        let block_qpos = (0..task.num_blocks())
            .map(|i| {
                model
                    .joint(&format!("block{i}_free"))
                    .map(|j| model.joint_qpos_adr(j))
            })
            .collect::<Result<_, _>>()?;
        let block_dof = (0..task.num_blocks())
            .map(|i| {
                model
                    .joint(&format!("block{i}_free"))
                    .map(|j| model.joint_dof_adr(j))
            })
            .collect::<Result<_, _>>()?;
        let renderer = Renderer::new(&model, cfg.size, cfg.size)?;
        let panda = Panda::new(&data, cfg.control.clone())?;
        let (top, front) = (model.camera("top")?, model.camera("front")?);
        let mut w = Workcell {
            task,
            cfg,
            model,
            data,
            panda,
            renderer,
            top,
            front,
            home,
            blocks,
            block_qpos,
            block_dof,
            starts: Vec::new(),
            unavailable: None,
        };
        w.reset(0)?;
        Ok(w)
    }

    /// The start radius episodes draw with: the configured one, else the task's.
    pub fn start_radius(&self) -> f64 {
        self.cfg
            .start_radius
            .unwrap_or_else(|| self.task.start_radius())
    }

    /// Resets to the rest pose with the blocks at a start drawn with `seed` from the start
    /// distribution ([`Workcell::start_radius`]).
    pub fn reset(&mut self, seed: u64) -> crate::env::Result<()> {
        self.reset_drawn(seed, self.start_radius())
    }

    /// As [`Workcell::reset`] with a given start radius (metres; 0: the task's layout).
    pub fn reset_drawn(&mut self, seed: u64, radius: f64) -> crate::env::Result<()> {
        self.reset_layout(seed, radius, &[])
    }

    /// As [`Workcell::reset_drawn`], with block `i` moved further by `offsets[i]`
    /// (x, y metres; missing entries are zero): one take of a demonstrator who lays the
    /// blocks out again. The moved layout must still pass the scene's checks
    /// (inside the workspace, no two blocks overlapping).
    pub fn reset_layout(
        &mut self,
        seed: u64,
        radius: f64,
        offsets: &[[f64; 2]],
    ) -> crate::env::Result<()> {
        self.data.reset_keyframe(self.home)?;
        self.unavailable = None;
        let mut spec = self.task.scene(seed, radius)?;
        if offsets.iter().any(|o| o != &[0.0, 0.0]) {
            for (b, o) in spec.blocks.iter_mut().zip(offsets) {
                b.pos[0] += o[0];
                b.pos[1] += o[1];
            }
            spec.validate()?;
        }
        for (b, &adr) in spec.blocks.iter().zip(&self.block_qpos) {
            let q = self.data.qpos_mut();
            q[adr..adr + 3].copy_from_slice(&b.pos);
            q[adr + 3..adr + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        }
        self.data.forward()?;
        self.panda = Panda::new(&self.data, self.cfg.control.clone())?;
        // Let contacts and the servos settle so the first frame shows the scene at rest.
        self.panda
            .hold(&mut self.data, SETTLE_SECONDS, &mut NoObserver)?;
        self.starts = self.positions();
        Ok(())
    }

    /// Current block centres.
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.blocks.iter().map(|&b| self.data.body_pos(b)).collect()
    }

    /// Current block poses (x, y, z, qw, qx, qy, qz).
    pub fn poses(&self) -> Vec<[f64; 7]> {
        self.blocks
            .iter()
            .map(|&b| {
                let p = self.data.body_pos(b);
                let q = self.data.body_quat(b);
                [p.x, p.y, p.z, q.w, q.i, q.j, q.k]
            })
            .collect()
    }

    /// The top camera model at the environment's image size.
    pub fn top_camera(&self) -> CameraModel {
        self.renderer.camera_model(&self.data, self.top)
    }

    /// The front camera model at the environment's image size.
    pub fn front_camera(&self) -> CameraModel {
        self.renderer.camera_model(&self.data, self.front)
    }

    /// Renders the observation (copies; nothing aliases the simulator).
    pub fn observe(&mut self) -> crate::env::Result<Observation> {
        let s = self.cfg.size;
        let top = self.renderer.render(&mut self.data, self.top)?;
        let front = self.renderer.render(&mut self.data, self.front)?;
        Ok(Observation {
            top_rgb: Array3::from_shape_vec((s, s, 3), top.rgb).expect("renderer size"),
            top_depth: Array2::from_shape_vec((s, s), top.depth).expect("renderer size"),
            front_rgb: Array3::from_shape_vec((s, s, 3), front.rgb).expect("renderer size"),
        })
    }

    /// The top-down RGB image of the scene with the blocks at `positions` (upright) and the
    /// arm at its rest pose, rendered from a scratch copy (the episode's state is untouched):
    /// the goal image of a ground-truth RM state's configuration.
    pub fn render_top_configuration(
        &mut self,
        positions: &[Vector3<f64>],
    ) -> crate::env::Result<Array3<u8>> {
        if positions.len() != self.block_qpos.len() {
            return Err(super::Error::InvalidArgument {
                what: "configuration".into(),
                reason: format!(
                    "{} block positions for a task with {} blocks",
                    positions.len(),
                    self.block_qpos.len()
                ),
            });
        }
        let mut scratch = Data::new(&self.model)?;
        scratch.reset_keyframe(self.home)?;
        for (p, &adr) in positions.iter().zip(&self.block_qpos) {
            let q = scratch.qpos_mut();
            q[adr..adr + 3].copy_from_slice(&[p.x, p.y, p.z]);
            q[adr + 3..adr + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        }
        scratch.forward()?;
        let s = self.cfg.size;
        let top = self.renderer.render(&mut scratch, self.top)?;
        Ok(Array3::from_shape_vec((s, s, 3), top.rgb).expect("renderer size"))
    }

    /// The top camera's depth map alone (what the primitive needs), without the RGB
    /// images of a full observation.
    pub fn top_depth(&mut self) -> crate::env::Result<Array2<f32>> {
        let s = self.cfg.size;
        let top = self.renderer.render(&mut self.data, self.top)?;
        Ok(Array2::from_shape_vec((s, s), top.depth).expect("renderer size"))
    }

    /// The top depth map of the scene without the arm (its geoms hidden): what the expert
    /// plans on when the arm rests above the blocks instead of at home, where it would
    /// occlude the top camera. Frames and the agent's observations always show the arm.
    pub fn top_depth_without_arm(&mut self) -> crate::env::Result<Array2<f32>> {
        let group = crate::scene::ARM_GEOM_GROUP;
        self.renderer.set_geom_group_visible(group, false)?;
        let depth = self.top_depth();
        self.renderer.set_geom_group_visible(group, true)?;
        depth
    }

    /// The info for the current state.
    pub fn info(&self, outcome: Option<Outcome>, env_reward: f64) -> Info {
        let pos = self.positions();
        Info {
            object_poses: self.poses(),
            placement_error: self.task.goal_error(&pos),
            true_propositions: self.task.true_propositions(&pos, &self.starts),
            success: self.task.success(&pos),
            outcome,
            env_reward,
            rm_reward: None,
            labels: Vec::new(),
            perturbation: None,
        }
    }

    /// Executes the pick-and-place primitive at pixels of the top image whose depth map is
    /// `depth`, calling `obs` after every control tick.
    pub fn pick_place(
        &mut self,
        action: &PickPlace,
        depth: &Array2<f32>,
        obs: &mut impl Observer,
    ) -> crate::env::Result<Outcome> {
        self.pick_place_to(action, depth, true, obs)
    }

    /// [`Workcell::pick_place`], the arm going home at the end only when `home` (else it
    /// stays where the primitive left it: above the block it placed, or where it gave up).
    pub fn pick_place_to(
        &mut self,
        action: &PickPlace,
        depth: &Array2<f32>,
        home: bool,
        obs: &mut impl Observer,
    ) -> crate::env::Result<Outcome> {
        let cam = self.top_camera();
        let point = |px: [i64; 2]| -> Result<Vector3<f64>, Outcome> {
            let (w, h) = (cam.width as i64, cam.height as i64);
            if px[0] < 0 || px[1] < 0 || px[0] >= w || px[1] >= h {
                return Err(Outcome::OutsideImage { pixel: px });
            }
            let d = depth[(px[1] as usize, px[0] as usize)] as f64;
            let p = cam.pixel_to_world(px[0] as usize, px[1] as usize, d);
            let inside = d.is_finite()
                && (0..2).all(|k| p[k] >= WORKSPACE_MIN[k] && p[k] <= WORKSPACE_MAX[k])
                && p.z <= WORKSPACE_MAX[2];
            if inside {
                Ok(p)
            } else {
                Err(Outcome::OutsideWorkspace {
                    point: [p.x, p.y, p.z],
                })
            }
        };
        let pick_surface = match point(action.pick) {
            Ok(p) => p,
            Err(o) => return Ok(o),
        };
        let place_surface = match point(action.place) {
            Ok(p) => p,
            Err(o) => return Ok(o),
        };
        let table = crate::scene::TABLE_TOP_Z;
        if pick_surface.z < table + 0.01 {
            // The bare table: nothing to close the fingers on, so the arm does not move.
            return Ok(Outcome::NothingGrasped);
        }
        let half = crate::scene::BLOCK_HALF_SIZE;
        let grasp = Vector3::new(
            pick_surface.x,
            pick_surface.y,
            (pick_surface.z - half).max(table + 0.015),
        );
        let skills = self.cfg.skills.clone();
        // A block comes to rest on the highest surface under its footprint, not on the one
        // seen through a gap at the place pixel (a pyramid's top block spans two blocks).
        let support = footprint_height(&cam, depth, action.place, half);
        let unavailable = self
            .unavailable
            .filter(|&b| self.grasp_would_close_on(b, grasp));
        let outcome = if unavailable.is_some() {
            match self
                .panda
                .grasp_nothing(&mut self.data, grasp, GRASP_YAW, &skills, obs)
            {
                Ok(()) => Outcome::NothingGrasped,
                Err(e) => robot_outcome(e)?,
            }
        } else {
            match self
                .panda
                .pick(&mut self.data, grasp, GRASP_YAW, &skills, obs)
            {
                Ok(held) => self.place_held(held, place_surface, support, &skills, obs)?,
                Err(e) => robot_outcome(e)?,
            }
        };
        if home {
            self.panda.go_home(&mut self.data, obs)?;
        }
        Ok(outcome)
    }

    /// Whether a grasp centred at `grasp` would close on block `b`: the point lies inside
    /// the block grown by a centimetre on every side (the fingers' reach around it).
    fn grasp_would_close_on(&self, b: usize, grasp: Vector3<f64>) -> bool {
        let reach = 0.5 * self.task.spec.blocks[b].size + 0.01;
        let d = grasp - self.data.body_pos(self.blocks[b]);
        d.x.abs() <= reach && d.y.abs() <= reach && d.z.abs() <= reach
    }

    /// Whether block `b` lies within the task's success tolerance of its goal.
    pub fn at_goal(&self, b: usize) -> bool {
        let goal = Vector3::from(self.task.spec.blocks[b].goal);
        (self.data.body_pos(self.blocks[b]) - goal).norm() < self.task.spec.success_tolerance
    }

    /// Moves block `b` back to where it started the episode, upright and at rest, and lets
    /// the scene settle with the arm holding still; `false` (nothing moved) when another
    /// block now covers that place.
    pub fn move_back_to_start(&mut self, b: usize) -> crate::env::Result<bool> {
        let start = self.starts[b];
        let sizes: Vec<f64> = self.task.spec.blocks.iter().map(|k| k.size).collect();
        let covered = self.positions().iter().enumerate().any(|(i, p)| {
            let apart = 0.5 * (sizes[i] + sizes[b]) + 0.002;
            i != b && (p.x - start.x).abs() < apart && (p.y - start.y).abs() < apart
        });
        if covered {
            return Ok(false);
        }
        let adr = self.block_qpos[b];
        let q = self.data.qpos_mut();
        q[adr..adr + 3].copy_from_slice(&[start.x, start.y, start.z]);
        q[adr + 3..adr + 7].copy_from_slice(&[1.0, 0.0, 0.0, 0.0]);
        let dof = self.block_dof[b];
        self.data.qvel_mut()[dof..dof + 6].fill(0.0);
        self.data.forward()?;
        self.panda
            .hold(&mut self.data, SETTLE_SECONDS, &mut NoObserver)?;
        Ok(true)
    }

    fn place_held(
        &mut self,
        held: Held,
        surface: Vector3<f64>,
        support: f64,
        skills: &SkillConfig,
        obs: &mut impl Observer,
    ) -> crate::env::Result<Outcome> {
        let half = self
            .model
            .geom_size(self.model.geom(&format!("block{}_geom", held.block))?)[0];
        let target = Vector3::new(surface.x, surface.y, support.max(surface.z) + half);
        match self
            .panda
            .place(&mut self.data, &held, target, GRASP_YAW, skills, obs)
        {
            Ok(()) => Ok(Outcome::Done),
            Err(e) => robot_outcome(e),
        }
    }
}

/// The highest world z seen in the square of half-width `half` metres (at the surface's
/// depth) around pixel `px` of the depth map.
fn footprint_height(cam: &CameraModel, depth: &Array2<f32>, px: [i64; 2], half: f64) -> f64 {
    let (u0, v0) = (px[0] as usize, px[1] as usize);
    let d0 = depth[(v0, u0)] as f64;
    let r = (0.9 * half * cam.focal / d0).floor().max(0.0) as i64;
    let mut best = f64::NEG_INFINITY;
    for v in (px[1] - r).max(0)..=(px[1] + r).min(cam.height as i64 - 1) {
        for u in (px[0] - r).max(0)..=(px[0] + r).min(cam.width as i64 - 1) {
            let d = depth[(v as usize, u as usize)] as f64;
            if d.is_finite() {
                best = best.max(cam.pixel_to_world(u as usize, v as usize, d).z);
            }
        }
    }
    best
}

/// Robot failures become outcomes; simulator failures stay errors.
fn robot_outcome(e: crate::robot::Error) -> crate::env::Result<Outcome> {
    use crate::robot::Error as R;
    match e {
        R::NothingGrasped { .. } => Ok(Outcome::NothingGrasped),
        R::Dropped { .. } => Ok(Outcome::Dropped),
        r @ (R::Unreachable { .. } | R::NotReached { .. } | R::Singular) => {
            Ok(Outcome::Unreachable {
                detail: r.to_string(),
            })
        }
        other => Err(other.into()),
    }
}

/// The environment of one task (`rmi/Place3-v0`, ...): sparse reward 1 when every
/// block reaches its goal, which terminates the episode.
pub struct PickPlaceEnv {
    cell: Workcell,
    depth: Array2<f32>,
    rng: rand_chacha::ChaCha8Rng,
    done: bool,
    /// This episode's perturbation, its block drawn.
    perturbed: Option<EpisodePerturbation>,
    /// Actions taken in this episode.
    actions: usize,
    /// The displaced block reached its goal at the last step: it goes back at the next.
    displace_pending: bool,
}

impl PickPlaceEnv {
    /// The environment of `task`.
    pub fn new(task: Task, cfg: EnvConfig) -> crate::env::Result<Self> {
        use rand::SeedableRng;
        let cell = Workcell::new(task, cfg)?;
        let s = cell.cfg.size;
        Ok(PickPlaceEnv {
            cell,
            depth: Array2::zeros((s, s)),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(0),
            done: false,
            perturbed: None,
            actions: 0,
            displace_pending: false,
        })
    }

    /// The simulation behind the environment.
    pub fn workcell(&self) -> &Workcell {
        &self.cell
    }

    /// The task.
    pub fn task(&self) -> &Task {
        &self.cell.task
    }

    /// The workcell, mutable (e.g. to render goal images from a scratch state).
    pub fn workcell_mut(&mut self) -> &mut Workcell {
        &mut self.cell
    }
}

impl PickPlaceEnv {
    /// The block a displacement perturbation still waits to move back, if any.
    fn displaced_block(&self) -> Option<usize> {
        match self.perturbed {
            Some(EpisodePerturbation::Displace {
                block,
                after_action: None,
            }) => Some(block),
            _ => None,
        }
    }

    /// The workcell's info with this episode's perturbation.
    fn info(&self, outcome: Option<Outcome>, env_reward: f64) -> Info {
        let mut info = self.cell.info(outcome, env_reward);
        info.perturbation = self.perturbed.map(|p| p.to_string());
        info
    }
}

impl Env for PickPlaceEnv {
    type Action = PickPlace;
    type Obs = Observation;

    fn reset_with(
        &mut self,
        seed: Option<u64>,
        options: &ResetOptions,
    ) -> crate::env::Result<(Observation, Info)> {
        use rand::{Rng, SeedableRng};
        if let Some(s) = seed {
            self.rng = rand_chacha::ChaCha8Rng::seed_from_u64(s);
        }
        let episode_seed: u64 = self.rng.random();
        let radius = match options.start_radius {
            Some(r) => {
                self.cell
                    .task
                    .check_start_region(r, "options.start_radius")?;
                r
            }
            None => self.cell.start_radius(),
        };
        self.cell.reset_drawn(episode_seed, radius)?;
        self.done = false;
        self.actions = 0;
        self.displace_pending = false;
        self.perturbed = match &self.cell.cfg.perturbation {
            Some(p) => Some(p.resolve(&self.cell.task, episode_seed).map_err(|reason| {
                super::Error::InvalidArgument {
                    what: "the perturbation".into(),
                    reason,
                }
            })?),
            None => None,
        };
        if let Some(EpisodePerturbation::Hold { block, .. }) = self.perturbed {
            self.cell.unavailable = Some(block);
        }
        let obs = self.cell.observe()?;
        self.depth = obs.top_depth.clone();
        Ok((obs, self.info(None, 0.0)))
    }

    fn step(&mut self, action: &PickPlace) -> crate::env::Result<Step> {
        if self.done {
            return Err(super::Error::NotReset);
        }
        if let Some(EpisodePerturbation::Hold { actions, .. }) = self.perturbed {
            if self.actions >= actions {
                self.cell.unavailable = None;
            }
        }
        // The block placed at the last step goes back to its start while the arm begins
        // this one: the machine saw it placed, the scene no longer shows it.
        if let (Some(b), true) = (self.displaced_block(), self.displace_pending) {
            self.displace_pending = false;
            if self.cell.move_back_to_start(b)? {
                if let Some(EpisodePerturbation::Displace { after_action, .. }) =
                    &mut self.perturbed
                {
                    *after_action = Some(self.actions);
                }
            }
        }
        let placed_before = self.displaced_block().map(|b| self.cell.at_goal(b));
        let depth = std::mem::take(&mut self.depth);
        let outcome = self.cell.pick_place(action, &depth, &mut NoObserver)?;
        self.actions += 1;
        if let (Some(b), Some(false)) = (self.displaced_block(), placed_before) {
            self.displace_pending = self.cell.at_goal(b);
        }
        let obs = self.cell.observe()?;
        self.depth = obs.top_depth.clone();
        let mut info = self.info(Some(outcome), 0.0);
        let reward = if info.success { 1.0 } else { 0.0 };
        let terminated = info.success && self.cell.cfg.end_on_success;
        info.env_reward = reward;
        self.done = terminated;
        Ok(Step {
            obs,
            reward,
            terminated,
            truncated: false,
            info,
        })
    }

    fn observation_space(&self) -> Space {
        // The far plane as f32 (depth values are f32 and at most it).
        let far = self.cell.model.clip_planes().1 as f32 as f64;
        observation_space(self.cell.cfg.size, far)
    }

    fn action_space(&self) -> Space {
        let s = self.cell.cfg.size;
        Space::MultiDiscrete {
            nvec: vec![s, s, s, s],
        }
    }

    fn action_from_value(&self, v: &Value) -> crate::env::Result<PickPlace> {
        match v {
            Value::Ints(x) if self.action_space().contains(v) => Ok(PickPlace {
                pick: [x[0], x[1]],
                place: [x[2], x[3]],
            }),
            other => Err(super::Error::InvalidAction {
                action: format!("{other:?}"),
                space: format!(
                    "4 pixel coordinates u_pick, v_pick, u_place, v_place in 0..{}",
                    self.cell.cfg.size
                ),
            }),
        }
    }
}

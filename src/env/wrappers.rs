//! Environment wrappers: a time limit (truncation) and the reward machine wrapper (labeling function -> RM state and reward).
use super::{Env, Info, Observation, ResetOptions, Space, Step, Value, WithRmState};
use crate::rm::{PropositionId, RewardMachine, StateId};

/// A labeling function `L: S -> 2^AP` over observations (the paper's eq. 5 for inferred
/// machines, placement errors for the ground truth).
pub trait Labeler {
    /// The propositions true in the state behind `obs`/`info`.
    fn labels(&mut self, obs: &Observation, info: &Info) -> crate::env::Result<Vec<PropositionId>>;

    /// The propositions the machine `rm`, in state `u`, reads after a step: what
    /// [`RewardMachineEnv`] asks. By default [`Labeler::labels`], which ignores `u`; a
    /// labeler may instead decide among the transitions `u` has (the inferred labeler's
    /// transition test).
    fn labels_in(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        let _ = (rm, u);
        self.labels(obs, info)
    }

    /// A new episode begins with `obs`, before its first labels: a labeler that adapts to
    /// each take (the inferred labeler maps its colours onto the recording's) starts over.
    /// By default nothing happens.
    fn begin_episode(&mut self, obs: &Observation) -> crate::env::Result<()> {
        let _ = obs;
        Ok(())
    }

    /// After a step from state `u`: the state other than `u` whose configuration the scene
    /// now shows, if the labeling function can tell (a block moved back shows a state the
    /// machine has no transition to). `None` by default.
    fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Option<StateId>> {
        let _ = (rm, u, obs, info);
        Ok(None)
    }
}

/// The ground-truth labeling function: the environment's own `info.true_propositions`,
/// computed from the simulator's object poses (only possible in simulation).
#[derive(Debug, Clone, Copy, Default)]
pub struct GroundTruthLabeler;

impl<L: Labeler + ?Sized> Labeler for Box<L> {
    fn labels(&mut self, obs: &Observation, info: &Info) -> crate::env::Result<Vec<PropositionId>> {
        (**self).labels(obs, info)
    }
    fn labels_in(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        (**self).labels_in(rm, u, obs, info)
    }
    fn begin_episode(&mut self, obs: &Observation) -> crate::env::Result<()> {
        (**self).begin_episode(obs)
    }
    fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Option<StateId>> {
        (**self).scene_state(rm, u, obs, info)
    }
}

impl Labeler for GroundTruthLabeler {
    fn labels(
        &mut self,
        _obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Vec<PropositionId>> {
        Ok(info.true_propositions.clone())
    }

    /// The one state other than `u` whose proposition holds (poses), if exactly one does.
    fn scene_state(
        &mut self,
        rm: &RewardMachine,
        u: StateId,
        _obs: &Observation,
        info: &Info,
    ) -> crate::env::Result<Option<StateId>> {
        let shown: Vec<StateId> = info
            .true_propositions
            .iter()
            .filter_map(|&p| rm.state_of_proposition(p))
            .filter(|&v| v != u)
            .collect();
        Ok(match shown.as_slice() {
            [v] => Some(*v),
            _ => None,
        })
    }
}

/// Truncates episodes after `max_steps` steps.
#[derive(Debug)]
pub struct TimeLimit<E> {
    pub inner: E,
    max_steps: usize,
    elapsed: usize,
}

impl<E> TimeLimit<E> {
    /// Wraps `inner`; `max_steps` must be positive.
    pub fn new(inner: E, max_steps: usize) -> crate::env::Result<Self> {
        if max_steps == 0 {
            return Err(super::Error::InvalidArgument {
                what: "max_steps".into(),
                reason: "a time limit needs max_steps >= 1".into(),
            });
        }
        Ok(TimeLimit {
            inner,
            max_steps,
            elapsed: 0,
        })
    }
}

impl<E: Env> Env for TimeLimit<E> {
    type Action = E::Action;
    type Obs = E::Obs;
    fn reset_with(
        &mut self,
        seed: Option<u64>,
        options: &ResetOptions,
    ) -> crate::env::Result<(E::Obs, Info)> {
        self.elapsed = 0;
        self.inner.reset_with(seed, options)
    }
    fn step(&mut self, action: &E::Action) -> crate::env::Result<Step<E::Obs>> {
        let mut s = self.inner.step(action)?;
        self.elapsed += 1;
        if self.elapsed >= self.max_steps && !s.terminated {
            s.truncated = true;
        }
        Ok(s)
    }
    fn observation_space(&self) -> Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> Space {
        self.inner.action_space()
    }
    fn action_from_value(&self, v: &Value) -> crate::env::Result<E::Action> {
        self.inner.action_from_value(v)
    }
}

/// Replaces the environment's reward with a reward machine's: after every step the
/// labeling function gives `L(s')`, the RM moves to `u' = delta_u(u, L(s'))` and pays
/// `delta_r(u, u')` (shaped when the machine has shaping on). The observation is the inner
/// one extended with the RM state ([`WithRmState`]). Only the RM ends an episode: reaching an RM goal state terminates it;
/// the inner environment's own termination (a pose-based success) is not looked at, so
/// an agent on an inferred RM is never ended by the simulator's poses (configure the inner
/// environment with `end_on_success: false` so that it accepts steps after a success).
pub struct RewardMachineEnv<E, L> {
    pub inner: E,
    rm: RewardMachine,
    labeler: L,
    u: StateId,
    /// The machine reached a goal state: `step` needs a `reset` first.
    ended: bool,
    /// Follow the scene back: see [`RewardMachineEnv::with_resync`].
    resync: bool,
}

impl<E: Env, L: Labeler> RewardMachineEnv<E, L> {
    /// Wraps `inner` with `rm` and a labeling function.
    pub fn new(inner: E, rm: RewardMachine, labeler: L) -> Self {
        let u = rm.initial();
        RewardMachineEnv {
            inner,
            rm,
            labeler,
            u,
            ended: false,
            resync: false,
        }
    }

    /// With `on`, after each step the machine moves to the non-goal state whose configuration
    /// the labeling function finds in the scene ([`Labeler::scene_state`]; a block moved back
    /// shows a state the machine has no transition to) when that is neither where it was nor
    /// where its transitions took it, with the shaped reward of that move
    /// ([`RewardMachine::jump`]). Off (the default), the machine moves only along its
    /// transitions, as the paper's.
    pub fn with_resync(mut self, on: bool) -> Self {
        self.resync = on;
        self
    }

    /// Turns [`RewardMachineEnv::with_resync`] on or off from the next step.
    pub fn set_resync(&mut self, on: bool) {
        self.resync = on;
    }
    /// The reward machine.
    pub fn reward_machine(&self) -> &RewardMachine {
        &self.rm
    }
    /// The current RM state.
    pub fn rm_state(&self) -> StateId {
        self.u
    }
}

impl<E: Env<Obs = Observation>, L: Labeler> Env for RewardMachineEnv<E, L> {
    type Action = E::Action;
    type Obs = WithRmState<Observation>;
    fn reset_with(
        &mut self,
        seed: Option<u64>,
        options: &ResetOptions,
    ) -> crate::env::Result<(Self::Obs, Info)> {
        let (obs, mut info) = self.inner.reset_with(seed, options)?;
        self.u = self.rm.initial();
        self.ended = false;
        self.labeler.begin_episode(&obs)?;
        info.labels = self.labeler.labels(&obs, &info)?;
        Ok((
            WithRmState {
                obs,
                rm_state: self.u.0,
            },
            info,
        ))
    }
    fn step(&mut self, action: &E::Action) -> crate::env::Result<Step<Self::Obs>> {
        if self.ended {
            return Err(super::Error::NotReset);
        }
        let s = self.inner.step(action)?;
        let labels = self.labeler.labels_in(&self.rm, self.u, &s.obs, &s.info)?;
        let mut out = self.rm.step(self.u, &labels)?;
        if self.resync {
            // The scene shows a non-goal state other than the one the transitions reached:
            // the machine follows the scene.
            if let Some(v) = self
                .labeler
                .scene_state(&self.rm, self.u, &s.obs, &s.info)?
                .filter(|&v| v != self.u && v != out.next && !self.rm.is_goal(v))
            {
                out = self.rm.jump(self.u, v)?;
            }
        }
        self.u = out.next;
        let mut info = s.info;
        info.labels = labels;
        info.rm_reward = Some(out.reward);
        self.ended = out.done;
        Ok(Step {
            obs: WithRmState {
                obs: s.obs,
                rm_state: out.next.0,
            },
            reward: out.reward,
            terminated: out.done,
            truncated: s.truncated,
            info,
        })
    }
    /// The inner space with the entry `rm_state`, one of the machine's states.
    fn observation_space(&self) -> Space {
        let u = (
            "rm_state".to_string(),
            Space::Discrete {
                n: self.rm.num_states(),
            },
        );
        match self.inner.observation_space() {
            Space::Dict(mut v) => {
                v.push(u);
                Space::Dict(v)
            }
            other => Space::Dict(vec![("obs".into(), other), u]),
        }
    }
    fn action_space(&self) -> Space {
        self.inner.action_space()
    }
    fn action_from_value(&self, v: &Value) -> crate::env::Result<E::Action> {
        self.inner.action_from_value(v)
    }
}

//! DQRM: deep Q-learning on a reward machine, one pick and one place Q-network per RM state (the paper's section "DQN on the Inferred Reward Machine"), on the inferred RM or, for comparison, the ground truth.
//!
//! - [`rm_source`]: the machine and its labeling function in the loop (inferred: eq. 5 on the
//!   front camera; ground truth: poses), and each state's top-down goal image.
//! - [`demonstrations`]: `rmi demos` recordings as transitions for the buffers.
//! - [`replay`]: one buffer per RM state; counterfactual experiences (CRM).
//! - [`learner`]: an update round's losses (TD targets, large margins, batches).
//! - [`qfunction`]: a state's pick and place networks, the TD target, the greedy action.
//! - [`policy`]: epsilon-greedy actions from what the agent remembers of its episode, and
//!   what the greedy one does after a failed attempt ([`PathRule`]: the paper's repeat,
//!   avoid empty picks, keep paths).
//! - [`runner`]: one episode, shared by training, evaluation and `rmi eval`.
//! - [`mask`]: the table region of the top image.
//! - [`schedule`]: epsilon 0.7 -> 0.1, exponentially.
//! - [`train`]: the loop, evaluation and checkpoints ([`Dqrm`]).
//! - [`run_dir`]: the run folder; [`checkpoint`], [`log`]: what a run writes.
pub mod checkpoint;
pub mod demonstrations;
pub mod flags;
pub mod learner;
pub mod log;
pub mod mask;
pub mod policy;
pub mod qfunction;
pub mod replay;
pub mod rm_source;
pub mod run_dir;
pub mod runner;
pub mod schedule;
pub mod train;

pub use policy::PathRule;
pub use rm_source::RmChoice;
pub use train::{derive_seed, Dqrm, DqrmConfig, EvalEpisode, RunMode, Summary, MARGIN_RADIUS};

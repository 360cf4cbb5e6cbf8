//! The reward machine: states, propositions, transitions, rewards, shaping and serialisation.
//!
//! A reward machine (RM) is the tuple `<U, u0, delta_u, delta_r>` of the paper's
//! section "Reward Machines": a finite set of states `U`, an initial state `u0`,
//! a state-transition function `delta_u(u, L(s))` driven by the propositions the
//! labeling function `L` makes true, and a reward-transition function
//! `delta_r(u, u')`. [`RewardMachine`] stores it as a petgraph graph whose edges
//! carry typed guards over [`PropositionId`]s, and adds the potential-based
//! shaping of eq. 6-7 ([`RewardMachine::with_shaping`]).
//!
//! Serialisation: versioned JSON ([`RewardMachine::to_json`]), the text format of
//! Toro Icarte's `reward_machines` project ([`RewardMachine::to_reward_machines_text`],
//! [`RewardMachine::from_reward_machines_text`]) and Graphviz DOT
//! ([`RewardMachine::to_dot`]). [`RewardMachine::from_subgoal_order`] builds the
//! ground-truth RM of a task from the partial order over its sub-goals.

mod dot;
mod json;
mod machine;
mod subgoals;
mod text;

pub use dot::DotOptions;
pub use json::{JSON_FORMAT, JSON_VERSION};
pub use machine::{
    Guard, Literal, Proposition, PropositionId, PrototypeRef, RewardMachine, State, StateId,
    StepOutcome, Transition,
};
pub use subgoals::{subgoal_sets, MAX_SUBGOALS};

/// `Result` with this module's [`Error`] as the default error type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors of this module.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("reward machine has no state {state} (it has {count} states)")]
    UnknownState { state: usize, count: usize },
    #[error("reward machine has no proposition {proposition} (it has {count} propositions)")]
    UnknownProposition { proposition: usize, count: usize },
    #[error("discount factor gamma = {gamma} is outside [0, 1]; pass a value such as 0.99")]
    InvalidGamma { gamma: f64 },
    #[error("reward {reward} on transition {from} -> {to} is not a finite number")]
    InvalidReward { from: usize, to: usize, reward: f64 },
    #[error("reward machine JSON: {reason}")]
    Json { reason: String },
    #[error(
        "reward machine JSON has format {found:?} version {version}; expected format {expected:?} version {supported}"
    )]
    JsonVersion {
        found: String,
        expected: String,
        version: u32,
        supported: u32,
    },
    #[error("reward_machines text, line {line}: {reason}")]
    Text { line: usize, reason: String },
    #[error(
        "the reward_machines text format names propositions with single letters; this machine has {count} propositions (at most {max})"
    )]
    TooManyPropositionsForText { count: usize, max: usize },
    #[error("the negation of the guards leaving state {state} has more than {max} clauses; simplify the guards")]
    GuardTooLarge { state: usize, max: usize },
    #[error("sub-goal order: {reason}")]
    SubgoalOrder { reason: String },
}

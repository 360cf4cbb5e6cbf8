//! Perturbations of an episode (a block held out of reach, a placed block moved back): part of the environment, decided by poses, never told to the agent.
//!
//! - `hold:BLOCK:K`: block BLOCK cannot be grasped for the first K actions of the episode.
//!   A grasp on it closes on nothing (the fingers descend around it and stay open), so the
//!   primitive ends in [`Outcome::NothingGrasped`](super::Outcome) and the block stays where it is.
//! - `hold:random:K`: the same, the block drawn per episode.
//! - `displace:BLOCK` (or `displace:random`): the first time BLOCK is placed at its goal, the
//!   simulator moves it back to where it started the episode, at the start of the next action
//!   (the step that placed it shows it placed). The scene then shows an earlier sub-goal than
//!   the one the reward machine reached.
//!
//! BLOCK is a block's index (`0`) or its name in the task (`red`). The drawn block comes from
//! the episode's own seed, so the layouts of a seed stream are the same with and without a
//! perturbation.
use std::fmt;
use std::str::FromStr;

use rand::{Rng, SeedableRng};

use crate::task::Task;

/// Which block a perturbation applies to.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BlockChoice {
    /// A block named by the spec: its index, or its name in the task.
    Named(String),
    /// One block drawn uniformly per episode.
    Random,
}

/// A perturbation of every episode of an environment (`hold:BLOCK:K`, `hold:random:K`,
/// `displace:BLOCK`).
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum Perturbation {
    /// The block cannot be grasped for the first `actions` actions.
    Hold { block: BlockChoice, actions: usize },
    /// The block is moved back to its start the first time it is placed at its goal.
    Displace { block: BlockChoice },
}

/// The words of a perturbation spec.
pub const SPEC_FORMS: &str =
    "hold:BLOCK:K, hold:random:K or displace:BLOCK (BLOCK: an index or a block name, or `random`)";

impl FromStr for Perturbation {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let bad = |why: &str| format!("perturbation {s:?}: {why}; expected {SPEC_FORMS}");
        let parts: Vec<&str> = s.trim().split(':').collect();
        let block = |w: &str| match w {
            "" => Err(bad("no block named")),
            "random" => Ok(BlockChoice::Random),
            name => Ok(BlockChoice::Named(name.to_string())),
        };
        match parts.as_slice() {
            ["hold", b, k] => {
                let actions: usize = k
                    .parse()
                    .map_err(|_| bad(&format!("K = {k:?} is not a whole number of actions")))?;
                if actions == 0 {
                    return Err(bad("K must be at least 1 action"));
                }
                Ok(Perturbation::Hold {
                    block: block(b)?,
                    actions,
                })
            }
            ["displace", b] => Ok(Perturbation::Displace { block: block(b)? }),
            ["hold", ..] => Err(bad("hold takes a block and a number of actions")),
            ["displace", ..] => Err(bad("displace takes one block")),
            _ => Err(bad("unknown kind")),
        }
    }
}

impl TryFrom<String> for Perturbation {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<Perturbation> for String {
    fn from(p: Perturbation) -> String {
        p.to_string()
    }
}

impl fmt::Display for BlockChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BlockChoice::Named(n) => f.write_str(n),
            BlockChoice::Random => f.write_str("random"),
        }
    }
}

impl fmt::Display for Perturbation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Perturbation::Hold { block, actions } => write!(f, "hold:{block}:{actions}"),
            Perturbation::Displace { block } => write!(f, "displace:{block}"),
        }
    }
}

/// Mixed into the episode seed for the perturbation's draws (a stream of its own).
const DRAW_SALT: u64 = 0x7065_7274_7572_6221;

impl Perturbation {
    /// Checks that the spec's block exists in `task`.
    pub fn check(&self, task: &Task) -> Result<(), String> {
        match self.block() {
            BlockChoice::Random => Ok(()),
            BlockChoice::Named(n) => block_index(task, n).map(|_| ()),
        }
    }

    fn block(&self) -> &BlockChoice {
        match self {
            Perturbation::Hold { block, .. } | Perturbation::Displace { block } => block,
        }
    }

    /// This perturbation in the episode drawn with `episode_seed`: its block resolved.
    pub fn resolve(&self, task: &Task, episode_seed: u64) -> Result<EpisodePerturbation, String> {
        let block = match self.block() {
            BlockChoice::Named(n) => block_index(task, n)?,
            BlockChoice::Random => {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(episode_seed ^ DRAW_SALT);
                rng.random_range(0..task.num_blocks())
            }
        };
        Ok(match self {
            Perturbation::Hold { actions, .. } => EpisodePerturbation::Hold {
                block,
                actions: *actions,
            },
            Perturbation::Displace { .. } => EpisodePerturbation::Displace {
                block,
                after_action: None,
            },
        })
    }
}

/// A block's index from its index or name in `task`.
fn block_index(task: &Task, name: &str) -> Result<usize, String> {
    let n = task.num_blocks();
    if let Ok(i) = name.parse::<usize>() {
        return if i < n {
            Ok(i)
        } else {
            Err(format!(
                "block {i}: the task {} has blocks 0..{} ({})",
                task.id,
                n - 1,
                block_names(task)
            ))
        };
    }
    task.spec
        .blocks
        .iter()
        .position(|b| b.name.eq_ignore_ascii_case(name))
        .ok_or_else(|| {
            format!(
                "no block {name:?} in the task {}: its blocks are {}",
                task.id,
                block_names(task)
            )
        })
}

fn block_names(task: &Task) -> String {
    task.spec
        .blocks
        .iter()
        .enumerate()
        .map(|(i, b)| format!("{i} {}", b.name))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The perturbation of one episode, its block drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodePerturbation {
    /// `block` cannot be grasped during the first `actions` actions.
    Hold { block: usize, actions: usize },
    /// `block` goes back to its start the first time it reaches its goal, as the next action
    /// begins; `after_action`: the number of actions before it did, once it has.
    Displace {
        block: usize,
        after_action: Option<usize>,
    },
}

impl fmt::Display for EpisodePerturbation {
    /// `hold:1:3`, `displace:0` (never triggered) or `displace:0@2` (moved back after the
    /// second action): what `eval_episodes.csv` records.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EpisodePerturbation::Hold { block, actions } => write!(f, "hold:{block}:{actions}"),
            EpisodePerturbation::Displace {
                block,
                after_action: None,
            } => write!(f, "displace:{block}"),
            EpisodePerturbation::Displace {
                block,
                after_action: Some(k),
            } => write!(f, "displace:{block}@{k}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_print_and_refuse_what_they_should() {
        for s in [
            "hold:0:3",
            "hold:random:3",
            "displace:red",
            "displace:random",
        ] {
            let p: Perturbation = s.parse().unwrap();
            assert_eq!(p.to_string(), s);
        }
        for (s, why) in [
            ("hold:0", "hold takes a block"),
            ("hold:0:x", "not a whole number"),
            ("hold:0:0", "at least 1"),
            ("displace", "displace takes one block"),
            ("push:0", "unknown kind"),
            ("hold::3", "no block named"),
        ] {
            let e = s.parse::<Perturbation>().unwrap_err();
            assert!(e.contains(why) && e.contains(s), "{s}: {e}");
        }
    }

    #[test]
    fn blocks_resolve_by_index_or_name_and_random_draws_follow_the_episode_seed() {
        let task = Task::load("place3").unwrap();
        let name = task.spec.blocks[2].name.clone();
        let by_name: Perturbation = format!("displace:{}", name.to_uppercase()).parse().unwrap();
        assert_eq!(
            by_name.resolve(&task, 0).unwrap(),
            EpisodePerturbation::Displace {
                block: 2,
                after_action: None
            }
        );
        let e = "hold:7:2".parse::<Perturbation>().unwrap().check(&task);
        assert!(e.unwrap_err().contains("blocks 0..2"));
        let e = "hold:purple:2"
            .parse::<Perturbation>()
            .unwrap()
            .check(&task);
        assert!(e.unwrap_err().contains("no block \"purple\""));
        let random: Perturbation = "hold:random:3".parse().unwrap();
        let drawn: Vec<usize> = (0..60)
            .map(|s| match random.resolve(&task, s).unwrap() {
                EpisodePerturbation::Hold { block, actions: 3 } => block,
                other => panic!("{other:?}"),
            })
            .collect();
        // Every block gets drawn, and the same seed draws the same block.
        assert!((0..3).all(|b| drawn.contains(&b)), "{drawn:?}");
        let again: Vec<usize> = (0..60)
            .map(|s| match random.resolve(&task, s).unwrap() {
                EpisodePerturbation::Hold { block, .. } => block,
                _ => unreachable!(),
            })
            .collect();
        assert_eq!(drawn, again);
    }
}

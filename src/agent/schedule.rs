//! The training schedules: epsilon's exponential decay from 0.7 to 0.1 over the run (the paper's), and which RM states' Q-functions an update round trains.
use serde::{Deserialize, Serialize};

/// `epsilon(e) = start * (end / start)^(e / (episodes - 1))` for training episode
/// `e = 0 .. episodes - 1`: `start` at the first episode, `end` at the last.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpsilonSchedule {
    pub start: f64,
    pub end: f64,
    pub episodes: usize,
}

impl EpsilonSchedule {
    /// The schedule; `0 < end <= start <= 1` and at least one episode.
    pub fn new(start: f64, end: f64, episodes: usize) -> crate::Result<Self> {
        if !(start.is_finite() && end.is_finite() && 0.0 < end && end <= start && start <= 1.0) {
            return Err(crate::Error::Usage(format!(
                "epsilon schedule {start} -> {end}: need 0 < end <= start <= 1"
            )));
        }
        if episodes == 0 {
            return Err(crate::Error::Usage(
                "training needs at least one episode (--episodes N, N >= 1)".into(),
            ));
        }
        Ok(EpsilonSchedule {
            start,
            end,
            episodes,
        })
    }

    /// Epsilon of training episode `e` (0-based); `end` from the last episode on.
    pub fn at(&self, e: usize) -> f64 {
        if self.episodes <= 1 {
            return self.start;
        }
        let x = (e.min(self.episodes - 1)) as f64 / (self.episodes - 1) as f64;
        self.start * (self.end / self.start).powf(x)
    }
}

/// Which RM states' Q-functions the K update steps after an episode train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UpdateStates {
    /// Every non-goal state, whatever the episode visited (K steps per state and head).
    All,
    /// The states whose buffers took transitions in the episode: those it visited, every
    /// state under counterfactual experiences. A state's data, and so what its K steps fit,
    /// changes only then; the K steps per state and head are the same. On Place-3 an episode
    /// visits 3 of its 7 non-goal states.
    #[default]
    Visited,
}

impl UpdateStates {
    /// `all` or `visited`.
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "all" => Some(UpdateStates::All),
            "visited" => Some(UpdateStates::Visited),
            _ => None,
        }
    }

    /// The name [`UpdateStates::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            UpdateStates::All => "all",
            UpdateStates::Visited => "visited",
        }
    }

    /// Whether a round trains state `u`, given whether its buffer took transitions in the
    /// episode.
    pub fn trains(self, fed: bool) -> bool {
        match self {
            UpdateStates::All => true,
            UpdateStates::Visited => fed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn update_states_parse_their_names_and_choose_states() {
        for s in [UpdateStates::All, UpdateStates::Visited] {
            assert_eq!(UpdateStates::parse(s.name()), Some(s));
        }
        assert_eq!(UpdateStates::parse("some"), None);
        assert!(UpdateStates::All.trains(false));
        assert!(UpdateStates::Visited.trains(true));
        assert!(!UpdateStates::Visited.trains(false));
        assert_eq!(
            serde_json::to_string(&UpdateStates::Visited).unwrap(),
            "\"visited\""
        );
    }

    #[test]
    fn decays_exponentially_from_start_to_end() {
        let s = EpsilonSchedule::new(0.7, 0.1, 101).unwrap();
        assert!((s.at(0) - 0.7).abs() < 1e-12);
        assert!((s.at(100) - 0.1).abs() < 1e-12);
        assert!((s.at(500) - 0.1).abs() < 1e-12);
        // Exponential: the midpoint is the geometric mean, not the arithmetic one.
        assert!((s.at(50) - (0.7f64 * 0.1).sqrt()).abs() < 1e-12);
        assert!((s.at(50) - 0.4).abs() > 0.1);
        // Monotone.
        assert!((0..100).all(|e| s.at(e + 1) < s.at(e)));
        assert!(EpsilonSchedule::new(0.1, 0.7, 10).is_err());
        assert!(EpsilonSchedule::new(0.7, 0.1, 0).is_err());
    }
}

//! The exploration schedule: epsilon decays exponentially from 0.7 to 0.1 over the run (the paper's schedule).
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

#[cfg(test)]
mod tests {
    use super::*;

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

//! Versioned JSON form of a reward machine (serde).

use serde::{Deserialize, Serialize};

use super::machine::{Guard, Proposition, RewardMachine, State, StateId};
use super::{Error, Result};

/// The `format` field of every reward machine JSON file.
pub const JSON_FORMAT: &str = "rmi.reward_machine";
/// The JSON version this build writes and reads.
pub const JSON_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct JsonTransition {
    from: StateId,
    to: StateId,
    guard: Guard,
    reward: f64,
}

#[derive(Serialize, Deserialize)]
struct JsonMachine {
    format: String,
    version: u32,
    propositions: Vec<Proposition>,
    states: Vec<State>,
    initial: StateId,
    goals: Vec<StateId>,
    transitions: Vec<JsonTransition>,
    #[serde(default)]
    shaping_gamma: Option<f64>,
}

impl RewardMachine {
    /// The machine as pretty-printed, versioned JSON.
    pub fn to_json(&self) -> String {
        let file = JsonMachine {
            format: JSON_FORMAT.into(),
            version: JSON_VERSION,
            propositions: self.propositions.clone(),
            states: self.states().map(|(_, s)| s.clone()).collect(),
            initial: self.initial,
            goals: self.goals.clone(),
            transitions: self
                .transitions()
                .map(|(from, to, t)| JsonTransition {
                    from,
                    to,
                    guard: t.guard.clone(),
                    reward: t.reward,
                })
                .collect(),
            shaping_gamma: self.shaping_gamma,
        };
        serde_json::to_string_pretty(&file).expect("plain data serialises")
    }

    /// Reads the JSON written by [`to_json`](Self::to_json), checking format, version and every index.
    pub fn from_json(text: &str) -> Result<Self> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::Json {
            reason: format!("not valid JSON: {e}"),
        })?;
        let format = value
            .get("format")
            .and_then(|v| v.as_str())
            .unwrap_or("")
            .to_string();
        let version = value.get("version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
        if format != JSON_FORMAT || version != JSON_VERSION {
            return Err(Error::JsonVersion {
                found: format,
                expected: JSON_FORMAT.into(),
                version,
                supported: JSON_VERSION,
            });
        }
        let file: JsonMachine = serde_json::from_value(value).map_err(|e| Error::Json {
            reason: format!("bad field: {e}"),
        })?;
        let mut states = file.states.into_iter();
        let first = states.next().ok_or_else(|| Error::Json {
            reason: "\"states\" is empty; a reward machine needs at least one".into(),
        })?;
        let mut rm = RewardMachine::new(State {
            proposition: None,
            ..first.clone()
        });
        for p in file.propositions {
            rm.add_proposition(p.name);
        }
        rm.state_mut(StateId(0))?.proposition = first.proposition;
        if let Some(p) = first.proposition {
            rm.check_proposition(p)?;
        }
        for s in states {
            rm.add_state(s)?;
        }
        for t in file.transitions {
            rm.add_transition(t.from, t.to, t.guard, t.reward)?;
        }
        rm.set_initial(file.initial)?;
        for g in file.goals {
            rm.add_goal(g)?;
        }
        rm.set_shaping(file.shaping_gamma)?;
        Ok(rm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_round_trip_is_exact() {
        let mut rm = RewardMachine::from_subgoal_order(&["a", "b", "c"], &[(0, 2), (1, 2)])
            .unwrap()
            .with_shaping(0.95)
            .unwrap();
        rm.state_mut(StateId(2)).unwrap().prototype =
            Some(super::super::PrototypeRef { demo: 1, frame: 42 });
        let text = rm.to_json();
        let back = RewardMachine::from_json(&text).unwrap();
        assert_eq!(back.to_json(), text);
        assert_eq!(back.shaping_gamma(), Some(0.95));
        assert_eq!(back.state(StateId(2)).unwrap().prototype.unwrap().frame, 42);
    }

    #[test]
    fn wrong_version_and_bad_indices_are_errors() {
        let rm = RewardMachine::from_subgoal_order(&["a"], &[]).unwrap();
        let text = rm.to_json().replace("\"version\": 1", "\"version\": 7");
        let err = RewardMachine::from_json(&text).unwrap_err().to_string();
        assert!(err.contains("version 7"), "{err}");
        let text = rm.to_json().replace("\"initial\": 0", "\"initial\": 5");
        assert!(RewardMachine::from_json(&text).is_err());
        assert!(RewardMachine::from_json("{").is_err());
    }
}

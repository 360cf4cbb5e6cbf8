//! Expert demonstrations: the algorithmic expert and the recorded datasets RM inference learns from.

mod dataset;
mod expert;

pub use dataset::{
    record_demo, Cameras, Dataset, DatasetError, Demo, DemoMeta, RecordConfig, DEMO_FORMAT,
    DEMO_VERSION,
};
pub use expert::{action_for, run_order, SubgoalResult};

//! Expert demonstrations: the algorithmic expert and the recorded datasets RM inference learns from.

mod dataset;
mod error;
mod expert;
mod set;

pub use dataset::{
    record_demo, record_take, take_seed, Cameras, Dataset, Demo, DemoMeta, Hesitation,
    RecordConfig, Recording, RecordingManifest, Variation, DEMO_FORMAT, DEMO_VERSION,
    DEMO_VERSION_MIN, HESITATION_FRACTION, MAX_PIXEL_NOISE, MAX_TAKE_JITTER, RECORDING_FORMAT,
    RECORDING_VERSION,
};
pub use error::{DatasetError, Result};
pub use expert::{action_for, run_order, SubgoalResult};
pub use set::{record_demonstration_set, DemoSetConfig, SetEvent};

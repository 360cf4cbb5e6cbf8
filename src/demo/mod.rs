//! Expert demonstrations: the algorithmic expert and the recorded datasets RM inference learns from.

mod dataset;
mod expert;
mod set;

pub use dataset::{
    record_demo, record_take, take_seed, Cameras, Dataset, DatasetError, Demo, DemoMeta,
    Hesitation, RecordConfig, Recording, RecordingManifest, Result, Variation, DEMO_FORMAT,
    DEMO_VERSION, DEMO_VERSION_MIN, HESITATION_FRACTION, MAX_PIXEL_NOISE, MAX_TAKE_JITTER,
    RECORDING_FORMAT, RECORDING_VERSION,
};
pub use expert::{action_for, run_order, SubgoalResult};
pub use set::{record_demonstration_set, DemoSetConfig, SetEvent};

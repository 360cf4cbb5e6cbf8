//! Expert demonstrations: the algorithmic expert and the recorded datasets RM inference learns from.

mod dataset;
mod error;
mod expert;
mod session;
mod set;

pub use dataset::{
    record_demo, record_take, take_seed, Cameras, Dataset, Demo, DemoMeta, Hesitation,
    RecordConfig, Recording, RecordingManifest, RestPose, Variation, DEMO_FORMAT, DEMO_VERSION,
    DEMO_VERSION_MIN, HESITATION_FRACTION, MAX_PIXEL_NOISE, MAX_TAKE_JITTER, RECORDING_FORMAT,
    RECORDING_VERSION,
};
pub use error::{DatasetError, Result};
pub use expert::{action_for, run_order, run_order_resting, SubgoalResult};
pub use session::{
    SessionDraw, LIGHT_TURN_PER_JITTER, MAX_CAMERA_JITTER, MAX_CAMERA_TILT, MAX_LIGHT_JITTER,
};
pub use set::{record_demonstration_set, DemoSetConfig, SetEvent};

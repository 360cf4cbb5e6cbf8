//! Recording a task's demonstration set: `per_order` takes of every valid sub-goal order, into one resumable recording folder.
use std::path::Path;

use super::dataset::{
    record_take, DemoMeta, RecordConfig, Recording, RecordingManifest, Variation, RECORDING_FORMAT,
    RECORDING_VERSION,
};
use crate::demo::Result;
use crate::env::{EnvConfig, Workcell};
use crate::task::Task;

/// How a demonstration set is recorded (`rmi demos`' settings; the default is its defaults).
#[derive(Clone, Debug, PartialEq)]
pub struct DemoSetConfig {
    /// Seed of the set's start layout: every take starts from it (plus its own variation).
    pub seed: u64,
    /// Radius of the start distribution the set's layout is drawn from (metres; 0, the
    /// default: the task's exact layout).
    pub start_radius: f64,
    /// Takes per valid sub-goal order.
    pub per_order: usize,
    /// Frame rate and rest length.
    pub record: RecordConfig,
    /// How the takes differ from each other ([`Variation::none`]: not at all).
    pub variation: Variation,
}

impl Default for DemoSetConfig {
    fn default() -> Self {
        DemoSetConfig {
            seed: 0,
            start_radius: 0.0,
            per_order: 1,
            record: RecordConfig::default(),
            variation: Variation::none(),
        }
    }
}

/// What [`record_demonstration_set`] reports while it records.
pub enum SetEvent<'a> {
    /// The recording is open: `done` of its `total` takes were recorded by an earlier run.
    Opened { done: usize, total: usize },
    /// Take `take` was recorded into `dir` (`meta.success` says whether it completed the task).
    Recorded {
        take: usize,
        dir: &'a Path,
        meta: &'a DemoMeta,
    },
}

/// Records the demonstration set of `task` into `out`: the task's valid orders, each
/// `cfg.per_order` times, one take folder each. A rerun resumes: complete takes are kept
/// and only missing ones are recorded; a folder recorded with other settings, or not by rmi,
/// is refused ([`Recording::open`]). Returns the number of takes in the set.
pub fn record_demonstration_set(
    task: &Task,
    cfg: &DemoSetConfig,
    out: &Path,
    on_event: &mut dyn FnMut(SetEvent<'_>),
) -> Result<usize> {
    cfg.record.validate()?;
    cfg.variation.validate()?;
    let mut cell = Workcell::new(
        task.clone(),
        EnvConfig {
            start_radius: Some(cfg.start_radius),
            ..EnvConfig::default()
        },
    )?;
    let takes: Vec<Vec<usize>> = task
        .orders()
        .iter()
        .flat_map(|o| std::iter::repeat_n(o.clone(), cfg.per_order))
        .collect();
    let rec = Recording::open(
        out,
        RecordingManifest {
            format: RECORDING_FORMAT.into(),
            version: RECORDING_VERSION,
            task: task.id.clone(),
            task_spec: task.spec.clone(),
            seed: cfg.seed,
            start_radius: cfg.start_radius,
            per_order: cfg.per_order,
            orders: takes.clone(),
            frame_rate: cfg.record.frame_rate,
            rest_frames: cfg.record.rest_frames,
            variation: cfg.variation.clone(),
        },
    )?;
    on_event(SetEvent::Opened {
        done: rec.complete.iter().filter(|&&c| c).count(),
        total: takes.len(),
    });
    for (k, order) in takes.iter().enumerate() {
        if rec.complete[k] {
            continue;
        }
        let dir = rec.take_dir(k);
        let meta = record_take(
            &mut cell,
            order,
            cfg.seed,
            k,
            &cfg.record,
            &cfg.variation,
            &dir,
        )?;
        on_event(SetEvent::Recorded {
            take: k,
            dir: &dir,
            meta: &meta,
        });
    }
    Ok(takes.len())
}

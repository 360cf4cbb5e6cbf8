//! Demonstration recording and the dataset reader: complete demos on disk, and every corruption named with its file.
use std::path::Path;

use rmi::demo::{record_demo, Dataset, RecordConfig};
use rmi::env::{EnvConfig, Workcell};
use rmi::task::Task;

fn record(dir: &Path, task: &str, orders: usize) -> Task {
    let task = Task::load(task).unwrap();
    let mut cell = Workcell::new(task.clone(), EnvConfig::default()).unwrap();
    let cfg = RecordConfig {
        frame_rate: 5.0,
        rest_frames: 5,
    };
    for (k, order) in task.orders().iter().take(orders).enumerate() {
        let meta =
            record_demo(&mut cell, order, 0, &cfg, &dir.join(format!("demo_{k:03}"))).unwrap();
        assert!(meta.success, "{meta:?}");
        assert_eq!(meta.subgoal_frames.len(), order.len());
    }
    task
}

#[test]
fn recorded_demos_reopen_with_frames_poses_and_cameras() {
    let dir = tempfile::tempdir().unwrap();
    let task = record(dir.path(), "place2", 2);
    let data = Dataset::open(dir.path()).unwrap();
    assert_eq!(data.demos.len(), 2);
    let d = &data.demos[1];
    assert_eq!(d.meta.order, task.orders()[1]);
    let t = d.meta.num_frames;
    assert!(t > 40, "{t} frames");
    assert_eq!(d.poses.dim(), (t, 2, 7));
    let front = d.frame("front", 0).unwrap();
    assert_eq!(front.dim(), (256, 256, 3));
    // The last frame shows the goal configuration; the camera model in meta.json projects
    // each block's recorded pose onto a pixel of its colour in the recorded top frame.
    let top = d.frame("top", t - 1).unwrap();
    let cam = &d.meta.cameras.top;
    for (i, p) in d.positions(t - 1).iter().enumerate() {
        assert!((p - task.goals()[i]).norm() < 0.01);
        let (u, v) = cam
            .pixel_of(p + nalgebra::Vector3::new(0.0, 0.0, 0.025))
            .unwrap();
        let px = [top[(v, u, 0)], top[(v, u, 1)], top[(v, u, 2)]];
        let want = if task.spec.blocks[i].name == "red" {
            0
        } else {
            1
        };
        assert_eq!(
            (0..3).max_by_key(|&c| px[c]).unwrap(),
            want,
            "block {i} at ({u},{v}): {px:?}"
        );
    }
    // Sub-goal rests are still: the poses do not change during a rest.
    let s = d.meta.subgoal_frames[0];
    assert!((d.positions(s + 4)[0] - d.positions(s)[0]).norm() < 1e-4);
    // A demo folder is never overwritten.
    let mut cell = Workcell::new(task.clone(), EnvConfig::default()).unwrap();
    let err = record_demo(
        &mut cell,
        &task.orders()[0],
        0,
        &RecordConfig::default(),
        &dir.path().join("demo_000"),
    )
    .unwrap_err();
    assert!(err.to_string().contains("refusing to overwrite"), "{err}");
}

#[test]
fn corrupt_datasets_name_the_file_and_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    record(dir.path(), "stack2", 1);
    let demo = dir.path().join("demo_000");
    // A stale half demo of an interrupted run is skipped.
    std::fs::create_dir_all(dir.path().join("demo_001.part/front")).unwrap();
    assert_eq!(Dataset::open(dir.path()).unwrap().demos.len(), 1);

    let check = |what: &str, needle: &str| {
        let err = Dataset::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains(needle), "{what}: {err}");
    };
    // A missing frame.
    let f = demo.join("top/000003.png");
    let saved = std::fs::read(&f).unwrap();
    std::fs::remove_file(&f).unwrap();
    check("missing frame", "top/000003.png");
    // A frame that is not a PNG.
    std::fs::write(&f, b"not a png").unwrap();
    let data = Dataset::open(dir.path()).unwrap();
    let err = data.demos[0].frame("top", 3).unwrap_err().to_string();
    assert!(err.contains("000003.png") && err.contains("PNG"), "{err}");
    std::fs::write(&f, saved).unwrap();
    // A truncated array.
    let p = demo.join("poses.npy");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    check("truncated poses", "poses.npy");
    std::fs::write(&p, &bytes).unwrap();
    // Broken metadata.
    let m = demo.join("meta.json");
    let meta = std::fs::read_to_string(&m).unwrap();
    std::fs::write(&m, &meta[..meta.len() / 3]).unwrap();
    check("broken meta.json", "meta.json");
    std::fs::write(&m, meta.replace("\"version\": 2", "\"version\": 99")).unwrap();
    check("future version", "version 99");
    std::fs::write(&m, &meta).unwrap();
    assert!(Dataset::open(dir.path()).is_ok());
    // An empty folder.
    let empty = tempfile::tempdir().unwrap();
    let err = Dataset::open(empty.path()).unwrap_err().to_string();
    assert!(
        err.contains("no demonstrations") && err.contains("rmi demos"),
        "{err}"
    );
}

#[test]
fn the_expert_succeeds_on_every_task_over_a_small_seed_sample() {
    // CI's sample of `rmi expert` (docs/results.md and docs/performance.md quote the 100-seed table).
    for id in Task::builtin_ids() {
        let task = Task::load(id).unwrap();
        let mut cell = Workcell::new(
            task.clone(),
            EnvConfig {
                start_radius: Some(0.01),
                ..EnvConfig::default()
            },
        )
        .unwrap();
        for seed in 0..2u64 {
            cell.reset(seed).unwrap();
            let order = &task.orders()[seed as usize % task.orders().len()];
            let results =
                rmi::demo::run_order(&mut cell, order, 0.0, &mut rmi::robot::NoObserver).unwrap();
            assert!(
                task.success(&cell.positions()),
                "{id} seed {seed}: {results:?}"
            );
            for r in results {
                assert!(r.placement_error < 0.01, "{id} seed {seed}: {r:?}");
            }
        }
    }
}

//! Human-like variation of `rmi demos` (`--take-jitter`, `--rest-frames A..B`, `--speed`, `--hesitation`, `--pixel-noise`, `--human`; the sessions' `--camera-jitter`, `--camera-tilt`, `--light-jitter`, `--rest-pose`): reproducible takes, a truthful meta.json, version 1 datasets still load, bad flags named.
use std::path::Path;
use std::process::Command;

use rmi::demo::{record_take, Dataset, RecordConfig, Variation};
use rmi::env::{EnvConfig, Workcell};
use rmi::task::Task;

fn human_take(
    cell: &mut Workcell,
    order: &[usize],
    take: usize,
    dir: &Path,
) -> rmi::demo::DemoMeta {
    let cfg = RecordConfig {
        frame_rate: 5.0,
        rest_frames: 8,
    };
    let v = Variation {
        rest_frames: Some((8, 14)),
        hesitation: 1.0,
        ..Variation::human()
    };
    record_take(cell, order, 3, take, &cfg, &v, dir).unwrap()
}

#[test]
fn human_takes_are_reproducible_and_their_meta_is_truthful() {
    let dir = tempfile::tempdir().unwrap();
    let task = Task::load("stack2").unwrap();
    let order = task.orders()[0].clone();
    let mut cell = Workcell::new(task.clone(), EnvConfig::default()).unwrap();
    let a = human_take(&mut cell, &order, 0, &dir.path().join("demo_000"));
    let b = human_take(&mut cell, &order, 1, &dir.path().join("demo_001"));
    let again = human_take(
        &mut cell,
        &order,
        1,
        &dir.path().join("again").join("demo_001"),
    );
    assert!(a.success && b.success, "{a:?}\n{b:?}");
    // The same take of the same set is the same recording; another take differs.
    let draws = |m: &rmi::demo::DemoMeta| {
        (
            m.rest_lengths.clone(),
            m.speed_factors.clone(),
            m.hesitations.clone(),
            m.take_offsets.clone(),
            m.num_frames,
        )
    };
    assert_eq!(draws(&b), draws(&again));
    let frame = |d: &str, f: usize| {
        std::fs::read(dir.path().join(d).join(format!("front/{f:06}.png"))).unwrap()
    };
    assert_eq!(frame("demo_001", 5), frame("again/demo_001", 5));
    assert_ne!(a.take_offsets, b.take_offsets);
    for m in [&a, &b] {
        assert_eq!(m.version, rmi::demo::DEMO_VERSION);
        // One rest length per rest, each in the range; rest_frames is the shortest.
        assert_eq!(m.rest_lengths.len(), order.len() + 1);
        assert!(
            m.rest_lengths.iter().all(|r| (8..=14).contains(r)),
            "{:?}",
            m.rest_lengths
        );
        assert_eq!(m.rest_frames, *m.rest_lengths.iter().min().unwrap());
        assert!(m.speed_factors.iter().all(|f| (0.7..=1.3).contains(f)));
        // --hesitation 1: every primitive hesitates, for 0.2-0.4 of the shortest rest.
        for h in &m.hesitations {
            let h = h.expect("a hesitation per primitive");
            assert!(
                (1..=6).contains(&h.before_motion) && (2..=3).contains(&h.frames),
                "{h:?}"
            );
        }
        for o in &m.take_offsets {
            assert!(o.iter().all(|v| v.abs() <= 0.01));
        }
    }
    // subgoal_frames[k] starts the rest after sub-goal k, rest_lengths[k + 1] frames long:
    // the robot and the blocks are still over it.
    let data = Dataset::open(dir.path()).unwrap();
    for d in &data.demos {
        for (k, &s) in d.meta.subgoal_frames.iter().enumerate() {
            let end = s + d.meta.rest_length(k + 1) - 1;
            assert!(end < d.meta.num_frames);
            for i in 0..9 {
                assert!(
                    (d.robot[(end, i)] - d.robot[(s, i)]).abs() < 2e-3,
                    "demo {:?} rest {k}",
                    d.dir
                );
            }
            assert!((d.positions(end)[1] - d.positions(s)[1]).norm() < 1e-3);
        }
        // Pixel noise: a rest's consecutive frames differ (noise-free ones would be equal).
        let s = d.meta.subgoal_frames[0];
        assert_ne!(
            d.frame("front", s).unwrap(),
            d.frame("front", s + 1).unwrap()
        );
    }
    // A version 1 meta.json (no variation fields) still loads, every rest rest_frames long.
    let meta = dir.path().join("demo_000/meta.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&meta).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    for k in [
        "take",
        "take_seed",
        "variation",
        "rest_lengths",
        "take_offsets",
        "speed_factors",
        "hesitations",
    ] {
        o.remove(k);
    }
    o.insert("version".into(), 1.into());
    std::fs::write(&meta, serde_json::to_string(&v).unwrap()).unwrap();
    let old = Dataset::open(dir.path()).unwrap();
    assert_eq!(old.demos[0].meta.version, 1);
    assert!(old.demos[0].meta.variation.is_none());
    assert_eq!(
        old.demos[0].meta.rest_length(2),
        old.demos[0].meta.rest_frames
    );
}

#[test]
fn bad_variation_flags_are_named_with_what_to_give() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    for (flags, want) in [
        (&["--speed", "0..1"][..], "--speed 0..1"),
        (&["--rest-frames", "45..15"][..], "--rest-frames 45..15"),
        (&["--pixel-noise", "-1"][..], "--pixel-noise -1"),
        (&["--hesitation", "1.5"][..], "--hesitation 1.5"),
        (&["--take-jitter", "0.5"][..], "--take-jitter 0.5"),
        (&["--speed", "fast"][..], "--speed"),
        (&["--camera-jitter", "0.2"][..], "--camera-jitter 0.2"),
        (&["--camera-tilt", "-1"][..], "--camera-tilt -1"),
        (&["--light-jitter", "1.5"][..], "--light-jitter 1.5"),
        (&["--rest-pose", "sideways"][..], "--rest-pose \"sideways\""),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_rmi"))
            .args(["demos", "--task", "stack2", "--out", out.to_str().unwrap()])
            .args(flags)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{flags:?} was accepted");
        assert!(err.contains(want), "{flags:?}: {err}");
        assert!(!out.exists(), "{flags:?} recorded something");
    }
}

/// A Stack-2 take (take 0 of seed 3) with `v` and short fixed rests, and its robot.npy.
fn session_take(cell: &mut Workcell, v: &Variation, dir: &Path) -> (rmi::demo::DemoMeta, Dataset) {
    let cfg = RecordConfig {
        frame_rate: 5.0,
        rest_frames: 8,
    };
    let order = cell.task.orders()[0].clone();
    let meta = record_take(cell, &order, 3, 0, &cfg, v, &dir.join("demo_000")).unwrap();
    (meta, Dataset::open(dir).unwrap())
}

#[test]
fn a_session_moves_the_front_camera_changes_the_lights_and_the_arm_rests_above_its_block() {
    let tmp = tempfile::tempdir().unwrap();
    let task = Task::load("stack2").unwrap();
    let mut cell = Workcell::new(task, EnvConfig::default()).unwrap();
    let (plain, pd) = session_take(&mut cell, &Variation::none(), &tmp.path().join("plain"));
    assert!(plain.session.is_zero(), "no variation, no session");
    // The camera alone: the front view changes, the top view does not.
    let camera = Variation {
        camera_jitter: 0.01,
        camera_tilt: 1.0,
        ..Variation::none()
    };
    let (cm, cd) = session_take(&mut cell, &camera, &tmp.path().join("camera"));
    assert!(cm.session.camera_offset.iter().all(|x| x.abs() <= 0.01));
    assert!(cm.session.camera_offset.iter().any(|x| x.abs() > 0.0));
    assert!(cm.session.light_gains.is_empty());
    let (p, c) = (&pd.demos[0], &cd.demos[0]);
    assert_eq!(p.frame("top", 0).unwrap(), c.frame("top", 0).unwrap());
    assert_ne!(p.frame("front", 0).unwrap(), c.frame("front", 0).unwrap());
    // The scene's camera is recorded, the session's move beside it.
    assert_eq!(plain.cameras, cm.cameras);
    // The lights alone: both views change, by the drawn gains (brighter on the whole when
    // every gain is above 1, dimmer when every one is below).
    let light = Variation {
        light_jitter: 0.5,
        ..Variation::none()
    };
    let (lm, ld) = session_take(&mut cell, &light, &tmp.path().join("light"));
    let scene_lights = rmi::demo::SessionDraw::scene_lights(&cell.model);
    assert_eq!(lm.session.light_gains.len(), scene_lights);
    assert!(lm
        .session
        .light_gains
        .iter()
        .all(|g| (0.5..=1.5).contains(g)));
    let mean = |a: ndarray::Array3<u8>| a.iter().map(|&v| v as f64).sum::<f64>() / a.len() as f64;
    let (m0, m1) = (
        mean(pd.demos[0].frame("top", 0).unwrap()),
        mean(ld.demos[0].frame("top", 0).unwrap()),
    );
    assert_ne!(m0, m1, "the lights changed nothing");
    let g = &lm.session.light_gains;
    if g.iter().all(|&g| g > 1.0) {
        assert!(m1 > m0, "brighter lights, darker frame: {m0} -> {m1}");
    } else if g.iter().all(|&g| g < 1.0) {
        assert!(m1 < m0, "dimmer lights, brighter frame: {m0} -> {m1}");
    }
    // The rest pose: at each rest after a placement the arm is away from home with
    // `above`, at home with `home`; the take succeeds either way.
    let above = Variation {
        rest_pose: rmi::demo::RestPose::Above,
        ..Variation::none()
    };
    let (am, ad) = session_take(&mut cell, &above, &tmp.path().join("above"));
    assert!(plain.success && am.success, "{plain:?}\n{am:?}");
    let joints = |d: &Dataset, f: usize| -> Vec<f64> {
        let r: ndarray::Array2<f64> =
            ndarray_npy::read_npy(d.demos[0].dir.join("robot.npy")).unwrap();
        r.row(f).iter().take(7).copied().collect()
    };
    let away = |d: &Dataset, m: &rmi::demo::DemoMeta, k: usize| {
        let (home, rest) = (joints(d, 0), joints(d, m.subgoal_frames[k] + 4));
        home.iter()
            .zip(&rest)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    for k in 0..2 {
        assert!(
            away(&pd, &plain, k) < 0.02,
            "home rest {k}: {}",
            away(&pd, &plain, k)
        );
        assert!(
            away(&ad, &am, k) > 0.1,
            "above rest {k}: {}",
            away(&ad, &am, k)
        );
    }
}

//! Robot control on the real workcell: reaching poses, straight-line moves within speed limits, friction grasps and lifts.

use nalgebra::Vector3;
use rmi::robot::{self, top_down, ArmQ, ControlConfig, Grasp, NoObserver, Panda};
use rmi::scene::{self, names, workcell_xml, SceneSpec};
use rmi::sim::{Data, Model};
use std::sync::Arc;

/// A workcell with `n` blocks in the default row, reset to `home`, and its controller.
fn workcell(n: usize) -> (Data, Panda) {
    let xml = workcell_xml(&SceneSpec::with_blocks(n)).expect("valid scene");
    let model = Arc::new(Model::from_xml_string(&xml).expect("scene loads"));
    let mut data = Data::new(&model).expect("data");
    let home = model.keyframe(names::HOME_KEY).expect("home keyframe");
    data.reset_keyframe(home).expect("reset");
    let panda = Panda::new(&data, ControlConfig::default()).expect("controller binds");
    (data, panda)
}

fn block_pos(data: &Data, i: usize) -> Vector3<f64> {
    data.body_pos(
        data.model()
            .body(&names::block_body(i))
            .expect("block body"),
    )
}

#[test]
fn reaches_commanded_poses_and_stays_there() {
    let (mut data, mut panda) = workcell(2);
    let targets = [
        (0.45, 0.0, 0.2, 0.0),
        (0.35, 0.25, 0.12, 0.6),
        (0.65, -0.25, 0.1, -0.8),
        (0.6, 0.2, 0.3, 1.2),
        (0.3, -0.3, 0.06, 0.0),
    ];
    for (x, y, z, yaw) in targets {
        let target = top_down(Vector3::new(x, y, z), yaw);
        let report = panda
            .move_to(&mut data, &target, &mut NoObserver)
            .unwrap_or_else(|e| panic!("({x}, {y}, {z}): {e}"));
        assert!(report.position_error < 0.002, "({x}, {y}, {z}): {report:?}");
        panda.hold(&mut data, 0.5, &mut NoObserver).expect("hold");
        let (ep, er) = robot::pose_distance(&panda.tcp_pose(&data), &target);
        assert!(
            ep < 0.002 && er < 0.02,
            "({x}, {y}, {z}) after 0.5 s: {ep} m, {er} rad"
        );
        let q = panda.arm_q(&data);
        for (k, (lo, hi)) in scene::ARM_JOINT_LIMITS.iter().enumerate() {
            assert!(
                *lo <= q[k] && q[k] <= *hi,
                "joint{} = {} outside its limits",
                k + 1,
                q[k]
            );
        }
    }
    let report = panda.go_home(&mut data, &mut NoObserver).expect("home");
    let err = (panda.arm_q(&data) - ArmQ::from(scene::HOME_ARM_QPOS)).amax();
    assert!(err < 0.01, "rest pose error {err} rad ({report:?})");
}

#[test]
fn cartesian_moves_follow_the_line_within_the_speed_limit() {
    let (mut data, mut panda) = workcell(1);
    let a = top_down(Vector3::new(0.35, 0.2, 0.15), 0.0);
    panda
        .move_to(&mut data, &a, &mut NoObserver)
        .expect("start pose");
    let b = top_down(Vector3::new(0.65, -0.2, 0.15), 0.0);
    let mut samples: Vec<(f64, Vector3<f64>)> = Vec::new();
    let tcp = data.model().site(names::TCP_SITE).expect("tcp");
    let mut record = |d: &Data| {
        samples.push((d.time(), d.site_pos(tcp)));
        Ok(())
    };
    panda.move_to(&mut data, &b, &mut record).expect("move");
    let (pa, pb) = (a.translation.vector, b.translation.vector);
    let dir = (pb - pa).normalize();
    let mut max_dev: f64 = 0.0;
    let mut max_speed: f64 = 0.0;
    for w in samples.windows(2) {
        let (t0, p0) = w[0];
        let (t1, p1) = w[1];
        max_speed = max_speed.max((p1 - p0).norm() / (t1 - t0));
        let rel = p1 - pa;
        max_dev = max_dev.max((rel - dir * rel.dot(&dir)).norm());
    }
    let limit = ControlConfig::default().max_linear_speed;
    assert!(samples.len() > 50, "{} ticks", samples.len());
    assert!(max_dev < 0.005, "left the straight line by {max_dev} m");
    assert!(
        max_speed < 1.1 * limit,
        "peak speed {max_speed} m/s over the {limit} m/s limit"
    );
    assert!(
        max_speed > 0.8 * limit,
        "peak speed {max_speed} m/s: the profile should use the limit"
    );
}

#[test]
fn unreachable_targets_fail_before_moving() {
    let (mut data, mut panda) = workcell(1);
    let t0 = data.time();
    let far = top_down(Vector3::new(1.5, 0.0, 0.1), 0.0);
    let e = panda.move_to(&mut data, &far, &mut NoObserver).unwrap_err();
    assert!(matches!(e, robot::Error::Unreachable { .. }), "{e}");
    assert_eq!(data.time(), t0, "the arm must not move");
    let nan = top_down(Vector3::new(f64::NAN, 0.0, 0.1), 0.0);
    let e = panda.move_to(&mut data, &nan, &mut NoObserver).unwrap_err();
    assert!(matches!(e, robot::Error::NonFiniteTarget(_)), "{e}");
    let e = panda
        .set_gripper(&mut data, 0.2, &mut NoObserver)
        .unwrap_err();
    assert!(matches!(e, robot::Error::BadGripper { .. }), "{e}");
}

#[test]
fn picks_a_block_and_lifts_it_ten_centimetres_without_dropping_it() {
    // Three blocks in a row 0.1 m apart: the middle one, block1, is at (0.5, 0).
    let (mut data, mut panda) = workcell(3);
    let start = block_pos(&data, 1);
    let side = [block_pos(&data, 0), block_pos(&data, 2)];
    panda
        .open_gripper(&mut data, &mut NoObserver)
        .expect("open");
    panda
        .move_to(
            &mut data,
            &top_down(start + Vector3::new(0.0, 0.0, 0.12), 0.0),
            &mut NoObserver,
        )
        .expect("above");
    panda
        .move_to(&mut data, &top_down(start, 0.0), &mut NoObserver)
        .expect("descend");
    let grasp = panda
        .close_gripper(&mut data, &mut NoObserver)
        .expect("close");
    let Grasp::Holding { block, width } = grasp else {
        panic!("nothing grasped: {grasp:?}")
    };
    assert_eq!(block, 1);
    assert!(
        (width - 2.0 * scene::BLOCK_HALF_SIZE).abs() < 0.004,
        "pad distance {width}"
    );
    let lift = start + Vector3::new(0.0, 0.0, 0.10);
    panda
        .move_to(&mut data, &top_down(lift, 0.0), &mut NoObserver)
        .expect("lift");
    panda.hold(&mut data, 1.0, &mut NoObserver).expect("hold");
    let held = block_pos(&data, 1);
    assert!(
        (held.z - start.z - 0.10).abs() < 0.005,
        "block rose {} m",
        held.z - start.z
    );
    assert!(
        (held.xy() - start.xy()).norm() < 0.005,
        "block slid sideways to {held:?}"
    );
    assert_eq!(panda.grasped_block(&data), Some(1), "still held");
    // Held by friction: it stays with the hand through a carry move, then falls when released.
    let carry = top_down(Vector3::new(0.4, 0.0, 0.2), 0.0);
    panda
        .move_to(&mut data, &carry, &mut NoObserver)
        .expect("carry");
    let offset = block_pos(&data, 1) - panda.tcp_pose(&data).translation.vector;
    assert!(
        offset.norm() < 0.005,
        "block moved in the hand by {offset:?}"
    );
    panda
        .open_gripper(&mut data, &mut NoObserver)
        .expect("release");
    panda.hold(&mut data, 1.0, &mut NoObserver).expect("fall");
    let dropped = block_pos(&data, 1);
    assert!(
        (dropped.z - scene::BLOCK_HALF_SIZE).abs() < 0.003,
        "released block at z {}",
        dropped.z
    );
    assert_eq!(
        panda.grasp_state(&data),
        Grasp::Empty {
            width: panda.gripper_width(&data)
        }
    );
    // The neighbours were not disturbed.
    for (i, p) in [(0, side[0]), (2, side[1])] {
        assert!(
            (block_pos(&data, i) - p).norm() < 0.002,
            "block{i} was pushed"
        );
    }
}

#[test]
fn closing_on_empty_table_reports_nothing_grasped() {
    let (mut data, mut panda) = workcell(1);
    panda
        .open_gripper(&mut data, &mut NoObserver)
        .expect("open");
    panda
        .move_to(
            &mut data,
            &top_down(Vector3::new(0.4, -0.2, 0.03), 0.0),
            &mut NoObserver,
        )
        .expect("down");
    let grasp = panda
        .close_gripper(&mut data, &mut NoObserver)
        .expect("close");
    let Grasp::Empty { width } = grasp else {
        panic!("grasped air: {grasp:?}")
    };
    assert!(
        width < 0.002,
        "fingers should close fully, pad distance {width}"
    );
}

#[test]
fn stacks_one_block_on_another_by_friction_alone() {
    let (mut data, mut panda) = workcell(3);
    let wall = std::time::Instant::now();
    let (from, onto) = (block_pos(&data, 0), block_pos(&data, 1));
    let h = scene::BLOCK_HALF_SIZE;
    let up = Vector3::new(0.0, 0.0, 0.12);
    let obs = &mut NoObserver;
    panda.open_gripper(&mut data, obs).expect("open");
    panda
        .move_to(&mut data, &top_down(from + up, 0.0), obs)
        .expect("above block0");
    panda
        .move_to(&mut data, &top_down(from, 0.0), obs)
        .expect("descend");
    assert!(matches!(
        panda.close_gripper(&mut data, obs).expect("close"),
        Grasp::Holding { block: 0, .. }
    ));
    panda
        .move_to(&mut data, &top_down(from + up, 0.0), obs)
        .expect("lift");
    panda
        .move_to(&mut data, &top_down(onto + up, 0.0), obs)
        .expect("carry");
    // Release 2 mm above the resting height on block1.
    let place = onto + Vector3::new(0.0, 0.0, 2.0 * h + 0.002);
    panda
        .move_to(&mut data, &top_down(place, 0.0), obs)
        .expect("lower");
    panda.open_gripper(&mut data, obs).expect("release");
    panda
        .move_to(&mut data, &top_down(onto + up, 0.0), obs)
        .expect("retreat");
    panda.go_home(&mut data, obs).expect("home");
    panda.hold(&mut data, 0.5, obs).expect("settle");
    let top = block_pos(&data, 0);
    let base = block_pos(&data, 1);
    println!(
        "pick-and-place: {:.2} s simulated in {:.2} s wall, block0 {:.4} m off its goal",
        data.time(),
        wall.elapsed().as_secs_f64(),
        (top - (onto + Vector3::new(0.0, 0.0, 2.0 * h))).norm()
    );
    assert!(
        (top.xy() - onto.xy()).norm() < 0.005,
        "block0 at {top:?}, block1 was at {onto:?}"
    );
    assert!(
        (top.z - (base.z + 2.0 * h)).abs() < 0.003,
        "block0 not resting on block1: z {} vs {}",
        top.z,
        base.z
    );
    assert!(
        (base - onto).norm() < 0.003,
        "block1 was pushed to {base:?}"
    );
}

#[test]
fn picks_and_lifts_across_the_whole_workspace_at_several_yaws() {
    use rmi::robot::nearest_grasp_yaw;
    let h = scene::BLOCK_HALF_SIZE;
    let (lo, hi) = (scene::WORKSPACE_MIN, scene::WORKSPACE_MAX);
    let mut worst: f64 = 0.0;
    for &x in &[lo[0] + h, 0.5, hi[0] - h] {
        for &y in &[lo[1] + h, 0.0, hi[1] - h] {
            let yaw_block: f64 = if (x + y) > 0.7 { 0.8 } else { 0.0 };
            let mut spec = SceneSpec::with_blocks(1);
            spec.blocks[0].pos = [x, y, h];
            let xml = workcell_xml(&spec).expect("valid scene");
            let model = Arc::new(Model::from_xml_string(&xml).expect("loads"));
            let mut data = Data::new(&model).expect("data");
            data.reset_keyframe(model.keyframe(names::HOME_KEY).expect("home"))
                .expect("reset");
            let mut panda = Panda::new(&data, ControlConfig::default()).expect("controller");
            let obs = &mut NoObserver;
            let start = block_pos(&data, 0);
            let yaw = nearest_grasp_yaw(yaw_block, robot::hand_yaw(&panda.tcp_pose(&data)));
            let at = |p: Vector3<f64>| top_down(p, yaw);
            let up = Vector3::new(0.0, 0.0, 0.12);
            let ctx = format!("block at ({x}, {y}), yaw {yaw:.2}");
            panda
                .move_to(&mut data, &at(start + up), obs)
                .unwrap_or_else(|e| panic!("{ctx}: {e}"));
            panda
                .move_to(&mut data, &at(start), obs)
                .unwrap_or_else(|e| panic!("{ctx}: {e}"));
            let g = panda.close_gripper(&mut data, obs).expect("close");
            assert!(matches!(g, Grasp::Holding { block: 0, .. }), "{ctx}: {g:?}");
            panda
                .move_to(&mut data, &at(start + Vector3::new(0.0, 0.0, 0.1)), obs)
                .unwrap_or_else(|e| panic!("{ctx}: {e}"));
            let lifted = block_pos(&data, 0);
            assert!(
                (lifted.z - start.z - 0.1).abs() < 0.005,
                "{ctx}: rose {}",
                lifted.z - start.z
            );
            panda
                .move_to(&mut data, &at(start + Vector3::new(0.0, 0.0, 0.002)), obs)
                .unwrap_or_else(|e| panic!("{ctx}: {e}"));
            panda.open_gripper(&mut data, obs).expect("open");
            panda
                .move_to(&mut data, &at(start + up), obs)
                .unwrap_or_else(|e| panic!("{ctx}: {e}"));
            let back = block_pos(&data, 0);
            worst = worst.max((back - start).norm());
            assert!(
                (back - start).norm() < 0.005,
                "{ctx}: put back {:.4} m away",
                (back - start).norm()
            );
        }
    }
    println!("worst put-back error over the workspace: {worst:.4} m");
}

/// Figures, not a check: `cargo test --release --test robot_control -- --ignored --nocapture`.
/// Times a full pick-and-place under the controller and, in the same run, a
/// replay of the same controls (recorded once per control tick) by bare
/// physics steps from the same start, and prints their ratio: the cost of
/// the controller (IK, gravity feed-forward, grasp checks) over the physics.
#[test]
#[ignore]
fn bench_controller_overhead_against_bare_stepping() {
    let runs = 5;
    let mut controlled = Vec::new();
    let mut replayed = Vec::new();
    let mut steps = 0;
    for _ in 0..runs {
        let (mut data, mut panda) = workcell(3);
        let substeps = panda.substeps();
        let mut ctrls: Vec<Vec<f64>> = Vec::new();
        let mut record = |d: &Data| {
            ctrls.push(d.ctrl().to_vec());
            Ok(())
        };
        let t0 = data.time();
        let wall = std::time::Instant::now();
        let (from, onto) = (block_pos(&data, 0), block_pos(&data, 1));
        let up = Vector3::new(0.0, 0.0, 0.12);
        panda.open_gripper(&mut data, &mut record).expect("open");
        panda
            .move_to(&mut data, &top_down(from + up, 0.0), &mut record)
            .expect("above");
        panda
            .move_to(&mut data, &top_down(from, 0.0), &mut record)
            .expect("descend");
        panda.close_gripper(&mut data, &mut record).expect("close");
        panda
            .move_to(&mut data, &top_down(onto + up, 0.0), &mut record)
            .expect("carry");
        let lower = top_down(onto + Vector3::new(0.0, 0.0, 0.052), 0.0);
        panda
            .move_to(&mut data, &lower, &mut record)
            .expect("lower");
        panda.open_gripper(&mut data, &mut record).expect("release");
        panda.go_home(&mut data, &mut record).expect("home");
        controlled.push(wall.elapsed().as_secs_f64());
        steps = ((data.time() - t0) / scene::TIMESTEP).round() as usize;
        let placed = block_pos(&data, 0);
        let (mut data, _) = workcell(3);
        let wall = std::time::Instant::now();
        for c in &ctrls {
            data.ctrl_mut().copy_from_slice(c);
            data.step_n(substeps).expect("replay");
        }
        replayed.push(wall.elapsed().as_secs_f64());
        let drift = (block_pos(&data, 0) - placed).norm();
        assert!(
            drift < 0.01,
            "the replay should redo the same task (block0 {drift} m apart)"
        );
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let (c, b) = (median(&mut controlled), median(&mut replayed));
    println!(
        "pick-and-place: {steps} steps ({:.2} s simulated); controlled {:.3} s wall \
         ({:.0} steps/s, {:.0}x real time), replay by bare stepping {:.3} s ({:.0} steps/s); \
         controller overhead ratio {:.2} (medians of {runs})",
        steps as f64 * scene::TIMESTEP,
        c,
        steps as f64 / c,
        steps as f64 * scene::TIMESTEP / c,
        b,
        steps as f64 / b,
        c / b
    );
}

#[test]
fn pick_and_place_skills_build_a_pyramid_and_report_typed_failures() {
    use rmi::robot::SkillConfig;
    let (mut data, mut panda) = workcell(3);
    let cfg = SkillConfig::default();
    let obs = &mut NoObserver;
    let h = scene::BLOCK_HALF_SIZE;
    // Base: block0 and block2 side by side along y with a 2 mm gap, then block1
    // on top of both. The fingers close along x when placing (yaw pi/2), so they
    // never reach into the gap between the base blocks.
    let place_yaw = std::f64::consts::FRAC_PI_2;
    let goals = [
        (0, Vector3::new(0.45, 0.126, h)),
        (2, Vector3::new(0.45, 0.074, h)),
        (1, Vector3::new(0.45, 0.1, 3.0 * h)),
    ];
    for (block, goal) in goals {
        let at = block_pos(&data, block);
        let held = panda
            .pick(&mut data, at, 0.0, &cfg, obs)
            .unwrap_or_else(|e| panic!("pick block{block}: {e}"));
        assert_eq!(held.block, block);
        assert!(
            held.offset.norm() < 0.005,
            "block{block} sits {:?} from the tcp",
            held.offset
        );
        panda
            .place(&mut data, &held, goal, place_yaw, &cfg, obs)
            .unwrap_or_else(|e| panic!("place block{block}: {e}"));
    }
    panda.go_home(&mut data, obs).expect("home");
    panda.hold(&mut data, 0.5, obs).expect("settle");
    for (block, goal) in goals {
        let err = (block_pos(&data, block) - goal).norm();
        println!("pyramid: block{block} {err:.4} m from its goal");
        assert!(err < 0.01, "block{block} ended {err:.4} m from its goal");
    }
    // An empty spot: nothing grasped, and the hand comes back up.
    let empty = Vector3::new(0.6, -0.2, h);
    let e = panda.pick(&mut data, empty, 0.0, &cfg, obs).unwrap_err();
    assert!(matches!(e, robot::Error::NothingGrasped { .. }), "{e}");
    assert!(panda.tcp_pose(&data).translation.z > empty.z + 0.1);
    // Out of reach: refused before any motion.
    let t = data.time();
    let e = panda
        .pick(&mut data, Vector3::new(1.3, 0.0, h), 0.0, &cfg, obs)
        .unwrap_err();
    assert!(matches!(e, robot::Error::Unreachable { .. }), "{e}");
    assert_eq!(data.time(), t);
}

#[test]
fn a_block_let_go_is_reported_dropped_and_control_is_deterministic() {
    use rmi::robot::SkillConfig;
    let run = || {
        let (mut data, mut panda) = workcell(2);
        let cfg = SkillConfig::default();
        let at = block_pos(&data, 1);
        let held = panda
            .pick(&mut data, at, 0.0, &cfg, &mut NoObserver)
            .expect("pick");
        (data, panda, held)
    };
    let (mut data, mut panda, held) = run();
    let (again, _, _) = run();
    assert_eq!(
        data.qpos(),
        again.qpos(),
        "same start, same commands: bit-identical state"
    );
    assert_eq!(data.qvel(), again.qvel());
    // Loosen the fingers 2 cm beyond the block: it falls, and placing it must fail.
    let loose = 2.0 * scene::BLOCK_HALF_SIZE + 0.02;
    panda
        .set_gripper(&mut data, loose, &mut NoObserver)
        .expect("loosen");
    panda.hold(&mut data, 0.5, &mut NoObserver).expect("fall");
    let goal = Vector3::new(0.4, -0.2, scene::BLOCK_HALF_SIZE);
    let e = panda
        .place(
            &mut data,
            &held,
            goal,
            0.0,
            &SkillConfig::default(),
            &mut NoObserver,
        )
        .unwrap_err();
    assert!(matches!(e, robot::Error::Dropped { block: 1, .. }), "{e}");
    assert!(
        block_pos(&data, 1).z < 0.03,
        "the block is back on the table"
    );
}

#[test]
fn a_release_point_inside_the_block_below_still_stacks_on_contact() {
    use rmi::robot::SkillConfig;
    let (mut data, mut panda) = workcell(2);
    let cfg = SkillConfig::default();
    let h = scene::BLOCK_HALF_SIZE;
    let (from, onto) = (block_pos(&data, 0), block_pos(&data, 1));
    let held = panda
        .pick(&mut data, from, 0.0, &cfg, &mut NoObserver)
        .expect("pick");
    // 6 mm too low: the held block meets block1 first and is released there.
    let goal = onto + Vector3::new(0.0, 0.0, 2.0 * h - 0.006);
    let t0 = data.time();
    panda
        .place(&mut data, &held, goal, 0.0, &cfg, &mut NoObserver)
        .expect("place on contact");
    let took = data.time() - t0;
    println!("place stopped by contact took {took:.2} s");
    // The stalled descent is cut short, not waited out to the settle timeout.
    assert!(took < 3.5, "place took {took} s");
    panda.hold(&mut data, 0.5, &mut NoObserver).expect("settle");
    let (top, base) = (block_pos(&data, 0), block_pos(&data, 1));
    assert!(
        (top.z - base.z - 2.0 * h).abs() < 0.003,
        "block0 at z {} on block1 at {}",
        top.z,
        base.z
    );
    assert!((top.xy() - base.xy()).norm() < 0.005);
    assert!((base - onto).norm() < 0.003, "block1 pushed to {base:?}");
}

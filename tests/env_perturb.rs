//! Perturbations of an episode against the real MuJoCo: a held block stays put and a grasp on it closes on nothing until its K actions pass; a displaced block goes back to its start once; drawn blocks leave the layouts unchanged.
use rmi::demo::action_for;
use rmi::env::{Env, EnvConfig, GroundTruthLabeler, Outcome, PickPlaceEnv, RewardMachineEnv};
use rmi::task::Task;

fn env(task: &str, perturb: Option<&str>) -> PickPlaceEnv {
    let cfg = EnvConfig {
        start_radius: Some(0.0),
        perturbation: perturb.map(|p| p.parse().unwrap()),
        end_on_success: false,
        ..EnvConfig::default()
    };
    PickPlaceEnv::new(Task::load(task).unwrap(), cfg).unwrap()
}

#[test]
fn a_held_block_stays_put_and_grasps_on_it_close_on_nothing_until_its_actions_pass() {
    // Control: unperturbed, the expert's first action moves block 0 to its goal.
    let mut free = env("place2", None);
    let (_, info) = free.reset(Some(1)).unwrap();
    assert_eq!(info.perturbation, None);
    let a = action_for(free.workcell(), 0).unwrap();
    let s = free.step(&a).unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::Done));
    assert!(free.workcell().at_goal(0));

    let mut held = env("place2", Some("hold:0:2"));
    let (_, info) = held.reset(Some(1)).unwrap();
    assert_eq!(info.perturbation.as_deref(), Some("hold:0:2"));
    let start = held.workcell().positions()[0];
    for k in 1..=2 {
        let a = action_for(held.workcell(), 0).unwrap();
        let s = held.step(&a).unwrap();
        assert_eq!(s.info.outcome, Some(Outcome::NothingGrasped), "action {k}");
        let moved = (held.workcell().positions()[0] - start).norm();
        assert!(moved < 1e-3, "action {k}: the held block moved {moved} m");
    }
    // The other block is not held, and after K = 2 actions block 0 is free again.
    let s = held.step(&action_for(held.workcell(), 1).unwrap()).unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::Done));
    let s = held.step(&action_for(held.workcell(), 0).unwrap()).unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::Done));
    assert!(s.info.success, "both blocks at their goals");
    // A new episode holds the block again.
    held.reset(Some(1)).unwrap();
    let s = held.step(&action_for(held.workcell(), 0).unwrap()).unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::NothingGrasped));
}

#[test]
fn a_displaced_block_goes_back_to_its_start_as_the_action_after_its_placement_begins() {
    let mut e = env("place2", Some("displace:0"));
    let (_, info) = e.reset(Some(2)).unwrap();
    assert_eq!(info.perturbation.as_deref(), Some("displace:0"));
    let start = e.workcell().positions()[0];
    // Block 1 first: nothing happens to it.
    e.step(&action_for(e.workcell(), 1).unwrap()).unwrap();
    assert!(e.workcell().at_goal(1));
    // The step that places block 0 shows it placed (the machine sees the sub-goal) ...
    let s = e.step(&action_for(e.workcell(), 0).unwrap()).unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::Done));
    assert!(s.info.success && e.workcell().at_goal(0));
    assert_eq!(s.info.perturbation.as_deref(), Some("displace:0"));
    // ... and the next moves it back before its primitive: a pick where the block was closes
    // on nothing.
    let stale = action_for(e.workcell(), 0).unwrap();
    let s = e.step(&stale).unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::NothingGrasped));
    let back = (e.workcell().positions()[0] - start).norm();
    assert!(back < 2e-3, "block 0 is {back} m from its start");
    assert!(!s.info.success && e.workcell().at_goal(1));
    assert_eq!(s.info.perturbation.as_deref(), Some("displace:0@2"));
    // Only once: placed again, it stays.
    let s = e.step(&action_for(e.workcell(), 0).unwrap()).unwrap();
    assert!(s.info.success);
    let s = e.step(&action_for(e.workcell(), 1).unwrap()).unwrap();
    assert!(s.info.success && e.workcell().at_goal(0));
    assert_eq!(s.info.perturbation.as_deref(), Some("displace:0@2"));
}

#[test]
fn drawn_blocks_follow_the_episode_and_leave_its_layout_as_it_is() {
    let cfg = |p: Option<&str>| EnvConfig {
        perturbation: p.map(|p| p.parse().unwrap()),
        ..EnvConfig::default()
    };
    let task = Task::load("place3").unwrap();
    let mut plain = PickPlaceEnv::new(task.clone(), cfg(None)).unwrap();
    let mut held = PickPlaceEnv::new(task.clone(), cfg(Some("hold:random:3"))).unwrap();
    let mut drawn = Vec::new();
    plain.reset(Some(5)).unwrap();
    held.reset(Some(5)).unwrap();
    for _ in 0..8 {
        let (_, a) = plain.reset(None).unwrap();
        let (_, b) = held.reset(None).unwrap();
        assert_eq!(a.object_poses, b.object_poses, "the same layouts");
        drawn.push(b.perturbation.unwrap());
    }
    assert!(drawn
        .iter()
        .all(|d| d.starts_with("hold:") && d.ends_with(":3")));
    let distinct: std::collections::BTreeSet<_> = drawn.iter().collect();
    assert!(distinct.len() >= 2, "one block drawn every time: {drawn:?}");
    // A block the task does not have is refused by name.
    let bad = EnvConfig {
        perturbation: Some("hold:9:3".parse().unwrap()),
        ..EnvConfig::default()
    };
    let e = PickPlaceEnv::new(task, bad).err().unwrap().to_string();
    assert!(e.contains("perturbation") && e.contains("block 9"), "{e}");
}

#[test]
fn with_resync_the_machine_follows_a_displaced_block_back_to_the_state_the_scene_shows() {
    let run = |resync: bool| {
        let e = env("place2", Some("displace:0"));
        let rm = e.task().reward_machine().clone().with_shaping(0.9).unwrap();
        let mut env = RewardMachineEnv::new(e, rm.clone(), GroundTruthLabeler).with_resync(resync);
        env.reset(Some(3)).unwrap();
        // Block 0 first: the machine leaves u0 for the state with block 0 placed.
        let s = env
            .step(&action_for(env.inner.workcell(), 0).unwrap())
            .unwrap();
        let placed0 = s.obs.rm_state;
        assert_ne!(placed0, rm.initial().0);
        // Block 0 goes back as the next action begins; that action places block 1: the
        // scene shows block 1 placed alone, a state the machine has no transition to.
        let s = env
            .step(&action_for(env.inner.workcell(), 1).unwrap())
            .unwrap();
        assert_eq!(s.info.perturbation.as_deref(), Some("displace:0@1"));
        (rm, placed0, s.obs.rm_state, s.reward, s.terminated)
    };
    let (rm, placed0, stuck, _, _) = run(false);
    assert_eq!(stuck, placed0, "without resync the machine stays");
    let (_, placed0, followed, reward, done) = run(true);
    assert_ne!(followed, placed0);
    assert!(!done && !rm.is_goal(rmi::rm::StateId(followed)));
    let task = rmi::task::Task::load("place2").unwrap();
    assert_eq!(
        task.achieved(rmi::rm::StateId(followed)),
        &[1],
        "the state with block 1 placed"
    );
    // Both states are one sub-goal from the goal (potential 0.9): the move is paid as a step
    // that stays, gamma Psi - Psi (eq. 7 with no sparse reward).
    assert!((reward - (0.9 * 0.9 - 0.9)).abs() < 1e-12, "{reward}");
}

//! One conformance suite over every registered environment id: the reset/step contract, observations inside their space, determinism, fresh resets, owned observations, truncation and bad actions.
use rand::SeedableRng;
use rmi::env::{ids, make, Env, Outcome, PickPlace, RegisteredEnv, ResetOptions, Step};

fn expert_action(env: &RegisteredEnv, block: usize) -> PickPlace {
    rmi::demo::action_for(env.inner.inner.workcell(), block).unwrap()
}

fn same_step<O: PartialEq + std::fmt::Debug>(a: &Step<O>, b: &Step<O>) {
    assert_eq!(a.obs, b.obs, "observations differ");
    assert_eq!(a.reward.to_bits(), b.reward.to_bits());
    assert_eq!((a.terminated, a.truncated), (b.terminated, b.truncated));
    assert_eq!(a.info, b.info);
}

#[test]
fn every_registered_env_conforms() {
    let all = ids();
    assert_eq!(
        all,
        [
            "rmi/Stack2-v0",
            "rmi/Place2-v0",
            "rmi/Pyramid3-v0",
            "rmi/Stack3-v0",
            "rmi/Place3-v0"
        ]
    );
    for id in &all {
        let mut env = make(id).unwrap();
        let obs_space = env.observation_space();
        let act_space = env.action_space();
        let (obs0, info0) = env.reset(Some(3)).unwrap();
        assert!(
            obs_space.contains(&obs0.to_value()),
            "{id}: reset observation outside its space"
        );
        assert_eq!(obs0.rm_state, 0, "{id}: episodes start in u0");
        assert_eq!(info0.outcome, None);
        assert_eq!(
            info0.object_poses.len(),
            env.inner.inner.task().num_blocks()
        );
        assert!(!info0.success && info0.placement_error > 0.05);

        // A seeded random action, then the expert's first sub-goal.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let random = env.action_from_value(&act_space.sample(&mut rng)).unwrap();
        let first = env.inner.inner.task().orders()[0][0];
        let s1 = env.step(&random).unwrap();
        assert!(
            obs_space.contains(&s1.obs.to_value()),
            "{id}: step observation outside its space"
        );
        assert!(s1.reward.is_finite() && s1.info.rm_reward == Some(s1.reward));
        let expert = expert_action(&env, first);
        let s2 = env.step(&expert).unwrap();
        assert_eq!(
            s2.info.outcome,
            Some(Outcome::Done),
            "{id}: expert primitive failed"
        );
        assert_ne!(
            s2.obs.rm_state, 0,
            "{id}: RM did not leave u0 after a sub-goal"
        );
        assert!(
            s2.reward.abs() < 1e-12,
            "{id}: moving closer to the goal pays 0 under shaping, got {}",
            s2.reward
        );
        assert!(s2.info.placement_error < info0.placement_error);

        // Determinism: a fresh env with the same seed and actions gives bit-identical steps.
        let mut twin = make(id).unwrap();
        let (t0, ti0) = twin.reset(Some(3)).unwrap();
        assert_eq!(t0, obs0, "{id}: same seed, different first observation");
        assert_eq!(ti0, info0);
        same_step(&twin.step(&random).unwrap(), &s1);
        same_step(&twin.step(&expert).unwrap(), &s2);

        // Reset leaves nothing of the last episode; observations are owned copies.
        let (mut again, _) = env.reset(Some(3)).unwrap();
        assert_eq!(
            again, obs0,
            "{id}: reset kept state from the previous episode"
        );
        again.top_rgb.fill(0);
        again.front_rgb.fill(0);
        let (fresh, _) = env.reset(Some(3)).unwrap();
        assert_eq!(
            fresh, obs0,
            "{id}: mutating an observation changed the simulator"
        );
        let (other, _) = env.reset(Some(4)).unwrap();
        assert!(obs_space.contains(&other.to_value()));
        // Options: this episode's start radius, seeded like the rest.
        let opts = ResetOptions {
            start_radius: Some(0.01),
        };
        let (j1, ji1) = env.reset_with(Some(5), &opts).unwrap();
        let (j2, _) = twin.reset_with(Some(5), &opts).unwrap();
        assert_eq!(j1, j2, "{id}: drawn resets with the same seed differ");
        assert_ne!(
            ji1.object_poses, info0.object_poses,
            "{id}: start radius option ignored"
        );
        // Radius 0: the task's exact layout, whatever the seed.
        let exact = ResetOptions {
            start_radius: Some(0.0),
        };
        let (_, e1) = env.reset_with(Some(6), &exact).unwrap();
        let (_, e2) = env.reset_with(Some(7), &exact).unwrap();
        let task = env.inner.inner.task().clone();
        for (p, b) in e1.object_poses.iter().zip(&task.spec.blocks) {
            assert!(
                (p[0] - b.start[0]).abs() < 2e-3 && (p[1] - b.start[1]).abs() < 2e-3,
                "{id}: {p:?} against {:?}",
                b.start
            );
        }
        assert_eq!(e1.object_poses, e2.object_poses, "{id}");
        // The default start radius is the task's, 3 cm: every block within it of its start.
        let (_, d) = env.reset(Some(8)).unwrap();
        for (p, b) in d.object_poses.iter().zip(&task.spec.blocks) {
            let r = ((p[0] - b.start[0]).powi(2) + (p[1] - b.start[1]).powi(2)).sqrt();
            assert!(r <= 0.03 + 2e-3, "{id}: {r}");
        }
        let e = env
            .reset_with(
                Some(5),
                &ResetOptions {
                    start_radius: Some(0.5),
                },
            )
            .expect_err("refused")
            .to_string();
        assert!(e.contains("start_radius") && e.contains("0.5"), "{id}: {e}");
    }
}

#[test]
fn bad_actions_are_outcomes_or_clear_errors_never_panics() {
    let mut env = make("rmi/Stack2-v0").unwrap();
    let (obs, info) = env.reset(Some(0)).unwrap();
    let size = obs.top_rgb.shape()[0] as i64;
    // Outside the image.
    let s = env
        .step(&PickPlace {
            pick: [-1, 10],
            place: [10, 10],
        })
        .unwrap();
    assert!(
        matches!(s.info.outcome, Some(Outcome::OutsideImage { .. })),
        "{:?}",
        s.info.outcome
    );
    let s = env
        .step(&PickPlace {
            pick: [size / 2, size / 2],
            place: [size, 3],
        })
        .unwrap();
    assert!(matches!(s.info.outcome, Some(Outcome::OutsideImage { .. })));
    // A pick on the empty table in the workspace: nothing grasped, nothing moved.
    let cam = env.inner.inner.workcell().top_camera();
    let (u, v) = cam
        .pixel_of(nalgebra::Vector3::new(0.45, -0.25, 0.0))
        .unwrap();
    let s = env
        .step(&PickPlace {
            pick: [u as i64, v as i64],
            place: [u as i64, v as i64],
        })
        .unwrap();
    assert_eq!(s.info.outcome, Some(Outcome::NothingGrasped));
    assert_eq!(s.info.object_poses, info.object_poses);
    // Outside the robot's workspace (the image corner sees the floor or the table edge).
    let s = env
        .step(&PickPlace {
            pick: [0, 0],
            place: [5, 5],
        })
        .unwrap();
    assert!(
        matches!(s.info.outcome, Some(Outcome::OutsideWorkspace { .. })),
        "{:?}",
        s.info.outcome
    );
    // Values outside the action space are rejected with the reason.
    let err = env
        .action_from_value(&rmi::env::Value::Ints(vec![1, 2, 3]))
        .unwrap_err();
    assert!(err.to_string().contains("action space"), "{err}");
    let err = env
        .action_from_value(&rmi::env::Value::Ints(vec![1, 2, 3, size]))
        .unwrap_err();
    assert!(err.to_string().contains("u_pick"), "{err}");
    let err = make("rmi/Stack9-v0").err().expect("unknown id is an error");
    assert!(err.to_string().contains("rmi/Place3-v0"), "{err}");
}

#[test]
fn time_limit_truncates_without_terminating() {
    let mut env = make("rmi/Stack2-v0").unwrap();
    env.reset(Some(1)).unwrap();
    let noop = PickPlace {
        pick: [-5, -5],
        place: [0, 0],
    };
    let limit = rmi::env::max_steps(2);
    for k in 1..=limit {
        let s = env.step(&noop).unwrap();
        assert!(!s.terminated);
        assert_eq!(s.truncated, k == limit, "step {k}");
        // Staying in a non-goal RM state is slightly negative under shaping.
        assert!(s.reward < 0.0 && s.reward > -0.1, "{}", s.reward);
    }
}

#[test]
fn the_expert_completes_an_episode_and_terminates_with_reward_one() {
    let mut env = make("rmi/Stack2-v0").unwrap();
    env.reset(Some(2)).unwrap();
    let order = env.inner.inner.task().orders()[0].clone();
    let mut last = None;
    for b in order {
        let a = expert_action(&env, b);
        last = Some(env.step(&a).unwrap());
    }
    let s = last.unwrap();
    assert!(s.terminated && !s.truncated && s.info.success);
    assert!(
        (s.reward - 1.0).abs() < 1e-12,
        "reaching the goal pays 1, got {}",
        s.reward
    );
    assert_eq!(s.info.env_reward, 1.0);
    assert!(
        env.step(&PickPlace {
            pick: [1, 1],
            place: [1, 1]
        })
        .is_err(),
        "stepping a finished episode must be an error"
    );
}

/// A labeling function that never sees a sub-goal.
struct Blind;

impl rmi::env::Labeler for Blind {
    fn labels(
        &mut self,
        _obs: &rmi::env::Observation,
        _info: &rmi::env::Info,
    ) -> rmi::env::Result<Vec<rmi::rm::PropositionId>> {
        Ok(Vec::new())
    }
}

#[test]
fn only_the_reward_machine_ends_an_episode() {
    // A registered environment turns the pose-based ending off, whatever its configuration
    // asked: the machine is the one source of termination.
    let env = rmi::env::make_with(
        "rmi/Stack2-v0",
        rmi::env::EnvConfig {
            end_on_success: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(!env.inner.inner.workcell().cfg.end_on_success);
    // The pose success without the machine's goal (a labeler that never fires) ends
    // nothing: the episode goes on, and the next step is accepted.
    let task = rmi::task::Task::load("stack2").unwrap();
    let inner = rmi::env::PickPlaceEnv::new(
        task.clone(),
        rmi::env::EnvConfig {
            end_on_success: false,
            ..Default::default()
        },
    )
    .unwrap();
    let rm = task.reward_machine().clone().with_shaping(0.9).unwrap();
    let mut env = rmi::env::RewardMachineEnv::new(inner, rm, Blind);
    env.reset(Some(1)).unwrap();
    let mut last = None;
    for b in task.orders()[0].clone() {
        let a = rmi::demo::action_for(env.inner.workcell(), b).unwrap();
        last = Some(env.step(&a).unwrap());
    }
    let s = last.unwrap();
    assert!(s.info.success, "the expert succeeded on the poses");
    assert!(!s.terminated, "but the machine is not at its goal");
    env.step(&PickPlace {
        pick: [1, 1],
        place: [1, 1],
    })
    .expect("the episode goes on");
    // The control: the ground-truth labeler on the same episode ends it at the goal.
    let mut gt = make("rmi/Stack2-v0").unwrap();
    gt.reset(Some(1)).unwrap();
    let mut last = None;
    for b in task.orders()[0].clone() {
        let a = rmi::demo::action_for(gt.inner.inner.workcell(), b).unwrap();
        last = Some(gt.step(&a).unwrap());
    }
    assert!(last.unwrap().terminated);
}

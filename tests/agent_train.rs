//! DQRM mechanics end to end on Stack-2 (real MuJoCo, renderer and ONNX Runtime): demonstrations fill the buffers, losses are finite, eval.csv holds the means of the held-out episodes of eval_episodes.csv, a resumed run equals an uninterrupted one, a finished run extends, opening a run to look at it changes nothing, and bad inputs are refused before training. Learning itself is shown by the runs in docs/results.md, not here.
use std::path::{Path, PathBuf};

use rmi::agent::{Dqrm, DqrmConfig, RmChoice, MARGIN_RADIUS};
use rmi::rm::StateId;

mod cli_util;

/// Stack-2 demonstrations and the RM inferred from them, recorded once per test binary.
fn stack2() -> &'static (tempfile::TempDir, PathBuf, PathBuf) {
    static DATA: std::sync::OnceLock<(tempfile::TempDir, PathBuf, PathBuf)> =
        std::sync::OnceLock::new();
    DATA.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (demos, rm) = cli_util::record_and_infer("stack2", dir.path());
        (dir, demos, rm)
    })
}

/// A few-episode configuration: small batches, one update per state, one thread (so that
/// the run is reproducible bit for bit).
fn small(demos: &Path, rm: RmChoice) -> DqrmConfig {
    DqrmConfig {
        task: "stack2".into(),
        rm,
        demos: demos.to_path_buf(),
        episodes: 4,
        seed: 3,
        batch: 2,
        updates_per_episode: 1,
        pretrain_updates: 3,
        eval_every: 2,
        eval_episodes: 2,
        checkpoint_every: 2,
        threads: 1,
        ..DqrmConfig::default()
    }
}

/// Every file of a folder with its bytes, by relative path.
fn snapshot(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

/// `train.csv` without its wall-time columns.
fn train_rows(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("train.csv"))
        .unwrap()
        .lines()
        .map(|l| l.split(',').take(10).collect::<Vec<_>>().join(","))
        .collect()
}

#[test]
fn training_fills_buffers_logs_finite_losses_and_a_resumed_run_equals_an_uninterrupted_one() {
    let (_keep, demos, rm) = stack2();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = small(demos, RmChoice::Inferred(rm.clone()));

    // Uninterrupted.
    let a = tmp.path().join("a");
    let mut agent = Dqrm::new(cfg.clone(), &a, false).unwrap();
    let n = agent.reward_machine().num_states();
    assert_eq!(n, 3, "the inferred Stack-2 RM");
    let demo_sizes = agent.demo_sizes();
    let u0 = agent.reward_machine().initial().0;
    assert!(
        demo_sizes[u0] >= 1,
        "demonstrations in u0's buffer: {demo_sizes:?}"
    );
    assert_eq!(
        demo_sizes.iter().sum::<usize>(),
        2,
        "Stack-2's demonstration has two primitives"
    );
    let summary = agent.train(None, &mut |_, _| {}).unwrap();
    assert_eq!(summary.episodes, 4);
    assert_eq!(summary.evaluations, 2);
    let sizes = agent.buffer_sizes();
    assert!(
        sizes[u0] > demo_sizes[u0],
        "agent transitions in u0's buffer: {sizes:?}"
    );
    drop(agent);

    let eval = std::fs::read_to_string(a.join("eval.csv")).unwrap();
    let mut lines = eval.lines();
    assert_eq!(
        lines.next(),
        Some("episode,total_reward,placement_error,success,steps")
    );
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 2, "{eval}");
    assert!(
        rows[0].starts_with("2,") && rows[1].starts_with("4,"),
        "{eval}"
    );
    // Each evaluation row is the mean of its held-out episodes, one per layout, the same
    // layouts at every evaluation; success is a rate.
    let per = std::fs::read_to_string(a.join("eval_episodes.csv")).unwrap();
    let mut plines = per.lines();
    assert_eq!(
        plines.next(),
        Some("episode,layout,layout_seed,total_reward,placement_error,success,steps")
    );
    let prow: Vec<Vec<&str>> = plines.map(|l| l.split(',').collect()).collect();
    assert_eq!(prow.len(), 4, "two evaluations of two layouts: {per}");
    assert_eq!(
        prow[0][2], prow[2][2],
        "the same layouts at every evaluation"
    );
    assert_ne!(prow[0][2], prow[1][2], "two layouts");
    for (k, row) in rows.iter().enumerate() {
        let f: Vec<f64> = row.split(',').map(|x| x.parse().unwrap()).collect();
        let eps = &prow[2 * k..2 * k + 2];
        let mean = |i: usize| {
            eps.iter()
                .map(|r| r[i].parse::<f64>().unwrap())
                .sum::<f64>()
                / 2.0
        };
        assert!(
            (f[1] - mean(3)).abs() < 1e-5,
            "total reward mean: {row} {eps:?}"
        );
        assert!((f[3] - mean(5)).abs() < 1e-9, "success rate: {row} {eps:?}");
        assert!((0.0..=1.0).contains(&f[3]));
    }
    let train = train_rows(&a);
    assert_eq!(train.len(), 5);
    for row in &train[1..] {
        let f: Vec<&str> = row.split(',').collect();
        let (lp, lq): (f64, f64) = (f[7].parse().unwrap(), f[8].parse().unwrap());
        assert!(
            lp.is_finite() && lq.is_finite() && lp >= 0.0,
            "losses of {row}"
        );
        assert!(f[9].parse::<usize>().unwrap() >= 1, "updates ran: {row}");
    }
    for f in [
        "config.json",
        "checkpoint/state.json",
        "checkpoint/networks.safetensors",
        "curves.png",
    ] {
        assert!(a.join(f).is_file(), "{f} written");
    }

    // Interrupted after 2 episodes (the checkpoint), then resumed.
    let b = tmp.path().join("b");
    let mut first = Dqrm::new(cfg.clone(), &b, false).unwrap();
    first.train(Some(2), &mut |_, _| {}).unwrap();
    drop(first);
    // A new run may not overwrite it.
    let err = Dqrm::new(cfg.clone(), &b, false)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("--resume"), "{err}");
    // A checkpoint of another run is refused, saying why.
    let other = DqrmConfig {
        seed: 4,
        ..cfg.clone()
    };
    let err = Dqrm::new(other, &b, true)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("seed"), "{err}");
    let mut resumed = Dqrm::new(cfg.clone(), &b, true).unwrap();
    assert_eq!(resumed.episodes_done(), 2);
    resumed.train(None, &mut |_, _| {}).unwrap();
    drop(resumed);
    assert_eq!(
        std::fs::read_to_string(b.join("eval.csv")).unwrap(),
        eval,
        "evaluations of the resumed run"
    );
    assert_eq!(
        train_rows(&b),
        train,
        "training episodes of the resumed run"
    );

    // Opening the run to look at it writes nothing, and its policy runs on new layouts.
    let before = snapshot(&a);
    let mut look = Dqrm::open_run(&a).unwrap();
    assert_eq!(look.episodes_done(), 4);
    let seeds = look.held_out_seeds(0, 2);
    assert!(!look.evaluation_seeds().iter().any(|s| seeds.contains(s)));
    let episodes = look.evaluate_layouts(&seeds, &mut |_| {}).unwrap();
    assert_eq!(episodes.len(), 2);
    assert!(
        look.train(None, &mut |_, _| {}).is_err(),
        "inspecting is not training"
    );
    drop(look);
    assert!(
        before == snapshot(&a),
        "the run folder changed while it was looked at"
    );

    // A finished run extends to more episodes; epsilon keeps its horizon of 4 episodes.
    let longer = DqrmConfig {
        episodes: 6,
        ..cfg.clone()
    };
    let mut more = Dqrm::new(longer, &b, true).unwrap();
    let s = more.train(None, &mut |_, _| {}).unwrap();
    assert_eq!(s.episodes, 6);
    drop(more);
    let rows = train_rows(&b);
    assert_eq!(rows.len(), 7, "{rows:?}");
    let eps: Vec<f64> = rows[1..]
        .iter()
        .map(|r| r.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert!((eps[3] - cfg.epsilon_end).abs() < 1e-6, "{eps:?}");
    assert!((eps[4] - cfg.epsilon_end).abs() < 1e-6 && (eps[5] - cfg.epsilon_end).abs() < 1e-6);
}

#[test]
fn update_rounds_train_the_states_the_episode_fed_or_every_state() {
    use rmi::agent::schedule::UpdateStates;
    let (_keep, demos, rm) = stack2();
    let tmp = tempfile::tempdir().unwrap();
    let mut fewer = 0;
    for setting in [UpdateStates::All, UpdateStates::Visited] {
        let cfg = DqrmConfig {
            update_states: setting,
            updates_per_episode: 2,
            episodes: 4,
            eval_every: 100,
            checkpoint_every: 100,
            ..small(demos, RmChoice::Inferred(rm.clone()))
        };
        let mut agent = Dqrm::new(cfg, &tmp.path().join(setting.name()), false).unwrap();
        let machine = agent.reward_machine().clone();
        let non_goal: Vec<usize> = (0..machine.num_states())
            .filter(|&u| !machine.is_goal(StateId(u)))
            .collect();
        assert_eq!(non_goal.len(), 2, "Stack-2: u0 and u1");
        for e in 1..=4 {
            let before = agent.buffer_sizes();
            let mut updates = None;
            agent
                .train(Some(e), &mut |r, _| updates = Some(r.updates))
                .unwrap();
            let after = agent.buffer_sizes();
            let fed = non_goal.iter().filter(|&&u| after[u] > before[u]).count();
            assert!(fed >= 1, "every episode starts in u0");
            let trained = match setting {
                UpdateStates::All => non_goal.len(),
                UpdateStates::Visited => fed,
            };
            // Every non-goal state holds a demonstration whose place ran: both heads train.
            assert_eq!(
                updates,
                Some(2 * 2 * trained),
                "{} episode {e}: buffers {before:?} -> {after:?}",
                setting.name()
            );
            if setting == UpdateStates::Visited && fed < non_goal.len() {
                fewer += 1;
            }
        }
    }
    assert!(
        fewer >= 1,
        "control: some episode stayed in u0, where `visited` trains less than `all`"
    );
}

#[test]
fn bad_inputs_are_refused_before_training() {
    let (_keep, demos, rm) = stack2();
    let tmp = tempfile::tempdir().unwrap();
    // An RM inferred for Stack-2 used on Place-2, with Place-2's own demonstrations: the
    // inferred-task check is what refuses.
    let place2 = tmp.path().join("place2");
    std::fs::create_dir_all(&place2).unwrap();
    let (place2_demos, _) = cli_util::record_and_infer("place2", &place2);
    let cfg = DqrmConfig {
        task: "place2".into(),
        ..small(&place2_demos, RmChoice::Inferred(rm.clone()))
    };
    let err = Dqrm::new(cfg, &tmp.path().join("x"), false)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("inferred from demonstrations of task \"stack2\""),
        "{err}"
    );
    // Stack-2 demonstrations for a Place-2 agent on the ground truth.
    let cfg = DqrmConfig {
        task: "place2".into(),
        ..small(demos, RmChoice::GroundTruth)
    };
    let err = Dqrm::new(cfg, &tmp.path().join("y"), false)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        err.contains("demonstration of task") && err.contains("meta.json"),
        "{err}"
    );
    // ResNet-50 has no bundled weights: no silent random trunk.
    let cfg = DqrmConfig {
        backbone: "resnet50".into(),
        ..small(demos, RmChoice::GroundTruth)
    };
    let err = Dqrm::new(cfg, &tmp.path().join("z"), false)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("--weights"), "{err}");
    // Nothing was written for the refused runs.
    for d in ["x", "y", "z"] {
        assert!(!tmp.path().join(d).join("eval.csv").exists());
    }
}

#[test]
fn an_rm_without_a_reachable_goal_is_refused() {
    use rmi::rm::{Guard, PropositionId, State, StateId};
    let st = |n: &str| State {
        name: n.into(),
        proposition: None,
        prototype: None,
    };
    let mut rm = rmi::rm::RewardMachine::new(st("u0"));
    let p = rm.add_proposition("p");
    let u1 = rm.add_state(st("u1")).unwrap();
    let u2 = rm.add_state(st("u2")).unwrap();
    rm.add_transition(StateId(0), u1, Guard::proposition(p), 0.0)
        .unwrap();
    rm.add_goal(u2).unwrap();
    let err = rmi::agent::rm_source::check_goal_reachable(&rm, &RmChoice::GroundTruth)
        .expect_err("refused")
        .to_string();
    assert!(err.contains("no goal state is reachable"), "{err}");
    // The control: with an edge into the goal it is accepted.
    rm.add_transition(u1, u2, Guard::proposition(PropositionId(0)), 1.0)
        .unwrap();
    rmi::agent::rm_source::check_goal_reachable(&rm, &RmChoice::GroundTruth).unwrap();
}

#[test]
fn pre_training_on_the_demonstrations_makes_the_greedy_pick_the_demonstrated_one() {
    // DQfD's pre-training (TD + large-margin samples on the demonstrations alone) must move
    // the greedy pick of each demonstrated frame to within the margin radius of the
    // demonstrated pixel. The control: before it, the zero-initialised head is flat, and its
    // argmax (the first masked pixel) is far from every demonstrated pick.
    let (_keep, demos, rm) = stack2();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = DqrmConfig {
        batch: 8,
        pretrain_updates: 40,
        ..small(demos, RmChoice::Inferred(rm.clone()))
    };
    let mut agent = Dqrm::new(cfg, tmp.path(), false).unwrap();
    let distances = |agent: &mut Dqrm| -> Vec<usize> {
        let n = agent.reward_machine().num_states();
        let mut out = Vec::new();
        for u in 0..n {
            let demos: Vec<_> = agent.buffer(StateId(u)).demos().to_vec();
            for t in demos {
                let q = agent.pick_q(StateId(u), t.s.rgb.view()).unwrap().unwrap();
                let ((r, c), _) = agent.mask().argmax(&q);
                let (er, ec) = (t.action.pick[1] as usize, t.action.pick[0] as usize);
                out.push(r.abs_diff(er).max(c.abs_diff(ec)));
            }
        }
        out
    };
    let before = distances(&mut agent);
    assert_eq!(before.len(), 2, "Stack-2's two demonstrated picks");
    assert!(
        before.iter().all(|&d| d > MARGIN_RADIUS),
        "the untrained head already prefers the demonstrated picks: {before:?}"
    );
    agent.pretrain().unwrap();
    let after = distances(&mut agent);
    assert!(
        after.iter().all(|&d| d <= MARGIN_RADIUS),
        "greedy picks {after:?} pixels from the demonstrated ones after pre-training"
    );
}

#[test]
fn a_perturbed_run_records_each_episodes_perturbation_and_its_rule_is_a_setting() {
    use rmi::agent::log::{EVAL_EPISODES_HEADER, EVAL_EPISODES_PERTURBED_HEADER};
    use rmi::agent::PathRule;
    let (_keep, demos, rm) = stack2();
    let tmp = tempfile::tempdir().unwrap();
    let cfg = DqrmConfig {
        episodes: 2,
        keep_paths: true,
        resync: true,
        perturbation: Some("hold:random:2".parse().unwrap()),
        ..small(demos, RmChoice::Inferred(rm.clone()))
    };
    let out = tmp.path().join("held");
    let mut agent = Dqrm::new(cfg.clone(), &out, false).unwrap();
    assert_eq!(agent.path_rule(), PathRule::KeepPaths);
    agent.train(None, &mut |_, _| {}).unwrap();
    drop(agent);
    let text = std::fs::read_to_string(out.join("eval_episodes.csv")).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some(EVAL_EPISODES_PERTURBED_HEADER));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 2, "one evaluation of 2 episodes: {rows:?}");
    for r in &rows {
        let p = r.rsplit(',').next().unwrap();
        assert!(p == "hold:0:2" || p == "hold:1:2", "{r}");
    }
    // The perturbation and the rule are settings of the run: a resume with others is refused.
    for other in [
        DqrmConfig {
            perturbation: None,
            ..cfg.clone()
        },
        DqrmConfig {
            keep_paths: false,
            ..cfg.clone()
        },
    ] {
        let err = Dqrm::new(other, &out, true)
            .err()
            .expect("refused")
            .to_string();
        assert!(
            err.contains("perturbation") || err.contains("keep_paths"),
            "{err}"
        );
    }
    // Looked at, the run's networks play under any rule and perturbation, and write nothing.
    let mut look = Dqrm::open_run(&out).unwrap();
    look.set_path_rule(PathRule::Repeat).unwrap();
    look.set_perturbation(None).unwrap();
    let seeds = look.held_out_seeds(0, 1);
    let e = look.evaluate_layouts(&seeds, &mut |_| {}).unwrap();
    assert_eq!(e[0].perturbation, None);
    let err = look
        .set_perturbation(Some("hold:purple:2".parse().unwrap()))
        .unwrap_err()
        .to_string();
    assert!(err.contains("--perturb") && err.contains("purple"), "{err}");
    drop(look);
    // An unperturbed run keeps the header of the runs before perturbations.
    let plain = tmp.path().join("plain");
    let mut agent = Dqrm::new(
        DqrmConfig {
            episodes: 2,
            ..small(demos, RmChoice::Inferred(rm.clone()))
        },
        &plain,
        false,
    )
    .unwrap();
    agent.train(None, &mut |_, _| {}).unwrap();
    drop(agent);
    let text = std::fs::read_to_string(plain.join("eval_episodes.csv")).unwrap();
    assert_eq!(text.lines().next(), Some(EVAL_EPISODES_HEADER));
    assert_eq!(text.lines().nth(1).unwrap().split(',').count(), 7);
}

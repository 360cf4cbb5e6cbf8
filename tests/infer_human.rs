//! `rmi demos --human` (take jitter, rest lengths, speeds, hesitations, pixel noise) on every built-in task infers the exact reward machine with automatic parameters (one seed each; `scripts/human_robustness.sh` measures more).

mod cli_util;
use cli_util::rmi;

#[test]
fn human_demonstrations_of_every_builtin_task_infer_the_exact_machine() {
    for task in ["stack2", "place2", "pyramid3", "stack3", "place3"] {
        let dir = tempfile::tempdir().unwrap();
        let (demos, out) = (dir.path().join("demos"), dir.path().join("rm"));
        let (demos, out) = (demos.to_str().unwrap(), out.to_str().unwrap());
        rmi(&[
            "demos", "--task", task, "--out", demos, "--seed", "0", "--human",
        ]);
        let report = rmi(&["infer", "--demos", demos, "--out", out]);
        let verdict = rmi(&[
            "compare",
            "--rm",
            &format!("{out}/rm.json"),
            "--demos",
            demos,
        ]);
        let v: serde_json::Value = serde_json::from_str(verdict.lines().last().unwrap()).unwrap();
        assert_eq!(
            v["isomorphic"], true,
            "{task} --human seed 0: {verdict}\n{report}"
        );
    }
}

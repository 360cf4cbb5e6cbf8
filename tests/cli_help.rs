//! `rmi --help` and the help of every subcommand it lists (and of theirs, such as `rmi bench
//! sim`) print with exit code 0 and give an example. The subcommands are read from the
//! "Commands:" section of each help, so a new one is covered without editing this test.
use std::process::Command;

/// `rmi ARGS...`: exit status, stdout and stderr.
fn rmi(args: &[&str]) -> (std::process::ExitStatus, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rmi"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The subcommand names of a help text's "Commands:" section, `help` left out.
fn commands(help: &str) -> Vec<String> {
    help.lines()
        .skip_while(|l| l.trim() != "Commands:")
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        // Entries are indented two spaces; a wrapped description is indented further.
        .filter(|l| l.starts_with("  ") && !l.starts_with("   "))
        .filter_map(|l| l.split_whitespace().next())
        .filter(|name| *name != "help")
        .map(String::from)
        .collect()
}

/// The help of `rmi PATH... --help`, checked, and then that of each subcommand it lists.
fn check(path: &[String], seen: &mut Vec<String>) {
    let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
    args.push("--help");
    let (status, help, err) = rmi(&args);
    let shown = format!("rmi {}", args.join(" "));
    assert!(status.success(), "{shown} exited with {status}: {err}");
    assert!(help.contains("Usage:"), "{shown} printed no usage:\n{help}");
    assert!(
        help.contains("Example"),
        "{shown} gives no example:\n{help}"
    );
    seen.push(path.join(" "));
    for sub in commands(&help) {
        let mut next = path.to_vec();
        next.push(sub);
        check(&next, seen);
    }
}

#[test]
fn every_help_reads_with_an_example() {
    let mut seen = Vec::new();
    check(&[], &mut seen);
    // The sections were read: the top level lists the pipeline's commands, and bench its
    // own.
    for c in [
        "run",
        "render",
        "demos",
        "expert",
        "infer",
        "compare",
        "classify",
        "train",
        "plot",
        "experiment",
        "bench",
        "bench sim",
        "bench infer",
    ] {
        assert!(
            seen.iter().any(|s| s == c),
            "`rmi {c} --help` not reached: {seen:?}"
        );
    }
}

#[test]
fn the_commands_section_is_parsed() {
    let help = "Usage: rmi <COMMAND>\n\nCommands:\n  run    The main job\n  bench  Benchmarks that\n         wrap\n  help   Print this message\n\nOptions:\n  -h, --help  Print help\n";
    assert_eq!(commands(help), ["run", "bench"]);
    assert!(commands("Usage: rmi run [OPTIONS]\n\nOptions:\n  --task <TASK>\n").is_empty());
}

/// Control: an unknown subcommand is refused, so the successes above mean something.
#[test]
fn an_unknown_subcommand_exits_non_zero() {
    let (status, _, err) = rmi(&["no-such-command"]);
    assert!(!status.success(), "rmi no-such-command succeeded");
    assert!(err.contains("no-such-command"), "{err}");
    let (status, _, _) = rmi(&["bench", "no-such-target", "--help"]);
    assert!(
        !status.success(),
        "rmi bench no-such-target --help succeeded"
    );
}

//! The environment's and the recorder's errors are typed (their own enums, I/O as I/O
//! naming the path), so callers and the Python bindings can tell bad input from failures.
use rmi::env::{Env, EnvConfig, PickPlaceEnv, TimeLimit, Value};
use rmi::task::Task;

#[test]
fn environment_errors_are_typed() {
    use rmi::env::Error as E;
    let e = rmi::env::make("rmi/Nope-v0").err().expect("unknown id");
    assert!(
        matches!(&e, E::UnknownId { id, .. } if id == "rmi/Nope-v0"),
        "{e}"
    );
    let env = PickPlaceEnv::new(Task::load("stack2").unwrap(), EnvConfig::default()).unwrap();
    let e = env
        .action_from_value(&Value::Ints(vec![0, 0, 256, 0]))
        .unwrap_err();
    assert!(
        matches!(e, E::InvalidAction { .. }) && e.to_string().contains("not in the action space"),
        "{e}"
    );
    let e = TimeLimit::new(env, 0).err().expect("zero steps");
    assert!(matches!(e, E::InvalidArgument { .. }), "{e}");
}

#[test]
fn recording_errors_are_typed_and_io_names_the_path() {
    use rmi::demo::{DatasetError, RecordConfig, Variation};
    let bad = Variation {
        take_jitter: -1.0,
        ..Variation::none()
    };
    let e = bad.validate().unwrap_err();
    assert!(
        matches!(e, DatasetError::InvalidSetting(_)) && e.to_string().contains("--take-jitter"),
        "{e}"
    );
    // A folder that cannot be created (its parent is a file): an I/O error naming it.
    let t = tempfile::tempdir().unwrap();
    let file = t.path().join("plain-file");
    std::fs::write(&file, b"x").unwrap();
    let mut cell =
        rmi::env::Workcell::new(Task::load("stack2").unwrap(), EnvConfig::default()).unwrap();
    let e = rmi::demo::record_demo(
        &mut cell,
        &[0, 1],
        0,
        &RecordConfig::default(),
        &file.join("demo_000"),
    )
    .unwrap_err();
    assert!(
        matches!(e, DatasetError::Io(_)) && e.to_string().contains("plain-file"),
        "{e}"
    );
}

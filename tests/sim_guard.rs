//! MuJoCo's errors end the call that raised them (the setjmp/longjmp shim in
//! `vendor/mjguard.c`): a typed error instead of MuJoCo continuing in undefined behaviour,
//! a state that stays refused until reset, and a process that goes on simulating correctly.
use std::sync::Arc;

use rmi::sim::{Data, Error, Model};

/// A pile of boxes falling onto a plane with a scratch stack far too small for its contacts:
/// once they pile up, `mj_stackAlloc` raises a stack overflow inside `mj_step`. `size` is
/// the `<size>` element's attributes: the stack's size in numbers (`nstack`) on MuJoCo
/// 2.2.2, the arena's in bytes (`memory`) on 4.1, which ignores `nstack`.
fn pile(size: &str, boxes: usize) -> String {
    let mut bodies = String::new();
    for i in 0..boxes {
        // Apart at the start (no contact while the model compiles), piled up after a fall.
        let (x, y, z) = (
            (i % 4) as f64 * 0.05,
            ((i / 4) % 4) as f64 * 0.05,
            0.1 + 0.05 * (i / 16) as f64,
        );
        bodies += &format!(
            r#"<body pos="{x} {y} {z}"><freejoint/><geom type="box" size="0.02 0.02 0.02" mass="0.1"/></body>"#
        );
    }
    format!(
        r#"<mujoco model="pile"><size {size}/><option timestep="0.002"/>
        <worldbody><geom type="plane" size="1 1 0.1"/>{bodies}</worldbody></mujoco>"#
    )
}

const PENDULUM: &str = r#"<mujoco model="pendulum"><worldbody><body pos="0 0 1">
  <joint type="hinge" axis="0 1 0"/><geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="1"/>
</body></worldbody></mujoco>"#;

/// `<size>` attributes for a roomy stack, one too small to compile the model, and one that
/// compiles but overflows once the boxes touch.
#[cfg(not(feature = "mujoco4"))]
const SIZES: [&str; 3] = [
    r#"nstack="1000000" nconmax="2000" njmax="8000""#,
    r#"nstack="3000" nconmax="2000" njmax="8000""#,
    r#"nstack="10000" nconmax="2000" njmax="8000""#,
];
#[cfg(feature = "mujoco4")]
const SIZES: [&str; 3] = [r#"memory="10M""#, r#"memory="10K""#, r#"memory="100K""#];

/// MuJoCo 2.2.2 says "Stack overflow", 4.1 "out of memory, stack overflow".
fn is_stack_overflow(text: &str) -> bool {
    text.to_lowercase().contains("stack overflow")
}

fn step_until_error(d: &mut Data, steps: usize) -> Option<Error> {
    for _ in 0..steps {
        match d.step() {
            Ok(()) => {}
            Err(e) => return Some(e),
        }
    }
    None
}

#[test]
fn a_mujoco_error_returns_a_typed_error_and_the_process_goes_on() {
    // The control: with a normal stack the same pile simulates without an error.
    let roomy = Arc::new(Model::from_xml_string(&pile(SIZES[0], 48)).unwrap());
    let mut d = Data::new(&roomy).unwrap();
    assert!(step_until_error(&mut d, 300).is_none());

    // A tiny stack: MuJoCo raises (mj_stackAlloc) and the call returns an error.
    // (The second size is too small even to compile the model: that is a load error, also
    // returned.)
    let e = Model::from_xml_string(&pile(SIZES[1], 48)).unwrap_err();
    assert!(is_stack_overflow(&e.to_string()), "{e}");
    let tight = Arc::new(Model::from_xml_string(&pile(SIZES[2], 48)).unwrap());
    let e = match Data::new(&tight) {
        Err(e) => e,
        Ok(mut d) => {
            let e = step_until_error(&mut d, 300).expect("the tiny stack overflows");
            // The state is refused until it is reset, and reset makes it usable again.
            let again = d.step().unwrap_err();
            assert!(
                matches!(again, Error::Poisoned { .. }) && again.to_string().contains("reset"),
                "{again}"
            );
            assert!(matches!(d.forward(), Err(Error::Poisoned { .. })));
            d.reset().unwrap();
            d.step().unwrap();
            e
        }
    };
    let text = e.to_string();
    assert!(
        matches!(
            e,
            Error::Mujoco {
                call: "mj_step",
                ..
            }
        ) && is_stack_overflow(&text),
        "{text}"
    );

    // The same process loads and steps another model correctly: a pendulum released at
    // rest from horizontal swings down (its hinge angle changes), as it does in a fresh process.
    let m = Arc::new(Model::from_xml_string(PENDULUM).unwrap());
    let mut p = Data::new(&m).unwrap();
    for _ in 0..200 {
        p.step().unwrap();
    }
    assert!(p.qpos()[0].abs() > 0.1, "{:?}", p.qpos());
    assert!(p.time() > 0.39);
}

#[test]
fn warnings_stay_unstable_errors() {
    // A diverging state (a huge velocity) is still MuJoCo's warning, reported as Unstable,
    // not an error of the guard.
    let m = Arc::new(Model::from_xml_string(PENDULUM).unwrap());
    let mut d = Data::new(&m).unwrap();
    d.qvel_mut()[0] = 1e300;
    let e = step_until_error(&mut d, 10).expect("diverges");
    assert!(matches!(e, Error::Unstable { .. }), "{e}");
    d.reset().unwrap();
    d.step().unwrap();
}

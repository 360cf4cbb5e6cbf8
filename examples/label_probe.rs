//! Prints the inferred labeling function's distance to every prototype (and kappa) after each of a sequence of pick-and-place actions: how an inferred RM sees states the demonstrations never showed.
//!
//! `cargo run --release --example label_probe -- TASK RM_DIR u_pick,v_pick,u_place,v_place ...`
use rmi::env::{Env, EnvConfig, PickPlace, PickPlaceEnv};
use rmi::infer::Inference;
use rmi::task::Task;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: label_probe TASK RM_DIR [u_pick,v_pick,u_place,v_place ...]");
        std::process::exit(2);
    }
    let task = Task::load(&args[0])?;
    let inf = Inference::load(std::path::Path::new(&args[1]))?;
    let mut labeler = inf.labeler()?;
    let mut env = PickPlaceEnv::new(
        task,
        EnvConfig {
            end_on_success: false,
            ..EnvConfig::default()
        },
    )?;
    let (obs, info) = env.reset(Some(0))?;
    let show = |what: &str, d: Vec<f64>, err: f64| {
        let ds: Vec<String> = d.iter().map(|x| format!("{x:.3}")).collect();
        println!(
            "{what}: distances [{}], kappa {:.3}, placement error {err:.3} m",
            ds.join(", "),
            inf.labeling.kappa
        );
    };
    show(
        "reset",
        labeler.distances(obs.front_rgb.view())?,
        info.placement_error,
    );
    for a in &args[2..] {
        let v: Vec<i64> = a.split(',').map(|x| x.parse().expect("pixel")).collect();
        let action = PickPlace {
            pick: [v[0], v[1]],
            place: [v[2], v[3]],
        };
        let s = env.step(&action)?;
        show(
            &format!("{a} ({:?})", s.info.outcome),
            labeler.distances(s.obs.front_rgb.view())?,
            s.info.placement_error,
        );
    }
    Ok(())
}

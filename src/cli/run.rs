//! `rmi run`: the main job. Today: the default task's scene from both cameras as PNG, and a
//! short physics rollout of the arm holding its rest pose, with a summary of what moved.
use std::path::PathBuf;
use std::time::Instant;

use crate::render::Renderer;
use crate::Result;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task to run.
    #[arg(long, default_value = super::task::DEFAULT_TASK)]
    task: String,
    /// Output folder.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Simulated seconds of the rollout.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
}

pub fn run(args: Args) -> Result<()> {
    let task = crate::task::Task::load(&args.task)?;
    let (model, mut data) = super::render::load_task(&args.task, 0, 0.0)?;
    let task = task.id;
    let mut renderer = Renderer::new(
        &model,
        crate::render::DEFAULT_SIZE,
        crate::render::DEFAULT_SIZE,
    )?;
    for cam in ["front", "top"] {
        let frame = renderer.render(&mut data, model.camera(cam)?)?;
        let path = args.out.join(format!("{task}_{cam}.png"));
        super::render::write_png(&frame, &path)?;
        println!("wrote {}", path.display());
    }
    let blocks: Vec<_> = (0..)
        .map_while(|i| model.body(&format!("block{i}")).ok())
        .collect();
    let start: Vec<_> = blocks.iter().map(|&b| data.body_pos(b)).collect();
    let home = model.keyframe("home")?;
    let steps = (args.seconds / model.timestep()).round() as usize;
    data.ctrl_mut().copy_from_slice(model.key_ctrl(home));
    let t = Instant::now();
    data.step_n(steps)?;
    let wall = t.elapsed().as_secs_f64();
    let drift = blocks
        .iter()
        .zip(&start)
        .map(|(&b, s)| (data.body_pos(b) - s).norm())
        .fold(0.0, f64::max);
    println!(
        "rollout: {steps} steps ({:.1} s simulated) in {:.3} s wall ({:.0} steps/s); largest block drift {:.2} mm",
        args.seconds,
        wall,
        steps as f64 / wall,
        drift * 1e3
    );
    Ok(())
}

//! `rmi run`: the main job. For a task (Pyramid-3 by default): render the scene from both
//! cameras, record the paper's demonstration set with the expert, infer the reward machine
//! from the front-camera frames alone, compare it with the ground truth, and train the DQRM
//! agent on the inferred machine for a few episodes.
use std::path::PathBuf;
use std::time::Instant;

use rmi::render::Renderer;
use rmi::task::Task;
use rmi::Result;

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi run --task pyramid3")]
pub struct Args {
    /// Task to run (built-in name or task file).
    #[arg(long, default_value = super::task::DEFAULT_TASK)]
    task: String,
    /// Output folder; the job writes OUT/<task>/{scene,demos,rm}.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Seed of the recording and of the training run (its episodes' start layouts,
    /// exploration and networks).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Radius of the start distribution of the training episodes (metres) [default: the
    /// task's, 3 cm unless its file says otherwise]; the demonstrations start from the
    /// task's exact layout.
    #[arg(long)]
    start_radius: Option<f64>,
    #[command(flatten)]
    renamed: super::task::RenamedJitter,
    /// Feature extractor for inference (thumbnail, efficientnet-lite0, resnet50).
    #[arg(long, default_value = "thumbnail")]
    embedder: String,
    /// Training episodes of the DQRM agent on the inferred RM (0: no training).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Update steps of each visited state's Q-functions after each episode.
    #[arg(long, default_value_t = 4)]
    updates: usize,
}

pub fn run(args: Args) -> Result<()> {
    let task = Task::load(&args.task)?;
    let root = args.out.join(&task.id);
    // A rerun resumes: the recording keeps its complete demonstrations (and refuses a folder
    // recorded with other settings), inference runs again (it replaces its folder whole),
    // training continues from its last checkpoint.
    let demos = root.join("demos");
    println!("{}: {}", task.spec.name, task.spec.description);

    args.renamed.refuse()?;
    let (model, mut data) = super::render::load_task(&args.task, 0, 0.0)?;
    let mut renderer = Renderer::new(&model, rmi::render::DEFAULT_SIZE, rmi::render::DEFAULT_SIZE)?;
    for cam in ["front", "top"] {
        let frame = renderer.render(&mut data, model.camera(cam)?)?;
        let path = root.join("scene").join(format!("{cam}.png"));
        super::render::write_png(&frame, &path)?;
        println!("wrote {}", path.display());
    }
    drop(renderer);

    let t = Instant::now();
    let set = rmi::demo::DemoSetConfig {
        seed: args.seed,
        ..rmi::demo::DemoSetConfig::default()
    };
    super::demos::record_with_progress(&task, &set, &demos)?;
    println!("recorded in {:.1} s", t.elapsed().as_secs_f64());

    let t = Instant::now();
    let rm = root.join("rm");
    let cfg = rmi::infer::InferConfig {
        embedder: args.embedder.clone(),
        params: rmi::infer::InferenceParams {
            gamma: Some(rmi::env::DEFAULT_GAMMA),
            ..rmi::infer::InferenceParams::default()
        },
        ..rmi::infer::InferConfig::default()
    };
    let (result, inference) = rmi::infer::infer_dataset_dir(&demos, &cfg)?;
    rmi::infer::write_inference_dir(&rm, &result, &inference, &cfg.params)?;
    print!("{}", result.report());
    println!("wrote {}", rm.display());
    println!("inferred in {:.1} s", t.elapsed().as_secs_f64());

    super::compare::print_against_demos(&result.rm, &demos, true)?;
    if args.episodes == 0 {
        return Ok(());
    }

    let t = Instant::now();
    let out = root.join("train");
    let cfg = rmi::agent::DqrmConfig {
        task: args.task.clone(),
        rm: rmi::agent::RmChoice::Inferred(rm),
        demos,
        episodes: args.episodes,
        seed: args.seed,
        updates_per_episode: args.updates,
        start_radius: args.start_radius,
        ..rmi::agent::DqrmConfig::default()
    };
    let resume = out.join("config.json").is_file();
    if resume {
        println!("resuming the training run in {}", out.display());
    }
    let mut agent = rmi::agent::Dqrm::new(cfg, &out, resume)?;
    let summary = agent.train(None, &mut |row, eval| {
        let e = eval.map_or(String::new(), |e| {
            format!(
                ", greedy evaluation: total reward {:.3}, placement error {:.3} m",
                e.total_reward, e.placement_error
            )
        });
        println!(
            "episode {}: epsilon {:.2}, total reward {:.3}, {:.1} s{e}",
            row.episode, row.epsilon, row.total_reward, row.episode_s
        );
    })?;
    println!(
        "trained {} episodes in {:.1} s: {} (curves: {})",
        summary.episodes,
        t.elapsed().as_secs_f64(),
        out.join("eval.csv").display(),
        out.join("curves.png").display()
    );
    Ok(())
}

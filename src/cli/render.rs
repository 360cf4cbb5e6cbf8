//! `rmi render`: one camera image of a task's initial scene, written as PNG.
use std::path::PathBuf;
use std::sync::Arc;

use clap::ValueEnum;

use rmi::render::Renderer;
use rmi::sim::{Data, Model};
use rmi::{Error, Result};

/// The workcell's cameras.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Camera {
    Front,
    Top,
}

impl Camera {
    /// The MJCF name of the camera.
    pub fn name(self) -> &'static str {
        match self {
            Camera::Front => "front",
            Camera::Top => "top",
        }
    }
}

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi render --task pyramid3 --camera front --out front.png")]
pub struct Args {
    /// Task whose scene to render (stack2, place2, pyramid3, stack3, place3).
    #[arg(long, default_value = super::task::DEFAULT_TASK)]
    task: String,
    /// Camera to render from.
    #[arg(long, value_enum, default_value_t = Camera::Front)]
    camera: Camera,
    /// Output PNG file.
    #[arg(long)]
    out: PathBuf,
    /// Seed of the start layout drawn from the start distribution.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Radius of the start distribution (metres): every block drawn uniformly in a disc of
    /// this radius around its task start (0: the task's layout).
    #[arg(long, default_value_t = 0.0)]
    start_radius: f64,
    #[command(flatten)]
    renamed: super::task::RenamedJitter,
    /// Image size in pixels (square).
    #[arg(long, default_value_t = rmi::render::DEFAULT_SIZE)]
    size: usize,
}

/// Loads a task's scene, resets it to the `home` keyframe and returns model and data.
pub(crate) fn load_task(task: &str, seed: u64, radius: f64) -> Result<(Arc<Model>, Data)> {
    let spec = super::task::scene_drawn(task, seed, radius)?;
    let xml = rmi::scene::workcell_xml(&spec)?;
    let model = Arc::new(Model::from_xml_string(&xml)?);
    let mut data = Data::new(&model)?;
    data.reset_keyframe(model.keyframe("home")?)?;
    Ok((model, data))
}

/// Writes a frame as PNG, through a temporary name so a failure leaves no partial file.
pub(crate) fn write_png(frame: &rmi::render::Frame, out: &std::path::Path) -> Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .map_err(|e| Error::io(format!("creating {}", dir.display()), e))?;
    }
    let tmp = out.with_extension("png.part");
    rmi::frame_io::write_png(&tmp, &frame.to_image()).map_err(|e| Error::Usage(e.to_string()))?;
    std::fs::rename(&tmp, out).map_err(|e| {
        Error::io(
            format!("renaming {} to {}", tmp.display(), out.display()),
            e,
        )
    })
}

pub fn run(args: Args) -> Result<()> {
    if args.size == 0 || args.size > 1024 {
        return Err(Error::Usage(format!(
            "--size {} is out of range: use 1..=1024",
            args.size
        )));
    }
    args.renamed.refuse()?;
    let (model, mut data) = load_task(&args.task, args.seed, args.start_radius)?;
    let mut renderer = Renderer::new(&model, args.size, args.size)?;
    let frame = renderer.render(&mut data, model.camera(args.camera.name())?)?;
    write_png(&frame, &args.out)?;
    println!(
        "wrote {} ({}x{}, {} camera, task {})",
        args.out.display(),
        args.size,
        args.size,
        args.camera.name(),
        args.task
    );
    Ok(())
}

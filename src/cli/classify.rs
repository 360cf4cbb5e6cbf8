//! `rmi classify IMAGE...`: top-5 ImageNet classes of each image with a backbone, to check a
//! backbone's architecture, weights and preprocessing by eye.

use std::path::PathBuf;

use rmi::nn::backbone::BackboneKind;
use rmi::nn::imagenet::{labels, load_image, Classifier};
use rmi::Result;

/// Arguments of `rmi classify`.
#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  rmi classify out/pyramid3/scene/front.png --top 3")]
pub struct Args {
    /// PNG images to classify.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Backbone: efficientnet-lite0 (ImageNet weights from scripts/setup.sh) or resnet50.
    #[arg(long, default_value = "efficientnet-lite0")]
    pub backbone: String,
    /// A PyTorch checkpoint (legacy or zip format) to use instead of the default weights.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Use a random initialisation of the backbone on purpose (a backbone without bundled
    /// weights, ResNet-50, otherwise needs --weights).
    #[arg(long, conflicts_with = "weights")]
    pub random_weights: bool,
    /// How many classes to print per image.
    #[arg(long, default_value_t = 5)]
    pub top: usize,
}

/// Prints the top classes of each image with their probabilities.
pub fn run(args: Args) -> Result<()> {
    let kind = BackboneKind::parse(&args.backbone)?;
    let mut c = if args.random_weights {
        eprintln!(
            "note: --random-weights: the classes below are from a randomly initialised {}",
            kind.name()
        );
        Classifier::random(kind)?
    } else {
        Classifier::new(kind, args.weights.as_deref())?
    };
    let names = labels();
    for path in &args.images {
        let img = load_image(path)?;
        let top = c.top_k(&[img.view()], args.top.max(1))?;
        println!("{}", path.display());
        for (i, p) in &top[0] {
            println!("  {p:>7.4}  {} (class {i})", names[*i]);
        }
    }
    Ok(())
}

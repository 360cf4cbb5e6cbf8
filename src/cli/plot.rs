//! `rmi plot`: learning curves of several runs in the paper's Fig. 4 layout (total reward on top, placement error below, mean ± std over each agent's runs).
use std::path::PathBuf;

use rmi::agent::log::{plot_curves, read_eval};
use rmi::{Error, Result};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Example:\n  rmi plot --out place2.png inferred=runs/i0,runs/i1 ground-truth=runs/g0,runs/g1"
)]
pub struct Args {
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Figure title.
    #[arg(long, default_value = "")]
    pub title: String,
    /// One series per argument: `LABEL=RUN_DIR,RUN_DIR,...` (each run folder holds an eval.csv).
    #[arg(required = true)]
    pub series: Vec<String>,
}

pub fn run(a: Args) -> Result<()> {
    let mut series = Vec::new();
    for s in &a.series {
        let (label, dirs) = s.split_once('=').ok_or_else(|| {
            Error::Usage(format!("series {s:?}: expected LABEL=RUN_DIR[,RUN_DIR...]"))
        })?;
        let runs = dirs
            .split(',')
            .filter(|d| !d.is_empty())
            .map(|d| read_eval(&PathBuf::from(d).join("eval.csv")))
            .collect::<Result<Vec<_>>>()?;
        if runs.is_empty() {
            return Err(Error::Usage(format!(
                "series {label:?} names no run folder"
            )));
        }
        series.push((label.to_string(), runs));
    }
    plot_curves(&a.out, &a.title, &series)?;
    println!("wrote {}", a.out.display());
    Ok(())
}

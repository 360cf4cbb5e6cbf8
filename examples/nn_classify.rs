//! Runs `rmi classify` until the lead wires it into the CLI:
//! `cargo run --example nn_classify -- photo.png [--backbone resnet50 --weights r50.pth]`.
use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: rmi::cli::classify::Args,
}

fn main() -> std::process::ExitCode {
    match rmi::cli::classify::run(Cli::parse().args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

//! Runs `rmi bench nn` (Q-network step/forward ratio, embedder frames/s) until the lead wires it
//! into the CLI: `cargo run --release --example nn_bench -- --size 256 --batch 16`.
use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: rmi::cli::bench_nn::Args,
}

fn main() -> std::process::ExitCode {
    match rmi::cli::bench_nn::run(Cli::parse().args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

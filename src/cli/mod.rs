//! The `rmi` command line: one file per subcommand, wired together here.

pub mod bench_nn;
pub mod classify;

/// Entry point of the `rmi` binary.
pub fn main() -> std::process::ExitCode {
    std::process::ExitCode::SUCCESS
}

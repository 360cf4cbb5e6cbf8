//! The `rmi` command line: one file per subcommand, wired together here.

pub mod compare;
pub mod infer;

/// Entry point of the `rmi` binary.
pub fn main() -> std::process::ExitCode {
    std::process::ExitCode::SUCCESS
}

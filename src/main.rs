//! The `rmi` command-line tool; all logic lives in the library's `cli` module.
fn main() -> std::process::ExitCode {
    rmi::cli::main()
}

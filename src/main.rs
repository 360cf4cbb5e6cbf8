//! The `rmi` command-line tool: one module per subcommand (`cli/`), a thin layer over the `rmi` library.
mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}

//! The `inclino` binary: a thin shell over the library.

fn main() -> std::process::ExitCode {
    inclino::cli::main()
}

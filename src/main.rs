//! The `inclino` binary: a thin shell over the library.

#![forbid(unsafe_code)]

fn main() -> std::process::ExitCode {
    inclino::cli::main()
}

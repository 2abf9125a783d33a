//! The `inclino` binary: the command line (`cli`), one module a command (`commands`) and
//! the benchmark and soak harness (`bench`), over the `inclino` library and the stage
//! crates of `plugins/`. Nothing here is a library API: another program uses the library,
//! the shared-memory services or the files (docs/interfaces.md).

#![forbid(unsafe_code)]

mod bench;
mod cli;
mod commands;

fn main() -> std::process::ExitCode {
    cli::main()
}

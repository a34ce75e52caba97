//! `homing`: the command-line tool, a thin layer over the library (see `cli`).

use std::process::ExitCode;

mod cli;

fn main() -> ExitCode {
    cli::main()
}

//! `ctc`: run scenarios through the two processes, and the paper's tables.
//! The subcommands are in the library's `cli` module, one file each.

use std::process::ExitCode;

fn main() -> ExitCode {
    ctc::cli::main()
}

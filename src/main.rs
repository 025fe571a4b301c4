//! The `bedpose` binary: parse the command line, dispatch to a verb, and map the error to an exit
//! code by its type: 2 when anything in the error's chain is bad input (a spec, a dataset, a
//! pickle, a result folder, an argument), 1 for any other failure, 0 on success.

mod bench;
mod cli;

use clap::Parser;

fn main() {
    let args = cli::Cli::parse();
    if let Err(e) = cli::dispatch(args) {
        eprintln!("error: {e:#}");
        std::process::exit(cli::exit_code(&e));
    }
}

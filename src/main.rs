//! Thin CLI: parse, dispatch, map errors to exit codes (0 ok, 1 a run failed, 2 bad input).
use clap::Parser;

fn main() {
    let cli = bedpose::cli::Cli::parse();
    if let Err(e) = bedpose::cli::dispatch(cli) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}

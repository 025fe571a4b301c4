//! `bedpose inspect`. STUB: to be written.

use super::CliError;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Arguments are not defined yet.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub rest: Vec<String>,
}

pub fn run(_args: Args) -> Result<(), CliError> {
    Err(CliError::Failed("`bedpose inspect` is not implemented yet".into()))
}

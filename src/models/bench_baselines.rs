//! STUB benchmark: to be written.
use crate::cli::CliError;

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Options are not defined yet.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    pub rest: Vec<String>,
}

pub fn run(_args: BenchArgs) -> Result<(), CliError> {
    Err(CliError::Failed("this benchmark is not implemented yet".into()))
}

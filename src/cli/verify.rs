//! `bedpose verify <folder>…`: check folders explicitly and print one line per problem on
//! stderr (exit 2 when there is any, 0 when every folder is clean).
//!
//! What a folder is decides what is checked ([`verify_folder`]): a dataset (it has
//! `manifest.toml`) gets everything [`Dataset::load`] checks, and more: the manifest, every
//! listed file's presence, size and sha256 (hashed whatever the verified cache says), every
//! array's shape, dtype and range, and participant files the manifest does not list. Any other
//! folder goes to [`verify_non_dataset`], the place where results folders are to be verified.

use super::CliError;
use bedpose::data::Dataset;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Folders to check: dataset folders (with manifest.toml).
    #[arg(required = true, value_name = "FOLDER")]
    pub folders: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut problems = 0usize;
    let mut bad_folders = 0usize;
    for folder in &args.folders {
        let lines = match verify_folder(folder) {
            Ok(lines) => lines,
            Err(e) => vec![format!("{e:#}")],
        };
        if lines.is_empty() {
            emit_out(&format!("ok {}\n", folder.display()));
        } else {
            bad_folders += 1;
            problems += lines.len();
            let mut text = String::new();
            for l in &lines {
                text.push_str(&one_line(l));
                text.push('\n');
            }
            emit_err(&text);
        }
    }
    if problems == 0 {
        return Ok(());
    }
    Err(CliError::arg(format!(
        "{problems} problem{} in {bad_folders} of {} folder{}",
        if problems == 1 { "" } else { "s" },
        args.folders.len(),
        if args.folders.len() == 1 { "" } else { "s" },
    ))
    .into())
}

/// Check one folder by what it is; the problems found, one message each (empty when clean).
/// An error is a folder that cannot be checked at all (bad input).
pub fn verify_folder(folder: &Path) -> anyhow::Result<Vec<String>> {
    if !folder.is_dir() && !Dataset::is_dataset_folder(folder) {
        return Err(CliError::arg(format!(
            "{}: not a folder{}",
            folder.display(),
            if folder.exists() {
                ""
            } else {
                " (it does not exist)"
            }
        ))
        .into());
    }
    if Dataset::is_dataset_folder(folder) {
        return Ok(Dataset::verify(folder)
            .iter()
            .map(|e| e.to_string())
            .collect());
    }
    verify_non_dataset(folder)
}

/// The extension point for folders that are not datasets (no `manifest.toml`): results folders
/// are to be verified here. Until then every such folder is refused as a bad argument, and
/// nothing claims to have verified it.
pub fn verify_non_dataset(folder: &Path) -> anyhow::Result<Vec<String>> {
    Err(CliError::arg(format!(
        "{}: not a dataset (no manifest.toml); `bedpose verify` checks dataset folders only",
        folder.display()
    ))
    .into())
}

/// A message on one line (a TOML error, for one, spans several).
fn one_line(s: &str) -> String {
    s.split('\n')
        .map(str::trim_end)
        .filter(|l| !l.trim().is_empty())
        .collect::<Vec<_>>()
        .join(" | ")
}

/// Write to stdout; a closed pipe is not an error.
fn emit_out(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|_| out.flush());
}

/// Write to stderr.
fn emit_err(text: &str) {
    use std::io::Write;
    let mut err = std::io::stderr().lock();
    let _ = err.write_all(text.as_bytes()).and_then(|_| err.flush());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_become_one_line() {
        assert_eq!(one_line("a\n  |\n2 | x\n\n"), "a |   | | 2 | x");
    }
}

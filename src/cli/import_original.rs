//! `bedpose import-original <folder> --out <dataset> [--force]`: read the paper's
//! recorded dataset in its original `subject_<S>/p_files/trainval_*.p` files and write the
//! project's dataset format. See `bedpose::data::import_original` for the mapping.

use bedpose::data::import_original;
use bedpose::data::Role;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The folder that holds the `subject_<S>/p_files/trainval_*.p` files.
    pub folder: PathBuf,
    /// The dataset folder to write (e.g. data/recorded).
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing dataset at --out (by renames: a kill leaves the old or the new one;
    /// refused when the source lies inside --out).
    #[arg(long)]
    pub force: bool,
}

/// Test hook: with `BEDPOSE_IMPORT_PAUSE_AT=<stage>` (one of `import_original::STAGES`), the
/// import prints `paused at <stage>` to stderr at that point and waits there until it is
/// killed, so that a test can kill it at a known point (tests/hostile_import.rs).
pub const PAUSE_ENV: &str = "BEDPOSE_IMPORT_PAUSE_AT";

/// The importers' stage callback: pauses (as [`PAUSE_ENV`] says) at the named stage, else
/// does nothing. Shared by `import-original` and `import-slp`.
pub fn stage_hook() -> impl FnMut(&str) {
    let pause_at = std::env::var(PAUSE_ENV).ok();
    move |s: &str| {
        if pause_at.as_deref() == Some(s) {
            eprintln!("paused at {s}");
            loop {
                std::thread::sleep(std::time::Duration::from_secs(3600));
            }
        }
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut log = |line: &str| eprintln!("{line}");
    let mut stage = stage_hook();
    let imp = import_original::import_with_stages(
        &args.folder,
        &args.out,
        args.force,
        &mut log,
        &mut stage,
    )?;
    for w in &imp.warnings {
        eprintln!("warning: {w}");
    }
    let frames: usize = imp.manifest.participants.iter().map(|p| p.frames).sum();
    println!(
        "imported {} participants, {} frames from {} files into {}",
        imp.manifest.participants.len(),
        frames,
        imp.files.iter().filter(|f| f.frames > 0).count(),
        args.out.display()
    );
    for p in &imp.manifest.participants {
        println!(
            "  participant {:>2}  {:<6}  {} frames",
            p.id,
            match p.role {
                Role::Design => "design",
                Role::Cv => "cv",
            },
            p.frames
        );
    }
    Ok(())
}

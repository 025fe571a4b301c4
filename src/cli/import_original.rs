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
    /// Overwrite an existing dataset at --out.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut log = |line: &str| eprintln!("{line}");
    let imp = import_original::import(&args.folder, &args.out, args.force, &mut log)?;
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

//! The one integration-test binary (`[[test]] name = "main"`, `autotests = false` in Cargo.toml):
//! every end-to-end test is a module here, so burn and polars are linked into one test
//! executable, not one per file. Shared helpers live in `util`.
//!
//! Run one group with a filter, e.g. `cargo test --test main runner::`.

mod util;

mod architecture;
mod convnet;
mod external;
mod features;
mod fuzz_corpus;
mod golden;
mod hostile_data;
mod hostile_folders;
mod hostile_import;
mod hostile_results;
mod hostile_slurm;
mod hostile_spec;
mod hostile_units;
mod html;
mod import_original;
mod import_slp;
mod profiles;
mod report;
mod results;
mod runner;
mod sim;
mod slurm;

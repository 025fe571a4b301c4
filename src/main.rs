//! The `bedpose` binary: parse the command line, dispatch to a verb, and map the error to an exit
//! code by its type: 2 when anything in the error's chain is bad input (a spec, a dataset, a
//! pickle, a result folder, an argument), 1 for any other failure, 0 on success.

mod bench;
mod cli;

use clap::Parser;

fn main() {
    keep_freed_memory();
    let args = cli::Cli::parse();
    if let Err(e) = cli::dispatch(args) {
        eprintln!("error: {e:#}");
        std::process::exit(cli::exit_code(&e));
    }
}

/// Keep freed memory in the process instead of handing it back to the kernel. A training step
/// allocates and frees the same large buffers every time (each group's im2col matrices, the
/// GEMM scratch, the activations). Under glibc's default policy the big ones are fresh `mmap`s or
/// trimmed heap until its sliding thresholds have caught up, and each time the kernel faults the
/// pages in and zeroes them: 12 % of `bench convnet`'s samples in `perf`, about 2 % of a
/// quick-profile unit's time. Fixed thresholds (which also turn the sliding off) make those
/// buffers come from memory the process already has. No value the program computes changes, only
/// where its buffers live; the process keeps its peak heap, which the next step needs anyway.
fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; it is called before any thread exists.
    unsafe {
        // The largest threshold glibc accepts on 64-bit (32 MiB); buffers above it stay mmaps.
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        // Never trim the heap's top or shrink a thread arena's heap.
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

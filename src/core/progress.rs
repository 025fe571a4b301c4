//! Progress of long work, drawn by the binary as a bar on a terminal or as log lines; the
//! library only reports phases and steps and asks whether the user wants to stop.

/// Progress of a long unit of work.
pub trait Progress: Sync {
    /// Start a phase ("fit", "epoch 3/10", "predict") of `len` steps.
    fn phase(&self, name: &str, len: u64);
    fn inc(&self, n: u64);
    /// Has the user asked to stop (SIGINT)? Long loops check this between steps and stop
    /// after saving a checkpoint.
    fn cancelled(&self) -> bool {
        false
    }
}

/// A `Progress` that shows nothing (tests, library use).
pub struct NoProgress;

impl Progress for NoProgress {
    fn phase(&self, _: &str, _: u64) {}
    fn inc(&self, _: u64) {}
}

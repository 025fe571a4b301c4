//! The one thread-pool policy: whoever schedules work (the runner for a unit, a benchmark for a
//! timing) runs it with [`install`] on a pool of the threads it grants; everything below runs on
//! the current pool (`rayon::current_num_threads()`) and never builds a pool of its own, so that
//! pools are never nested and a unit never uses more cores than it was given.

/// A thread pool could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start a pool of {threads} threads: {source}")]
pub struct PoolError {
    pub threads: usize,
    #[source]
    pub source: rayon::ThreadPoolBuildError,
}

/// The cores this process may use: `SLURM_CPUS_PER_TASK` inside a Slurm task (where the
/// machine's count is the node's, not the allocation's), else what the system reports (which
/// honours the process's CPU affinity and cgroup quota).
pub fn available_cores() -> usize {
    if let Some(n) = std::env::var("SLURM_CPUS_PER_TASK")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
        .filter(|&n| n > 0)
    {
        return n;
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// Run `f` on a fresh pool of `threads` threads (at least 1).
pub fn install<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> Result<T, PoolError> {
    let threads = threads.max(1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|source| PoolError { threads, source })?;
    Ok(pool.install(f))
}

#[cfg(test)]
mod tests {
    #[test]
    fn runs_on_the_requested_number_of_threads() {
        assert_eq!(super::install(3, rayon::current_num_threads).unwrap(), 3);
        assert_eq!(super::install(0, rayon::current_num_threads).unwrap(), 1);
    }
}

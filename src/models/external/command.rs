//! `kind = "command"`: a user's own program as a fold unit (docs/external.md). For each fold the
//! runner writes the fold's frames into `<unit work folder>/fold/`, runs the program there with
//! the paths in its environment (and in `{…}` placeholders of its arguments), and reads back the
//! predictions file it wrote. The program is started directly, never through a shell: its
//! arguments reach it exactly as the spec wrote them.

use super::fold_files::write_fold;
use super::table::Predictions;
use super::{check_pins, outside_output};
use crate::models::{FoldInput, FoldOutput, ModelContext, ModelError, ParamError, PoseModel};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Longest `timeout_s` accepted: a week.
pub const MAX_TIMEOUT_S: f64 = 7.0 * 24.0 * 3600.0;
/// Most arguments, and the longest argument, a command may have.
pub const MAX_ARGS: usize = 256;
pub const MAX_ARG_LEN: usize = 4096;
/// Lines of the program's standard error quoted when it fails.
const TAIL_LINES: usize = 20;

/// `[model] kind = "command"`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandParams {
    /// The program and its arguments, e.g. `["python3", "experiments/external/ridge_numpy.py"]`.
    /// `{fold_dir}`, `{train}`, `{test}`, `{predictions}`, `{threads}` and `{seed}` in an
    /// argument are replaced by their values.
    pub command: Vec<String>,
    /// Files whose content decides the result (the script, a requirements file), relative to the
    /// working directory: their sha256 enters the unit hash, so editing the script reruns it.
    #[serde(default)]
    pub files: Vec<PathBuf>,
    /// The sha256 of each of `files`, filled in when the spec is loaded (a value given pins it).
    #[serde(default)]
    pub sha256: Vec<String>,
    /// Seconds the program may run for one fold; past it, it is killed and the unit fails.
    #[serde(default = "default_timeout_s")]
    pub timeout_s: f64,
}

fn default_timeout_s() -> f64 {
    3600.0
}

impl CommandParams {
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.command.is_empty() || self.command[0].is_empty() {
            return Err(ParamError::new(
                "command",
                "give the program and its arguments, e.g. [\"python3\", \"my_model.py\"]",
            ));
        }
        if self.command.len() > MAX_ARGS {
            return Err(ParamError::new(
                "command",
                format!(
                    "{} arguments: at most {MAX_ARGS} (`MAX_ARGS`)",
                    self.command.len()
                ),
            ));
        }
        for (i, a) in self.command.iter().enumerate() {
            if a.len() > MAX_ARG_LEN || a.contains('\0') {
                return Err(ParamError::new(
                    format!("command[{i}]"),
                    format!("at most {MAX_ARG_LEN} bytes (`MAX_ARG_LEN`), no NUL"),
                ));
            }
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0 && self.timeout_s <= MAX_TIMEOUT_S)
        {
            return Err(ParamError::new(
                "timeout_s",
                format!(
                    "{} is not a number of seconds in (0, {MAX_TIMEOUT_S}]",
                    self.timeout_s
                ),
            ));
        }
        check_pins(&self.files, &self.sha256)
    }
}

pub struct CommandModel {
    pub params: CommandParams,
}

/// The paths and values a program gets, by placeholder and environment variable.
struct Contract {
    fold_dir: PathBuf,
    train: PathBuf,
    test: PathBuf,
    predictions: PathBuf,
    threads: String,
    seed: String,
}

impl Contract {
    fn new(dir: &Path, ctx: &ModelContext) -> Self {
        Self {
            fold_dir: dir.to_path_buf(),
            train: dir.join("train.npz"),
            test: dir.join("test.npz"),
            predictions: dir.join("predictions.csv"),
            threads: ctx.threads.max(1).to_string(),
            seed: ctx.seed.to_string(),
        }
    }
    fn values(&self) -> [(&'static str, &'static str, String); 6] {
        let s = |p: &Path| p.display().to_string();
        [
            ("{fold_dir}", "BEDPOSE_FOLD_DIR", s(&self.fold_dir)),
            ("{train}", "BEDPOSE_TRAIN", s(&self.train)),
            ("{test}", "BEDPOSE_TEST", s(&self.test)),
            ("{predictions}", "BEDPOSE_PREDICTIONS", s(&self.predictions)),
            ("{threads}", "BEDPOSE_THREADS", self.threads.clone()),
            ("{seed}", "BEDPOSE_SEED", self.seed.clone()),
        ]
    }
    fn command(&self, argv: &[String], work: &Path) -> Result<Command, ModelError> {
        let values = self.values();
        let arg = |a: &String| {
            values
                .iter()
                .fold(a.clone(), |acc, (ph, _, v)| acc.replace(ph, v))
        };
        let mut c = Command::new(arg(&argv[0]));
        c.args(argv[1..].iter().map(arg));
        for (_, var, v) in &values {
            c.env(var, v);
        }
        // The threads granted to the unit, for the numeric libraries a script is likely to use.
        for var in ["OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"] {
            c.env(var, &self.threads);
        }
        let log = |name: &str| -> Result<std::fs::File, ModelError> {
            let p = work.join(name);
            std::fs::File::create(&p).map_err(|e| ModelError::Io {
                path: p,
                msg: e.to_string(),
            })
        };
        c.stdin(Stdio::null())
            .stdout(log(STDOUT_LOG)?)
            .stderr(log(STDERR_LOG)?);
        own_process_group(&mut c);
        Ok(c)
    }
}

/// The program's output, kept in the unit's folder.
pub const STDOUT_LOG: &str = "command-stdout.log";
pub const STDERR_LOG: &str = "command-stderr.log";

/// Its own process group (so that a timeout kills what it started too), killed when the thread
/// that started it dies (a runner killed outright leaves no orphan running).
fn own_process_group(c: &mut Command) {
    use std::os::unix::process::CommandExt;
    c.process_group(0);
    #[cfg(target_os = "linux")]
    // SAFETY: prctl is async-signal-safe and touches only the child's own state.
    unsafe {
        c.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

fn kill_group(child: &mut Child) {
    // SAFETY: kill(2) on the child's process group, which `own_process_group` created.
    unsafe {
        libc::kill(-(child.id() as i32), libc::SIGKILL);
    }
    let _ = child.wait();
}

/// The last lines of a log, for a failure message.
fn tail(path: &Path) -> String {
    let text = std::fs::read(path).unwrap_or_default();
    let start = text.len().saturating_sub(8192);
    let text = String::from_utf8_lossy(&text[start..]);
    let lines: Vec<&str> = text.lines().collect();
    let from = lines.len().saturating_sub(TAIL_LINES);
    if lines.is_empty() {
        "(its standard error was empty)".into()
    } else {
        format!(
            "last lines of its standard error:\n{}",
            lines[from..].join("\n")
        )
    }
}

enum Ended {
    Exited(std::process::ExitStatus),
    TimedOut,
    Cancelled,
}

fn wait(child: &mut Child, timeout: Duration, ctx: &ModelContext) -> Result<Ended, ModelError> {
    let t0 = Instant::now();
    loop {
        match child.try_wait() {
            Ok(Some(status)) => return Ok(Ended::Exited(status)),
            Ok(None) => {}
            Err(e) => {
                kill_group(child);
                return Err(ModelError::Command(format!("waiting for the program: {e}")));
            }
        }
        if ctx.progress.cancelled() {
            kill_group(child);
            return Ok(Ended::Cancelled);
        }
        if t0.elapsed() >= timeout {
            kill_group(child);
            return Ok(Ended::TimedOut);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl PoseModel for CommandModel {
    fn run_fold(&self, fold: &FoldInput, ctx: &ModelContext) -> Result<FoldOutput, ModelError> {
        let dir = ctx.work_dir.join("fold");
        // A resumed unit starts its program again on fresh files.
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| ModelError::Io {
                path: dir.clone(),
                msg: e.to_string(),
            })?;
        }
        write_fold(&dir, fold.train, fold.test).map_err(|msg| ModelError::Io {
            path: dir.clone(),
            msg,
        })?;
        let contract = Contract::new(&dir, ctx);
        let argv = &self.params.command;
        let shown = argv.join(" ");
        ctx.progress.phase("command", 1);
        let t0 = Instant::now();
        let mut child = contract
            .command(argv, ctx.work_dir)?
            .spawn()
            .map_err(|e| ModelError::Command(format!("`{}` could not start: {e}", argv[0])))?;
        let ended = wait(
            &mut child,
            Duration::from_secs_f64(self.params.timeout_s),
            ctx,
        )?;
        let seconds = t0.elapsed().as_secs_f64();
        let stderr = ctx.work_dir.join(STDERR_LOG);
        match ended {
            Ended::Cancelled => return Err(ModelError::Interrupted),
            Ended::TimedOut => {
                return Err(ModelError::Command(format!(
                    "`{shown}` ran past timeout_s = {} s and was killed; {}",
                    self.params.timeout_s,
                    tail(&stderr)
                )))
            }
            Ended::Exited(s) if !s.success() => {
                return Err(ModelError::Command(format!(
                    "`{shown}` failed ({s}); {}",
                    tail(&stderr)
                )))
            }
            Ended::Exited(_) => {}
        }
        ctx.progress.inc(1);
        let csv = contract.predictions.clone();
        let parquet = dir.join("predictions.parquet");
        let file = match (csv.is_file(), parquet.is_file()) {
            (true, false) => csv,
            (false, true) => parquet,
            (true, true) => {
                return Err(ModelError::Command(format!(
                    "`{shown}` wrote both {} and {}: write one",
                    csv.display(),
                    parquet.display()
                )))
            }
            (false, false) => {
                return Err(ModelError::Command(format!(
                    "`{shown}` exited without writing its predictions ({} or predictions.parquet beside it); {}",
                    csv.display(),
                    tail(&stderr)
                )))
            }
        };
        let read = Predictions::read(std::slice::from_ref(&file))
            .and_then(|p| p.for_frames(fold.test, true));
        let (pred, std) = read.map_err(|e| {
            ModelError::Command(format!("`{shown}` wrote a bad predictions file: {e}"))
        })?;
        // Keep what it answered beside its logs; drop the fold's frames (they are the dataset's).
        let kept = ctx.work_dir.join(format!(
            "command-{}",
            file.file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("predictions.csv")
        ));
        std::fs::rename(&file, &kept).map_err(|e| ModelError::Io {
            path: kept.clone(),
            msg: e.to_string(),
        })?;
        std::fs::remove_dir_all(&dir).map_err(|e| ModelError::Io {
            path: dir.clone(),
            msg: e.to_string(),
        })?;
        Ok(outside_output(pred, std, seconds, None))
    }
}

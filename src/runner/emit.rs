//! Commands and submit scripts for the pending units: one self-contained shell line per unit
//! (`plan --emit shell`, for GNU parallel) or a Slurm submit script (`plan --emit slurm`). Every
//! value a line interpolates goes through [`shell_quote`] or, on an `#SBATCH` line,
//! [`sbatch_quote`]; a value no script line can carry (a line break, a carriage return, a NUL) is
//! refused with [`EmitError`], so that nothing a path or a flag says is ever run.

use super::plan::{data_root, PlannedUnit};
use std::path::{Path, PathBuf};
/// A value that `plan --emit shell|slurm` cannot write into a command or a submit script: which
/// value it is (e.g. `the spec path`, `--slurm-partition`), the value itself (escaped, so that it
/// prints on one line) and why.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{what} {value}: {reason}")]
pub struct EmitError {
    pub what: String,
    pub value: String,
    pub reason: String,
}

impl EmitError {
    fn new(what: &str, value: &str, reason: impl Into<String>) -> Self {
        Self {
            what: what.to_string(),
            value: format!("\"{}\"", value.escape_debug()),
            reason: reason.into(),
        }
    }
}

/// Refuse what no line of a script can carry: a line break would end the line (and could end a
/// here-document early, running the rest of the value as commands), a NUL ends a C string.
fn check_one_line(what: &str, s: &str) -> Result<(), EmitError> {
    let reason = if s.contains('\n') {
        "contains a line break (\\n); a script line cannot carry it, so the script would run \
         what follows it as a command"
    } else if s.contains('\r') {
        "contains a carriage return (\\r); a script line cannot carry it"
    } else if s.contains('\0') {
        "contains a NUL byte, which no command line can carry"
    } else {
        return Ok(());
    };
    Err(EmitError::new(what, s, reason))
}

/// `s` as one word of a POSIX shell (bash): bare when it has only characters that no shell
/// treats specially, else in single quotes (a `'` inside becomes `'\''`), so that nothing in it
/// is expanded or split. `what` names the value for the error, which refuses a line break, a
/// carriage return or a NUL ([`EmitError`]).
pub fn shell_quote(what: &str, s: &str) -> Result<String, EmitError> {
    check_one_line(what, s)?;
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:+,@".contains(c))
    {
        return Ok(s.to_string());
    }
    Ok(format!("'{}'", s.replace('\'', "'\\''")))
}

/// `s` as one argument of an `#SBATCH` line. sbatch splits such a line on whitespace outside
/// quotes, takes `\` as an escape and an unquoted `#` as the start of a comment, so a value
/// with anything but plain characters goes in double quotes with `\` and `"` escaped. Refused
/// besides what [`shell_quote`] refuses: the words `hetjob` and `packjob`, which sbatch blanks
/// out of any `#SBATCH` line whatever its quoting.
pub fn sbatch_quote(what: &str, s: &str) -> Result<String, EmitError> {
    check_one_line(what, s)?;
    let lower = s.to_ascii_lowercase();
    if let Some(w) = ["hetjob", "packjob"]
        .into_iter()
        .find(|w| lower.contains(w))
    {
        return Err(EmitError::new(
            what,
            s,
            format!("contains `{w}`, which sbatch removes from any #SBATCH line"),
        ));
    }
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./:+,@=%".contains(c))
    {
        return Ok(s.to_string());
    }
    Ok(format!(
        "\"{}\"",
        s.replace('\\', "\\\\").replace('"', "\\\"")
    ))
}

/// A path as text; one that is not UTF-8 is refused (written lossily it would name another file).
fn path_text<'a>(what: &str, p: &'a Path) -> Result<&'a str, EmitError> {
    p.to_str().ok_or_else(|| {
        EmitError::new(
            what,
            &p.to_string_lossy(),
            "is not valid UTF-8, and the script would name another file",
        )
    })
}

/// [`shell_quote`] of a path.
fn quote_path(what: &str, p: &Path) -> Result<String, EmitError> {
    shell_quote(what, path_text(what, p)?)
}

/// The `--output` file pattern of a job's log: `file` (which may use Slurm's `%j`, `%A`, `%a`)
/// in the folder `logs`, whose own `%` are doubled so that Slurm keeps them. A `\` in the folder
/// is refused: in an output file name it turns Slurm's patterns off and is dropped.
fn log_pattern(logs: &Path, file: &str) -> Result<String, EmitError> {
    const WHAT: &str = "the results folder";
    let dir = path_text(WHAT, logs)?;
    if dir.contains('\\') {
        return Err(EmitError::new(
            WHAT,
            dir,
            "contains `\\`, which Slurm drops from a log file's name (and which turns its %-patterns off)",
        ));
    }
    Ok(format!("{}/{file}", dir.replace('%', "%%")))
}

fn abs(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()
            .map(|d| d.join(p))
            .unwrap_or_else(|_| p.to_path_buf())
    }
}

/// How `plan --emit shell|slurm` calls the binary: the running executable, the working directory
/// and the results folder, all absolute, so that each line runs anywhere on this machine.
#[derive(Clone, Debug)]
pub struct EmitContext {
    pub exe: PathBuf,
    pub cwd: PathBuf,
    pub results_root: PathBuf,
    /// Where simulated studies live (`BEDPOSE_DATA_DIR` of the emitted commands).
    pub data_root: PathBuf,
}

impl EmitContext {
    pub fn current(results_root: &Path) -> Self {
        Self {
            exe: std::env::current_exe().unwrap_or_else(|_| PathBuf::from("bedpose")),
            cwd: std::env::current_dir().unwrap_or_else(|_| PathBuf::from(".")),
            results_root: abs(results_root),
            data_root: abs(&data_root()),
        }
    }
    /// Each value of the context, shell-quoted, in the order exe, cwd, data root, results root.
    fn quoted(&self) -> Result<[String; 4], EmitError> {
        Ok([
            quote_path("the bedpose executable", &self.exe)?,
            quote_path("the working directory", &self.cwd)?,
            quote_path("the data folder (BEDPOSE_DATA_DIR)", &self.data_root)?,
            quote_path("the results folder", &self.results_root)?,
        ])
    }
    fn command(&self, u: &PlannedUnit) -> Result<String, EmitError> {
        let [exe, cwd, data, results] = self.quoted()?;
        Ok(format!(
            "cd {cwd} && BEDPOSE_DATA_DIR={data} {exe} run --results {results} --unit {} {}",
            u.hash,
            quote_path("the spec path", &abs(&u.spec_path))?
        ))
    }
}

/// One self-contained `bedpose run --unit <hash> <spec>` line per pending unit (for GNU parallel).
/// Every path is quoted for the shell; one that no command line can carry is refused
/// ([`shell_quote`]).
pub fn emit_shell(units: &[PlannedUnit], ctx: &EmitContext) -> Result<String, EmitError> {
    units
        .iter()
        .filter(|u| !u.cached)
        .map(|u| ctx.command(u).map(|c| c + "\n"))
        .collect()
}

/// The resources of the emitted Slurm jobs (`plan --emit slurm`'s flags).
#[derive(Clone, Debug, PartialEq)]
pub struct SlurmOptions {
    /// `--partition`; `None`: the cluster's default partition.
    pub partition: Option<String>,
    /// CPUs of each job (`--cpus-per-task`); a unit runs on all of them (`SLURM_CPUS_PER_TASK`).
    pub cpus_per_task: usize,
    /// `--mem` (e.g. `8G`); `None`: the cluster's default.
    pub mem: Option<String>,
    /// `--time` of each job (e.g. `4:00:00`); `None`: the partition's limit.
    pub time: Option<String>,
    /// `--gpus` of each unit task (the prepare job gets none).
    pub gpus: Option<u32>,
    /// Further sbatch options, one argument each (e.g. `--account=lab`; an `#SBATCH` prefix is
    /// dropped), written to both jobs' `#SBATCH` lines.
    pub extra: Vec<String>,
}

impl Default for SlurmOptions {
    fn default() -> Self {
        Self {
            partition: None,
            cpus_per_task: 1,
            mem: None,
            time: None,
            gpus: None,
            extra: Vec::new(),
        }
    }
}

impl SlurmOptions {
    /// The `#SBATCH` lines of a job (`gpus` only for the unit array); `output` is the log's file
    /// pattern ([`log_pattern`]). Every value is quoted for sbatch ([`sbatch_quote`]); an empty
    /// one, or an extra option that is not an option, is refused.
    fn header(&self, name: &str, output: &str, gpus: bool) -> Result<String, EmitError> {
        let mut h = String::from("#!/bin/bash\n");
        let mut line = |l: String| h.push_str(&format!("#SBATCH {l}\n"));
        line(format!("--job-name={name}"));
        line(format!("--cpus-per-task={}", self.cpus_per_task.max(1)));
        line(format!(
            "--output={}",
            sbatch_quote("the results folder", output)?
        ));
        for (key, flag, v) in [
            ("partition", "--slurm-partition", &self.partition),
            ("mem", "--slurm-mem", &self.mem),
            ("time", "--slurm-time", &self.time),
        ] {
            if let Some(v) = v {
                if v.trim().is_empty() {
                    return Err(EmitError::new(flag, v, "is empty"));
                }
                line(format!("--{key}={}", sbatch_quote(flag, v)?));
            }
        }
        if let (true, Some(g)) = (gpus, self.gpus) {
            line(format!("--gpus={g}"));
        }
        for e in &self.extra {
            const FLAG: &str = "--slurm-option";
            check_one_line(FLAG, e)?;
            let opt = e.trim().trim_start_matches("#SBATCH").trim();
            if !opt.starts_with('-') {
                return Err(EmitError::new(
                    FLAG,
                    e,
                    "is not an sbatch option (one option each, starting with `-`, e.g. `--account=lab`)",
                ));
            }
            line(sbatch_quote(FLAG, opt)?);
        }
        Ok(h)
    }
}

/// A submit script for Slurm (run it with `bash` on a login node): a first job prepares the
/// pending units' datasets and pre-training stages (`run --prepare-only`), then a job array
/// with one task per pending unit starts once that job has succeeded
/// (`--dependency=afterok`). Logs go to `<results>/slurm-logs/`. A task that fails or is
/// cancelled leaves its unit pending: emitting the script again submits exactly the units
/// still missing. Each task runs its unit on the task's CPUs (`SLURM_CPUS_PER_TASK`).
///
/// Every value the script names (paths, resources, options) is quoted for the shell
/// ([`shell_quote`]) or for sbatch's `#SBATCH` lines ([`sbatch_quote`]), so that none is expanded
/// when the script is submitted or run; a value that cannot be quoted (a line break, a carriage
/// return, a NUL, …) is refused with an [`EmitError`] that names it.
pub fn emit_slurm(
    units: &[PlannedUnit],
    ctx: &EmitContext,
    opts: &SlurmOptions,
) -> Result<String, EmitError> {
    let pending: Vec<&PlannedUnit> = units.iter().filter(|u| !u.cached).collect();
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(
        "# Generated by `bedpose plan --emit slurm`. Submit with `bash <this file>` on the cluster:\n\
         # job 1 prepares the datasets and pre-training stages, then an array of one task per\n\
         # pending unit runs after it (--dependency=afterok). Re-emit after a failure to resubmit\n\
         # only the units that are still missing.\n",
    );
    if pending.is_empty() {
        s.push_str("echo 'bedpose: nothing to submit, every unit is cached'\nexit 0\n");
        return Ok(s);
    }
    let [exe, cwd, data, results] = ctx.quoted()?;
    let logs_dir = ctx.results_root.join("slurm-logs");
    let logs = quote_path("the results folder", &logs_dir)?;
    let mut specs: Vec<PathBuf> = pending.iter().map(|u| abs(&u.spec_path)).collect();
    specs.sort();
    specs.dedup();
    let specs: Vec<String> = specs
        .iter()
        .map(|p| quote_path("the spec path", p))
        .collect::<Result<_, _>>()?;
    let env = format!("cd {cwd}\nexport BEDPOSE_DATA_DIR={data}\n");
    s.push_str(&format!("set -euo pipefail\nmkdir -p {logs}\n"));

    s.push_str("prep=$(sbatch --parsable <<'BEDPOSE_PREPARE'\n");
    s.push_str(&opts.header(
        "bedpose-prepare",
        &log_pattern(&logs_dir, "prepare-%j.log")?,
        false,
    )?);
    s.push_str("set -euo pipefail\n");
    s.push_str(&env);
    s.push_str(&format!(
        "exec {exe} run --prepare-only --results {results}"
    ));
    for sp in &specs {
        s.push_str(&format!(" {sp}"));
    }
    s.push_str("\nBEDPOSE_PREPARE\n)\n");

    s.push_str(
        "units=$(sbatch --parsable --dependency=afterok:\"${prep%%;*}\" <<'BEDPOSE_UNITS'\n",
    );
    s.push_str(&opts.header("bedpose-units", &log_pattern(&logs_dir, "%A_%a.log")?, true)?);
    s.push_str(&format!("#SBATCH --array=0-{}\n", pending.len() - 1));
    s.push_str("set -euo pipefail\n");
    s.push_str(&env);
    s.push_str("UNITS=(\n");
    for u in &pending {
        s.push_str(&format!("  {}\n", u.hash));
    }
    s.push_str(")\nSPECS=(\n");
    for u in &pending {
        s.push_str(&format!(
            "  {}\n",
            quote_path("the spec path", &abs(&u.spec_path))?
        ));
    }
    s.push_str(")\n");
    s.push_str(&format!(
        "exec {exe} run --jobs 1 --results {results} --unit \"${{UNITS[$SLURM_ARRAY_TASK_ID]}}\" \"${{SPECS[$SLURM_ARRAY_TASK_ID]}}\"\n",
    ));
    s.push_str("BEDPOSE_UNITS\n)\n");
    // The log folder as its own quoted word: printf prints it as it is, expanding nothing.
    s.push_str(&format!(
        "printf '%s\\n' \"bedpose: submitted prepare job ${{prep%%;*}} and unit array ${{units%%;*}} ({} tasks); logs in \"{logs}\n",
        pending.len(),
    ));
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::plan::plan_specs;

    fn spec_file(dir: &Path, name: &str, extra: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, format!("seed = 3\n[data]\nsimulate = {{ preset = \"tiny\" }}\n[model]\nkind = \"mean_pose\"\n{extra}")).unwrap();
        p
    }

    /// Strings that mean something to bash or to sbatch.
    const NASTY: &[&str] = &[
        "plain",
        "",
        " ",
        "it's",
        "\"double\"",
        "'",
        "''",
        "$(touch PWNED)",
        "`touch PWNED`",
        "${HOME}",
        "$HOME",
        "a b\tc",
        "#not a comment",
        "x #y",
        "back\\slash\\",
        "\\\"",
        "semi;colon && and | pipe > out < in",
        "~user",
        "*?[glob]",
        "=lead",
        "-n",
        "%j %% 100%",
        "ünïcödé ✓ 日本",
        "!history",
        "a'b\"c$d`e\\f#g h",
    ];

    /// What bash makes of `word` as the one argument of `printf %s`.
    fn through_bash(word: &str) -> String {
        let out = std::process::Command::new("bash")
            .arg("-c")
            .arg(format!("printf %s {word}"))
            .output()
            .expect("bash");
        assert!(out.status.success(), "bash on {word}: {out:?}");
        String::from_utf8(out.stdout).unwrap()
    }

    /// sbatch's reading of the arguments of an `#SBATCH` line: words split on whitespace outside
    /// quotes (`"` or `'`), `\` escapes the next character, an unquoted `#` ends the line.
    fn sbatch_words(line: &str) -> Result<Vec<String>, String> {
        let b: Vec<char> = line.chars().collect();
        let (mut i, mut out) = (0, Vec::new());
        loop {
            while i < b.len() && b[i].is_whitespace() {
                i += 1;
            }
            if i == b.len() {
                return Ok(out);
            }
            let (mut arg, mut quote, mut escape) = (String::new(), None, false);
            while i < b.len() && (quote.is_some() || !b[i].is_whitespace()) {
                let c = b[i];
                i += 1;
                if escape {
                    escape = false;
                } else if c == '\\' {
                    escape = true;
                    continue;
                } else if let Some(q) = quote {
                    if c == q {
                        quote = None;
                        continue;
                    }
                } else if c == '"' || c == '\'' {
                    quote = Some(c);
                    continue;
                } else if c == '#' {
                    i = b.len();
                    break;
                }
                arg.push(c);
            }
            if quote.is_some() {
                return Err(format!("unmatched quote in {line}"));
            }
            // An empty argument ends the line for sbatch.
            if arg.is_empty() {
                return Ok(out);
            }
            out.push(arg);
        }
    }

    #[test]
    fn shell_quote_round_trips_through_bash() {
        for s in NASTY {
            let q = shell_quote("v", s).unwrap();
            assert_eq!(through_bash(&q), *s, "{q}");
        }
        // Several words stay several words, each intact.
        let q: Vec<String> = NASTY.iter().map(|s| shell_quote("v", s).unwrap()).collect();
        let out = std::process::Command::new("bash")
            .arg("-c")
            .arg(format!("printf '%s\\0' {}", q.join(" ")))
            .output()
            .unwrap();
        let got: Vec<&str> = std::str::from_utf8(&out.stdout)
            .unwrap()
            .split_terminator('\0')
            .collect();
        assert_eq!(got, NASTY);
        assert_eq!(shell_quote("v", "/a/b-c_d.e").unwrap(), "/a/b-c_d.e");
        assert_eq!(
            shell_quote("v", "a=b").unwrap(),
            "'a=b'",
            "never an assignment"
        );
    }

    #[test]
    fn sbatch_quote_round_trips_through_sbatch_rules() {
        for s in NASTY.iter().filter(|s| !s.is_empty()) {
            let q = sbatch_quote("v", s).unwrap();
            let line = format!(" --comment={q}  # a comment");
            assert_eq!(
                sbatch_words(&line).unwrap(),
                vec![format!("--comment={s}")],
                "{line}"
            );
        }
        assert_eq!(sbatch_quote("v", "short").unwrap(), "short");
        assert_eq!(sbatch_quote("v", "a b").unwrap(), "\"a b\"");
        assert_eq!(sbatch_quote("v", "a\\\"b").unwrap(), "\"a\\\\\\\"b\"");
    }

    #[test]
    fn values_no_script_line_can_carry_are_refused() {
        for (s, why) in [
            ("a\nBEDPOSE_UNITS\nb", "line break"),
            ("a\rb", "carriage return"),
            ("a\0b", "NUL"),
        ] {
            for e in [
                shell_quote("the spec path", s).unwrap_err(),
                sbatch_quote("--slurm-partition", s).unwrap_err(),
            ] {
                let m = e.to_string();
                assert!(m.contains(why) && !m.contains('\n'), "{m}");
                assert!(
                    m.starts_with("the spec path ") || m.starts_with("--slurm-partition "),
                    "{m}"
                );
            }
        }
        let e = sbatch_quote("the results folder", "/r/HetJob/x").unwrap_err();
        assert!(e.to_string().contains("hetjob"), "{e}");
        assert!(log_pattern(Path::new("/r\\x/slurm-logs"), "%j.log").is_err());
        assert_eq!(
            log_pattern(Path::new("/r/100%/slurm-logs"), "%j.log").unwrap(),
            "/r/100%%/slurm-logs/%j.log"
        );
    }

    #[test]
    fn every_value_of_a_slurm_script_is_quoted_or_refused() {
        let d = tempfile::tempdir().unwrap();
        let a = spec_file(d.path(), "a.toml", "");
        let units = plan_specs(&[a], &d.path().join("results")).unwrap();
        let ctx = EmitContext {
            exe: "/x it's/bedpose".into(),
            cwd: "/w $HOME".into(),
            results_root: "/r $(touch P) `touch Q` #x".into(),
            data_root: "/d\"q".into(),
        };
        let opts = SlurmOptions {
            partition: Some("gpu #1".into()),
            mem: Some("8G".into()),
            time: Some("1:00:00".into()),
            extra: vec!["--comment=it's a \"test\" # here".into()],
            ..SlurmOptions::default()
        };
        let sl = emit_slurm(&units, &ctx, &opts).unwrap();
        let sbatch: Vec<Vec<String>> = sl
            .lines()
            .filter_map(|l| l.strip_prefix("#SBATCH"))
            .map(|l| sbatch_words(l).unwrap())
            .collect();
        for want in [
            "--output=/r $(touch P) `touch Q` #x/slurm-logs/prepare-%j.log",
            "--output=/r $(touch P) `touch Q` #x/slurm-logs/%A_%a.log",
            "--partition=gpu #1",
            "--comment=it's a \"test\" # here",
        ] {
            assert!(
                sbatch.iter().any(|w| w == &[want.to_string()]),
                "`{want}` in {sbatch:?}"
            );
        }
        // Outside the here-documents nothing is bare: the last line prints the log folder as is.
        let last = sl.lines().last().unwrap();
        assert!(
            last.ends_with("logs in \"'/r $(touch P) `touch Q` #x/slurm-logs'"),
            "{last}"
        );
        for bad in [
            SlurmOptions {
                partition: Some("a\nBEDPOSE_UNITS".into()),
                ..SlurmOptions::default()
            },
            SlurmOptions {
                mem: Some(" ".into()),
                ..SlurmOptions::default()
            },
            SlurmOptions {
                extra: vec!["account=lab".into()],
                ..SlurmOptions::default()
            },
            SlurmOptions {
                extra: vec!["--account=lab\n".into()],
                ..SlurmOptions::default()
            },
        ] {
            assert!(emit_slurm(&units, &ctx, &bad).is_err(), "{bad:?}");
        }
        let newline = EmitContext {
            results_root: "/r\nBEDPOSE_PREPARE".into(),
            ..ctx.clone()
        };
        let e = emit_slurm(&units, &newline, &SlurmOptions::default()).unwrap_err();
        assert_eq!(e.what, "the results folder");
        assert!(emit_shell(&units, &newline).is_err());
    }
}

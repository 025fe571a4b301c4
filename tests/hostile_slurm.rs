//! `plan --emit slurm` with hostile paths and values, end to end without a cluster: the submit
//! script is run with bash against stub `sbatch` and `srun` commands that record their arguments
//! and the job scripts they are given, and the recorded job scripts are then run as Slurm would
//! run them. Nothing in a path runs on submission, every `#SBATCH` line reads (by sbatch's rules)
//! as the real path or value, the jobs compute the units into the real results folder, and the
//! last line prints the real log folder; what no script line can carry is refused with exit 2.

use crate::util::{exe, find, shared_data_dir, stderr, stdout, write_spec};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const MEAN: &str =
    "seed = 7\n[data]\nsimulate = { preset = \"tiny\" }\n[model]\nkind = \"mean_pose\"\n";

/// `program` in `cwd` with the shared data folder and no test hook.
fn command_in(program: &Path, cwd: &Path) -> Command {
    let mut c = Command::new(program);
    c.current_dir(cwd)
        .env("BEDPOSE_DATA_DIR", shared_data_dir())
        .env_remove("BEDPOSE_TEST_KILL_AT")
        .env_remove("BEDPOSE_TEST_PAUSE_AT")
        .env_remove("BEDPOSE_TEST_PAUSE_FILE")
        .env_remove("BEDPOSE_LOCK_TIMEOUT")
        .env_remove("SLURM_ARRAY_TASK_ID");
    c
}

/// `<exe> plan --emit <emit> <args…>` in `cwd`.
fn plan(exe: &Path, cwd: &Path, emit: &str, args: &[&str]) -> Output {
    command_in(exe, cwd)
        .args(["plan", "--emit", emit])
        .args(args)
        .output()
        .unwrap()
}

/// A fresh folder, canonical so that it is the path `bedpose` sees as its working directory.
fn root() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let p = t.path().canonicalize().unwrap();
    (t, p)
}

/// Stub `sbatch` and `srun` in `<dir>/stub-bin`: call n records its arguments (NUL-separated) in
/// `<dir>/stub-calls/<name>-<n>.args` and its standard input in `….stdin`; sbatch prints the job
/// id `100<n>` as `--parsable` does (`<id>;<cluster>`).
fn stubs(dir: &Path) -> (PathBuf, PathBuf) {
    let (bin, calls) = (dir.join("stub-bin"), dir.join("stub-calls"));
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::create_dir_all(&calls).unwrap();
    for (name, reply) in [("sbatch", "echo \"100$n;stub\""), ("srun", "")] {
        let p = bin.join(name);
        std::fs::write(
            &p,
            format!(
                "#!/bin/bash\nset -eu\nn=$(cat \"$STUB_CALLS/{name}.count\" 2>/dev/null || echo 0)\n\
                 n=$((n + 1))\necho \"$n\" > \"$STUB_CALLS/{name}.count\"\n\
                 printf '%s\\0' \"$@\" > \"$STUB_CALLS/{name}-$n.args\"\n\
                 cat > \"$STUB_CALLS/{name}-$n.stdin\"\n{reply}\n"
            ),
        )
        .unwrap();
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    (bin, calls)
}

/// One recorded sbatch call: its arguments and the job script it read.
struct Job {
    args: Vec<String>,
    script: String,
}

/// `bash <script>` in `dir` with the stubs first on PATH; returns its standard output and the
/// sbatch calls in order.
fn submit(dir: &Path, script: &str) -> (String, Vec<Job>) {
    let (bin, calls) = stubs(dir);
    let path = dir.join("submit.sh");
    std::fs::write(&path, script).unwrap();
    let out = command_in(Path::new("bash"), dir)
        .arg(&path)
        .env(
            "PATH",
            format!("{}:{}", bin.display(), std::env::var("PATH").unwrap()),
        )
        .env("STUB_CALLS", &calls)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "the submit script failed:\n{}\n{}\n{script}",
        stdout(&out),
        stderr(&out)
    );
    let mut jobs = Vec::new();
    for n in 1.. {
        let args = calls.join(format!("sbatch-{n}.args"));
        if !args.exists() {
            break;
        }
        let args = std::fs::read_to_string(&args).unwrap();
        jobs.push(Job {
            args: args.split_terminator('\0').map(str::to_string).collect(),
            script: std::fs::read_to_string(calls.join(format!("sbatch-{n}.stdin"))).unwrap(),
        });
    }
    (stdout(&out), jobs)
}

/// The arguments that sbatch reads from a job script's `#SBATCH` lines, by its rules: the lines
/// before the first command; words split on whitespace outside quotes (`"` or `'`), `\` escapes
/// the next character, an unquoted `#` ends the line, an empty argument ends it too, an unmatched
/// quote is an error.
fn sbatch_options(script: &str) -> Vec<String> {
    let mut out = Vec::new();
    for line in script.lines() {
        let Some(rest) = line.strip_prefix("#SBATCH") else {
            if line.trim().is_empty() || line.trim_start().starts_with('#') {
                continue;
            }
            break;
        };
        let b: Vec<char> = rest.chars().collect();
        let mut i = 0;
        'line: loop {
            while i < b.len() && b[i].is_whitespace() {
                i += 1;
            }
            if i == b.len() {
                break;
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
            assert!(quote.is_none(), "sbatch: unmatched quote in `{line}`");
            if arg.is_empty() {
                break 'line;
            }
            out.push(arg);
        }
    }
    out
}

/// Run a recorded job script as Slurm would (with `SLURM_ARRAY_TASK_ID` for an array task), from
/// an unrelated folder.
fn run_job(dir: &Path, script: &str, task: Option<usize>) {
    let path = dir.join("job.sh");
    std::fs::write(&path, script).unwrap();
    let mut c = command_in(Path::new("bash"), dir);
    c.arg(&path).env_remove("BEDPOSE_DATA_DIR");
    if let Some(t) = task {
        c.env("SLURM_ARRAY_TASK_ID", t.to_string());
    }
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "job (task {task:?}) failed:\n{}\n{}\n{script}",
        stdout(&out),
        stderr(&out)
    );
}

/// No file named `PWNED` or `PWNED2` anywhere under `root`.
fn assert_nothing_ran(root: &Path) {
    let pwned = find(root, |p| {
        p.file_name().is_some_and(|n| n == "PWNED" || n == "PWNED2")
    });
    assert!(pwned.is_empty(), "a path ran as a command: {pwned:?}");
}

/// Emit the Slurm script with `exe` in `cwd` for `args` (the spec and flags), submit it to the
/// stubs, check what sbatch would read and what the script prints, then run the recorded jobs
/// and check that every unit is cached in `results` (the real, absolute results folder).
/// Returns the sbatch options of the prepare job and the unit array.
fn submit_and_run(
    exe: &Path,
    root: &Path,
    cwd: &Path,
    spec: &str,
    results: &Path,
    args: &[&str],
) -> [Vec<String>; 2] {
    let results_arg = results.to_str().unwrap();
    let mut all = vec![spec, "--results", results_arg];
    all.extend_from_slice(args);
    let out = plan(exe, cwd, "slurm", &all);
    assert!(out.status.success(), "{}", stderr(&out));
    let script = stdout(&out);
    let submit_dir = root.join("login node");
    std::fs::create_dir_all(&submit_dir).unwrap();
    let (printed, jobs) = submit(&submit_dir, &script);
    assert_nothing_ran(root);

    let logs = results.join("slurm-logs");
    assert!(logs.is_dir(), "the script made no {}", logs.display());
    assert_eq!(
        printed.lines().last(),
        Some(
            format!(
                "bedpose: submitted prepare job 1001 and unit array 1002 (3 tasks); logs in {}",
                logs.display()
            )
            .as_str()
        ),
        "{printed}"
    );
    assert_eq!(jobs.len(), 2, "two sbatch calls");
    assert_eq!(jobs[0].args, ["--parsable"]);
    assert_eq!(jobs[1].args, ["--parsable", "--dependency=afterok:1001"]);
    let pattern = logs.to_str().unwrap().replace('%', "%%");
    let options = [
        sbatch_options(&jobs[0].script),
        sbatch_options(&jobs[1].script),
    ];
    for (o, file) in options.iter().zip(["prepare-%j.log", "%A_%a.log"]) {
        let want = format!("--output={pattern}/{file}");
        assert!(o.contains(&want), "`{want}` in {o:?}");
    }
    assert!(options[1].contains(&"--array=0-2".to_string()));

    // The jobs, run as Slurm runs them, compute every unit into the real results folder.
    let job_dir = root.join("node");
    std::fs::create_dir_all(&job_dir).unwrap();
    run_job(&job_dir, &jobs[0].script, None);
    for t in 0..3 {
        run_job(&job_dir, &jobs[1].script, Some(t));
    }
    assert_nothing_ran(root);
    let out = plan(exe, cwd, "json", &[spec, "--results", results_arg]);
    assert!(out.status.success(), "{}", stderr(&out));
    let cached: Vec<bool> = stdout(&out)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["cached"] == true)
        .collect();
    assert_eq!(cached, [true, true, true], "{}", stdout(&out));
    options
}

#[test]
fn a_results_folder_with_commands_in_its_name_runs_none_of_them() {
    let (_t, root) = root();
    write_spec(&root, "mean.toml", MEAN);
    let results = root.join("res $(touch PWNED) `touch PWNED2` #x");
    submit_and_run(&exe(), &root, &root, "mean.toml", &results, &[]);
    // The shell lines too (into another such folder: the first one is complete now).
    let results = root.join("shell $(touch PWNED) `touch PWNED2` #x");
    let results = results.to_str().unwrap();
    let out = plan(&exe(), &root, "shell", &["mean.toml", "--results", results]);
    assert!(out.status.success(), "{}", stderr(&out));
    let line = stdout(&out).lines().next().unwrap().to_string();
    let run = command_in(Path::new("bash"), &root)
        .args(["-c", &line])
        .output()
        .unwrap();
    assert!(run.status.success(), "{line}: {}", stderr(&run));
    let out = plan(&exe(), &root, "json", &["mean.toml", "--results", results]);
    assert_eq!(
        stdout(&out).matches("\"cached\":true").count(),
        1,
        "the line ran its unit into the real folder: {}",
        stdout(&out)
    );
    assert_nothing_ran(&root);
}

#[test]
fn a_spec_folder_with_a_space_and_a_quote_is_the_spec_the_jobs_run() {
    let (_t, root) = root();
    let dir = root.join("my specs/it's here");
    std::fs::create_dir_all(&dir).unwrap();
    write_spec(&dir, "mean.toml", MEAN);
    submit_and_run(
        &exe(),
        &root,
        &root,
        "my specs/it's here/mean.toml",
        &root.join("results"),
        &[],
    );
}

#[test]
fn a_working_directory_with_dollars_and_backticks_is_where_the_jobs_run() {
    let (_t, root) = root();
    let cwd = root.join("work $HOME `touch PWNED` $(touch PWNED2)");
    std::fs::create_dir_all(&cwd).unwrap();
    write_spec(&cwd, "mean.toml", MEAN);
    let results = cwd.join("results");
    submit_and_run(&exe(), &root, &cwd, "mean.toml", &results, &[]);
}

#[test]
fn an_executable_whose_path_has_quotes_is_the_one_the_jobs_exec() {
    let (_t, root) = root();
    let bin = root.join("bin it's \"q\" $(touch PWNED)");
    std::fs::create_dir_all(&bin).unwrap();
    let copy = bin.join("bedpose");
    if std::fs::hard_link(exe(), &copy).is_err() {
        std::fs::copy(exe(), &copy).unwrap();
    }
    write_spec(&root, "mean.toml", MEAN);
    submit_and_run(&copy, &root, &root, "mean.toml", &root.join("results"), &[]);
}

#[test]
fn partitions_and_options_reach_sbatch_as_one_argument_each() {
    let (_t, root) = root();
    write_spec(&root, "mean.toml", MEAN);
    // A `%` in the results folder is doubled for Slurm's log patterns.
    let results = root.join("res 100%j");
    let comment = "--comment=it's a \"test\" # not a comment \\ $(touch PWNED)";
    let options = submit_and_run(
        &exe(),
        &root,
        &root,
        "mean.toml",
        &results,
        &[
            "--slurm-partition",
            "gpu #1 $(touch PWNED)",
            "--slurm-mem",
            "8 G",
            "--slurm-time",
            "`touch PWNED2`",
            "--slurm-option",
            comment,
            "--slurm-option",
            "#SBATCH --account=lab",
        ],
    );
    for o in &options {
        for want in [
            "--partition=gpu #1 $(touch PWNED)",
            "--mem=8 G",
            "--time=`touch PWNED2`",
            comment,
            "--account=lab",
        ] {
            assert!(o.contains(&want.to_string()), "`{want}` in {o:?}");
        }
    }
    assert!(
        options[0]
            .iter()
            .any(|o| o.ends_with("/res 100%%j/slurm-logs/prepare-%j.log")),
        "{options:?}"
    );
}

/// `plan --emit <emit>` must fail with exit 2, print no script, and name `what` and `why`.
fn assert_refused(root: &Path, emit: &str, args: &[&str], what: &str, why: &str) {
    let out = plan(&exe(), root, emit, args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    assert!(
        err.contains(what) && err.contains(why),
        "{args:?}: `{what}` and `{why}` in {err}"
    );
    assert!(stdout(&out).is_empty(), "no script: {}", stdout(&out));
    assert_nothing_ran(root);
}

#[test]
fn values_that_would_end_a_here_document_or_a_line_are_refused() {
    let (_t, root) = root();
    let dir = root.join("specs\nBEDPOSE_UNITS\ntouch PWNED\n");
    std::fs::create_dir_all(&dir).unwrap();
    let spec = write_spec(&dir, "mean.toml", MEAN);
    let spec = spec.to_str().unwrap();
    for emit in ["slurm", "shell"] {
        assert_refused(&root, emit, &[spec], "the spec path", "line break");
    }
    write_spec(&root, "mean.toml", MEAN);
    for results in ["res\nBEDPOSE_PREPARE\ntouch PWNED", "res\rx"] {
        assert_refused(
            &root,
            "slurm",
            &["mean.toml", "--results", results],
            "the results folder",
            if results.contains('\r') {
                "carriage return"
            } else {
                "line break"
            },
        );
    }
    for (flag, value, why) in [
        (
            "--slurm-option",
            "--account=lab\nBEDPOSE_UNITS\ntouch PWNED",
            "line break",
        ),
        ("--slurm-partition", "short\rtouch PWNED", "carriage return"),
        ("--slurm-time", " ", "empty"),
        ("--slurm-option", "account=lab", "not an sbatch option"),
    ] {
        assert_refused(&root, "slurm", &["mean.toml", flag, value], flag, why);
    }
    // What sbatch or Slurm's log names would change: `hetjob` is blanked out of any #SBATCH
    // line, a `\` turns off the log patterns and is dropped.
    for (results, why) in [("HetJob-results", "hetjob"), ("res\\x", "`\\`")] {
        assert_refused(
            &root,
            "slurm",
            &["mean.toml", "--results", results],
            "the results folder",
            why,
        );
    }
}

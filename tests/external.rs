//! Outside methods on the tiny study: a numpy model run through `kind = "command"` (the worked
//! example in experiments/external/), the same predictions scored with `bedpose evaluate`, known
//! offsets, every bad predictions file (exit 2, the row named), a killed command resumed, a
//! hanging one timed out, a failing one quoted, and shell metacharacters left inert.

use crate::util::{bedpose_in, find};
use bedpose::core::reference;
use bedpose::data::{Dataset, MARKER_NAMES};
use bedpose::results::PredictionTable;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn script() -> PathBuf {
    repo().join("experiments/external/ridge_numpy.py")
}

/// A spec on the tiny study with the given `[model]` body.
fn spec(dir: &Path, name: &str, model: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "name = \"{name}\"\nprofile = \"paper\"\nseed = 1\n[data]\nsimulate = {{ preset = \"tiny\" }}\n[model]\n{model}\n[folds]\nscheme = \"loso\"\n"
        ),
    )
    .unwrap();
    p
}

fn command_model(args: &[&str], timeout_s: f64) -> String {
    let mut argv = vec![
        "\"python3\"".to_string(),
        format!("{:?}", script().display().to_string()),
    ];
    argv.extend(args.iter().map(|a| format!("{a:?}")));
    format!(
        "kind = \"command\"\ncommand = [{}]\nfiles = [{:?}]\ntimeout_s = {timeout_s}",
        argv.join(", "),
        script().display().to_string()
    )
}

fn run(cwd: &Path, args: &[&str]) -> std::process::Output {
    bedpose_in(cwd)
        .args(args)
        .env("OPENBLAS_CORETYPE", "Haswell")
        .output()
        .unwrap()
}

fn text(o: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn parquets(results: &Path, name: &str) -> Vec<PathBuf> {
    find(&results.join(name), |p| {
        p.extension().is_some_and(|e| e == "parquet")
    })
}

fn mean_error(files: &[PathBuf]) -> f64 {
    let mut s = 0.0;
    let mut n = 0usize;
    for f in files {
        let t = PredictionTable::read_parquet(f).unwrap();
        for (i, e) in t.error_mm.iter().enumerate() {
            if t.subset[i] == bedpose::data::Subset::Main {
                s += e;
                n += 1;
            }
        }
    }
    s / n as f64
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn numpy_model_as_a_unit_and_its_predictions_scored_by_evaluate() {
    if !reference::available("numpy_model_as_a_unit", &["numpy"]) {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let results = d.path().join("results");
    let r = results.to_str().unwrap();
    let s = spec(d.path(), "ridge", &command_model(&[], 600.0));
    let o = run(
        d.path(),
        &["run", "-q", "--results", r, s.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o));
    let tables = parquets(&results, "ridge");
    assert_eq!(tables.len(), 3, "one unit per fold of tiny");
    // numpy's own MPJPE of what the script wrote, against the dataset's markers.
    let kept = find(&results.join("ridge"), |p| {
        p.file_name()
            .is_some_and(|n| n == "command-predictions.csv")
    });
    assert_eq!(kept.len(), 3, "each unit keeps the script's answer");
    assert!(find(&results.join("ridge"), |p| p.ends_with("train.npz")).is_empty());
    let data = find(&crate::util::shared_data_dir(), |p| {
        p.file_name().is_some_and(|n| n == "manifest.toml")
    });
    let ds_dir = data[0].parent().unwrap().to_path_buf();
    let script = r#"
import sys, csv, numpy as np
ds = sys.argv[1]
errs = []
for path in sys.argv[2:]:
    cache = {}
    for row in csv.DictReader(open(path)):
        p, f = int(row["participant"]), int(row["frame"])
        if p not in cache:
            z = np.load(f"{ds}/p{p}.npz")
            cache[p] = (z["markers"], z["subset"])
        markers, subset = cache[p]
        if subset[f] != 0:
            continue
        j = ["head","chest","r_elbow","l_elbow","r_wrist","l_wrist","r_knee","l_knee","r_ankle","l_ankle"].index(row["joint"])
        gt = markers[f, j].astype(np.float64) * 1000.0
        pr = np.array([float(row[k]) for k in ("pred_x_mm","pred_y_mm","pred_z_mm")])
        errs.append(np.linalg.norm(gt - pr))
print(repr(float(np.mean(errs))))
"#;
    let mut args = vec![ds_dir.to_str().unwrap().to_string()];
    args.extend(kept.iter().map(|k| k.display().to_string()));
    let argv: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
    let numpy_mpjpe: f64 = reference::run(script, &argv).trim().parse().unwrap();
    let unit_mpjpe = mean_error(&tables);
    assert!(
        (numpy_mpjpe - unit_mpjpe).abs() < 1e-6,
        "numpy {numpy_mpjpe} vs unit {unit_mpjpe}"
    );
    // The same predictions through `bedpose evaluate`, and the unit's own fold files.
    let mut ev = vec!["evaluate", "-q", "--results", r, s.to_str().unwrap()];
    let kept_s: Vec<String> = kept.iter().map(|k| k.display().to_string()).collect();
    ev.extend(kept_s.iter().map(|k| k.as_str()));
    let j = d.path().join("ev.json");
    ev.extend(["--name", "ridge-evaluated", "--json", j.to_str().unwrap()]);
    let o = run(d.path(), &ev);
    assert!(o.status.success(), "{}", text(&o));
    let v = json(&j);
    assert_eq!(v["folds"], 3);
    let overall = v["overall_mpjpe_mm"].as_f64().unwrap();
    assert!(
        (overall - unit_mpjpe).abs() < 1e-9,
        "{overall} vs {unit_mpjpe}"
    );
    let own: Vec<String> = tables.iter().map(|t| t.display().to_string()).collect();
    let mut ev2 = vec!["evaluate", "-q", "--results", r, s.to_str().unwrap()];
    ev2.extend(own.iter().map(|k| k.as_str()));
    let j2 = d.path().join("own.json");
    ev2.extend(["--name", "ridge-own", "--json", j2.to_str().unwrap()]);
    let o = run(d.path(), &ev2);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(
        json(&j2)["overall_mpjpe_mm"],
        v["overall_mpjpe_mm"],
        "scoring a unit's own fold files gives its MPJPE exactly"
    );
    // Both in one report beside a built-in method: Table I has the two rows with the same
    // numbers, and each is compared with KNN per participant.
    let knn = spec(d.path(), "knn", "kind = \"knn\"\nk = 10");
    let o = run(
        d.path(),
        &["run", "-q", "--results", r, knn.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o));
    let out = d.path().join("report");
    let evaluated = results.join("ridge-evaluated.toml");
    let o = run(
        d.path(),
        &[
            "report",
            "--results",
            r,
            knn.to_str().unwrap(),
            s.to_str().unwrap(),
            evaluated.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--html",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(page.contains("ridge-evaluated") && page.contains("outside_vs_builtin"));
    let t1 = std::fs::read_to_string(out.join("table1.csv")).unwrap();
    let rows: Vec<&str> = t1
        .lines()
        .filter(|l| l.starts_with("ridge,") || l.starts_with("ridge-evaluated,"))
        .collect();
    assert_eq!(rows.len(), 2, "{t1}");
    // Every number; the last two columns are the spec's name and the status.
    let numbers = |l: &str| {
        let cells: Vec<&str> = l.split(',').collect();
        cells[1..cells.len() - 2].join(",")
    };
    assert_eq!(numbers(rows[0]), numbers(rows[1]), "{t1}");
    let findings = std::fs::read_to_string(out.join("findings.csv")).unwrap();
    let sixth: Vec<&str> = findings
        .lines()
        .filter(|l| l.contains("outside_vs_builtin"))
        .collect();
    assert_eq!(
        sixth.len(),
        6,
        "two outside methods × KNN × 3 subsets:\n{findings}"
    );
    assert!(sixth.iter().all(|l| l.contains(",KNN,")), "{findings}");
}

/// The cross-validation frames of the tiny study with their markers (mm), from the dataset.
fn tiny_dataset(cwd: &Path) -> Dataset {
    let s = spec(cwd, "warm", "kind = \"mean_pose\"");
    let o = run(
        cwd,
        &[
            "run",
            "-q",
            "--prepare-only",
            "--results",
            "r0",
            s.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let data = find(&crate::util::shared_data_dir(), |p| {
        p.file_name().is_some_and(|n| n == "manifest.toml")
    });
    Dataset::load(data[0].parent().unwrap()).unwrap()
}

/// Every frame of the cross-validation participants, ground truth plus `offset` (mm).
fn offset_csv(ds: &Dataset, offset: [f64; 3], skip: Option<(u32, u32)>) -> String {
    let mut s = String::from("participant,frame,joint,pred_x_mm,pred_y_mm,pred_z_mm\n");
    for p in &ds.participants {
        if !ds
            .manifest
            .ids_with_role(bedpose::data::Role::Cv)
            .contains(&p.id)
        {
            continue;
        }
        for f in 0..p.n_frames() {
            if skip == Some((p.id, f as u32)) {
                continue;
            }
            for (j, name) in MARKER_NAMES.iter().enumerate() {
                let v: Vec<String> = (0..3)
                    .map(|a| format!("{:?}", p.markers[[f, j, a]] as f64 * 1000.0 + offset[a]))
                    .collect();
                s.push_str(&format!("{},{f},{name},{}\n", p.id, v.join(",")));
            }
        }
    }
    s
}

#[test]
fn evaluate_scores_a_known_offset_and_refuses_bad_files() {
    let d = tempfile::tempdir().unwrap();
    let ds = tiny_dataset(d.path());
    let s = spec(d.path(), "protocol", "kind = \"mean_pose\"");
    let good = d.path().join("offset.csv");
    std::fs::write(&good, offset_csv(&ds, [3.0, 4.0, 0.0], None)).unwrap();
    let j = d.path().join("o.json");
    let o = run(
        d.path(),
        &[
            "evaluate",
            "-q",
            "--results",
            "r",
            s.to_str().unwrap(),
            good.to_str().unwrap(),
            "--json",
            j.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let v = json(&j);
    for k in ["overall_mpjpe_mm", "supine_mpjpe_mm", "seated_mpjpe_mm"] {
        let m = v[k].as_f64().unwrap();
        assert!(
            (m - 5.0).abs() < 1e-6,
            "{k} = {m}: a (3, 4, 0) mm offset is 5 mm (1e-9 m)"
        );
    }
    assert!((v["per_joint_mm"]["supine"]["l_knee"].as_f64().unwrap() - 5.0).abs() < 1e-6);
    // Bad files: exit 2, the file, the row and the column named.
    let base = offset_csv(&ds, [3.0, 4.0, 0.0], None);
    let header_end = base.find('\n').unwrap() + 1;
    let first_row: String = base[header_end..].lines().next().unwrap().to_string();
    let (p0, rest) = first_row.split_once(',').unwrap();
    let (f0, _) = rest.split_once(',').unwrap();
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "missing",
            offset_csv(
                &ds,
                [3.0, 4.0, 0.0],
                Some((p0.parse().unwrap(), f0.parse().unwrap())),
            ),
            "no row for participant",
        ),
        (
            "duplicate",
            format!("{base}{first_row}\n"),
            "is given twice",
        ),
        (
            "not-in-dataset",
            format!("{base}{p0},99999,head,1,2,3\n"),
            "column `frame`: frame 99999 is not in the dataset",
        ),
        (
            "participant",
            format!("{base}4242,0,head,1,2,3\n"),
            "column `participant`: participant 4242 is not in the dataset",
        ),
        (
            "nan",
            base.replacen(&first_row, &format!("{p0},{f0},head,NaN,1,1"), 1),
            "row 1, column `pred_x_mm`",
        ),
        (
            "metres",
            offset_csv(&ds, [0.0; 3], None)
                .lines()
                .map(|l| {
                    if l.starts_with("participant") {
                        return l.to_string();
                    }
                    let mut c: Vec<String> = l.split(',').map(str::to_string).collect();
                    for k in 3..6 {
                        c[k] = format!("{}", c[k].parse::<f64>().unwrap() / 1000.0);
                    }
                    c.join(",")
                })
                .collect::<Vec<_>>()
                .join("\n"),
            "look like metres",
        ),
        (
            "joint",
            base.replacen(&first_row, &format!("{p0},{f0},nose,1,1,1"), 1),
            "row 1, column `joint`: unknown joint `nose`",
        ),
    ];
    for (name, body, want) in cases {
        let f = d.path().join(format!("{name}.csv"));
        std::fs::write(&f, body).unwrap();
        let t0 = Instant::now();
        let o = run(
            d.path(),
            &[
                "evaluate",
                "-q",
                "--results",
                "r",
                s.to_str().unwrap(),
                f.to_str().unwrap(),
                "--name",
                name,
            ],
        );
        let all = text(&o);
        assert_eq!(o.status.code(), Some(2), "{name}: {all}");
        assert!(all.contains(want), "{name}: wanted `{want}` in:\n{all}");
        assert!(
            all.contains(&format!("{name}.csv")),
            "{name}: the file is named:\n{all}"
        );
        assert!(!all.contains("panicked"), "{all}");
        assert!(t0.elapsed() < Duration::from_secs(60));
    }
}

/// A script that behaves like the example unless told otherwise by its first argument: `hang`
/// (sleeps), `fail` (exits 3 after a line on stderr), `nan` (writes a NaN), `once <marker>`
/// (the first run writes its pid to the marker and sleeps; later runs behave).
const WRAPPER: &str = r#"
import os, sys, time, runpy
mode = sys.argv[1]
if mode == "hang":
    time.sleep(60)
if mode == "fail":
    print("boom: the model broke", file=sys.stderr)
    sys.exit(3)
if mode == "once" and not os.path.exists(sys.argv[2]):
    with open(sys.argv[2], "w") as f:
        f.write(str(os.getpid()))
    time.sleep(60)
sys.argv = [sys.argv[0]] + sys.argv[3 if mode == "once" else 2:]
try:
    runpy.run_path(os.environ["RIDGE"], run_name="__main__")
except SystemExit as e:
    if e.code:
        raise
if mode == "nan":
    out = os.environ["BEDPOSE_PREDICTIONS"]
    lines = open(out).read().splitlines()
    c = lines[1].split(",")
    c[3] = "nan"
    lines[1] = ",".join(c)
    open(out, "w").write("\n".join(lines) + "\n")
"#;

fn wrapper_model(dir: &Path, args: &[&str], timeout_s: f64) -> String {
    let w = dir.join("wrapper.py");
    std::fs::write(&w, WRAPPER).unwrap();
    let mut argv = vec![
        "\"python3\"".to_string(),
        format!("{:?}", w.display().to_string()),
    ];
    argv.extend(args.iter().map(|a| format!("{a:?}")));
    format!(
        "kind = \"command\"\ncommand = [{}]\nfiles = [{:?}]\ntimeout_s = {timeout_s}",
        argv.join(", "),
        w.display().to_string()
    )
}

/// `bedpose run` of a spec whose command wraps the numpy ridge (`RIDGE`), one unit at a time.
fn wrapped(cwd: &Path, spec: &Path) -> std::process::Command {
    let mut c = bedpose_in(cwd);
    c.args([
        "run",
        "-q",
        "-j",
        "1",
        "--results",
        "r",
        spec.to_str().unwrap(),
    ])
    .env("RIDGE", script())
    .env("OPENBLAS_CORETYPE", "Haswell");
    c
}

fn run_wrapped(cwd: &Path, spec: &Path) -> std::process::Output {
    wrapped(cwd, spec).output().unwrap()
}

#[test]
fn failing_hanging_and_bad_commands_fail_their_units_with_the_reason() {
    if !reference::available("failing_commands", &["numpy"]) {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    let s = spec(d.path(), "hang", &wrapper_model(d.path(), &["hang"], 1.0));
    let o = run_wrapped(d.path(), &s);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("ran past timeout_s = 1 s"),
        "{}",
        text(&o)
    );
    assert!(
        t0.elapsed() < Duration::from_secs(50),
        "the timeout stopped the hang"
    );
    let s = spec(d.path(), "fail", &wrapper_model(d.path(), &["fail"], 60.0));
    let o = run_wrapped(d.path(), &s);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("boom: the model broke"), "{}", text(&o));
    let s = spec(d.path(), "nan", &wrapper_model(d.path(), &["nan"], 60.0));
    let o = run_wrapped(d.path(), &s);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("row 1, column `pred_x_mm`"),
        "{}",
        text(&o)
    );
    // Shell metacharacters in the arguments reach the program verbatim and run nothing.
    let tag = "$(touch PWNED1); `touch PWNED2` | touch PWNED3 #";
    let s = spec(
        d.path(),
        "inert",
        &wrapper_model(d.path(), &["plain", "--tag", tag], 60.0),
    );
    let o = run_wrapped(d.path(), &s);
    assert!(o.status.success(), "{}", text(&o));
    for k in 1..=3 {
        assert!(!d.path().join(format!("PWNED{k}")).exists());
    }
    let logs = find(&d.path().join("r/inert"), |p| {
        p.ends_with("command-stdout.log")
    });
    assert_eq!(logs.len(), 3);
    assert!(std::fs::read_to_string(&logs[0]).unwrap().contains(tag));
}

#[test]
fn a_killed_command_is_resumed() {
    if !reference::available("killed_command", &["numpy"]) {
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let marker = d.path().join("started");
    let s = spec(
        d.path(),
        "once",
        &wrapper_model(d.path(), &["once", marker.to_str().unwrap()], 120.0),
    );
    let mut child = wrapped(d.path(), &s)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !marker.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "the command never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(200));
    child.kill().unwrap();
    child.wait().unwrap();
    // The orphaned program dies with the runner.
    let pid: i32 = std::fs::read_to_string(&marker)
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let t1 = Instant::now();
    while unsafe { libc::kill(pid, 0) } == 0 {
        assert!(
            t1.elapsed() < Duration::from_secs(10),
            "the command outlived the runner"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let o = run_wrapped(d.path(), &s);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("3 run"), "{}", text(&o));
    assert_eq!(parquets(&d.path().join("r"), "once").len(), 3);
}

#[test]
fn the_unit_hash_follows_the_files_a_spec_names() {
    let d = tempfile::tempdir().unwrap();
    let copy = d.path().join("model.py");
    std::fs::copy(script(), &copy).unwrap();
    let model = format!(
        "kind = \"command\"\ncommand = [\"python3\", {:?}]\nfiles = [{:?}]",
        copy.display().to_string(),
        copy.display().to_string()
    );
    let s = spec(d.path(), "hashed", &model);
    let s = s.to_str().unwrap();
    let before = crate::util::plan_units(d.path(), s);
    assert_eq!(before.len(), 3);
    let mut edit = std::fs::read_to_string(&copy).unwrap();
    edit.push_str("# an edit\n");
    std::fs::write(&copy, &edit).unwrap();
    let edited = crate::util::plan_units(d.path(), s);
    for (a, b) in before.iter().zip(&edited) {
        assert_ne!(a.0, b.0, "editing the script changes every unit's hash");
    }
    std::fs::copy(script(), &copy).unwrap();
    assert_eq!(
        crate::util::plan_units(d.path(), s),
        before,
        "and undoing it restores them"
    );
    // A pinned hash that does not match, and a file that is not there: exit 2, the key named.
    for (extra, want) in [
        (
            format!("\nsha256 = [\"{}\"]", "0".repeat(64)),
            "the file changed",
        ),
        (String::new(), "model.files[0]"),
    ] {
        let body = if want == "model.files[0]" {
            model.replace("model.py\"]", "missing.py\"]")
        } else {
            format!("{model}{extra}")
        };
        let p = spec(d.path(), "bad", &body);
        let o = run(d.path(), &["plan", p.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", text(&o));
        assert!(text(&o).contains(want), "{want}: {}", text(&o));
    }
}

//! Hostile specs and simulator parameters fail at load time: exit 2, the file, the dotted key
//! and the bound in one line on stderr, in bounded time and memory. Each case runs the real
//! binary under a 1 GiB address-space limit (`ulimit -v`) and a 20 s kill timeout, so that a
//! bound that is missing shows up as an abort, a crash or a hang, not as a slow test.

use std::path::{Path, PathBuf};
use std::time::Duration;

/// The kill timeout of one command.
const TIMEOUT: Duration = Duration::from_secs(20);

use crate::util::Limited as Outcome;

/// Run `bedpose <args>` in `dir` under `ulimit -v 1048576` (1 GiB) and the kill timeout.
fn bedpose_limited(dir: &Path, args: &[&str]) -> Outcome {
    let o = crate::util::bedpose_limited(dir, args, 1_048_576, TIMEOUT, &[]);
    assert!(
        !o.hung,
        "bedpose {args:?} hung (killed after {TIMEOUT:?}); stderr: {}",
        o.stderr
    );
    o
}

/// Write `text` to `dir/name` (making folders); the path.
fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(&p, text).unwrap();
    p
}

/// `bedpose plan <spec>` (spec written as `dir/name`) must exit 2 quickly, naming the file, and
/// with every one of `needles` in stderr.
fn plan_refuses(name: &str, text: &str, needles: &[&str]) {
    let d = tempfile::tempdir().unwrap();
    let spec = write(d.path(), name, text);
    let o = bedpose_limited(
        d.path(),
        &["plan", spec.to_str().unwrap(), "--results", "results"],
    );
    check_refused(&o, &format!("plan {name}"), name, needles);
}

/// `bedpose simulate --preset tiny --set <set>… --out <tmp>` must exit 2 quickly, write
/// nothing, and name every one of `needles` in stderr.
fn simulate_refuses(sets: &[&str], needles: &[&str]) {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let mut args = vec!["simulate", "--preset", "tiny", "--quiet"];
    for s in sets {
        args.push("--set");
        args.push(s);
    }
    args.push("--out");
    args.push(out.to_str().unwrap());
    let o = bedpose_limited(d.path(), &args);
    check_refused(&o, &format!("simulate {sets:?}"), "[simulate]", needles);
    assert!(
        !out.join("manifest.toml").exists(),
        "simulate {sets:?} wrote a dataset"
    );
}

fn check_refused(o: &Outcome, what: &str, file: &str, needles: &[&str]) {
    assert_eq!(
        o.code,
        Some(2),
        "{what}: exit {:?} (want 2), stderr: {}",
        o.code,
        o.stderr
    );
    assert!(
        o.took < Duration::from_secs(10),
        "{what}: took {:?}; stderr: {}",
        o.took,
        o.stderr
    );
    assert!(
        !o.stderr.contains("panicked"),
        "{what}: panicked: {}",
        o.stderr
    );
    for n in std::iter::once(&file).chain(needles) {
        assert!(
            o.stderr.contains(n),
            "{what}: no `{n}` in stderr: {}",
            o.stderr
        );
    }
}

/// A spec of the tiny simulated study with `sim` added to its `simulate` table and `model`
/// lines under `[model]`.
fn spec(sim: &str, kind: &str, model: &str) -> String {
    format!(
        "[data]\nsimulate = {{ preset = \"tiny\"{sim} }}\n[model]\nkind = \"{kind}\"\n{model}\n"
    )
}

#[test]
fn hostile_spec_huge_mat_is_refused() {
    plan_refuses(
        "huge_mat.toml",
        &spec(", mat = { rows = 100000000000 }", "mean_pose", ""),
        &[
            "key `data.simulate.mat.rows`",
            "at most 4096",
            "MAX_MAT_SIDE",
        ],
    );
    plan_refuses(
        "huge_pad.toml",
        &spec(", mat = { pad = 1000000000000 }", "mean_pose", ""),
        &["key `data.simulate.mat.pad`", "at most 256", "MAX_MAT_PAD"],
    );
    simulate_refuses(
        &["mat.rows=100000000000"],
        &["key `mat.rows`", "at most 4096", "MAX_MAT_SIDE"],
    );
    simulate_refuses(
        &["mat.pad=1000000000000"],
        &["key `mat.pad`", "MAX_MAT_PAD"],
    );
}

#[test]
fn hostile_spec_wrapping_mat_product_is_refused() {
    // 2³² × 2³² wraps to 0 in 64 bits.
    plan_refuses(
        "wrap.toml",
        &spec(
            ", mat = { rows = 4294967296, cols = 4294967296 }",
            "mean_pose",
            "",
        ),
        &["key `data.simulate.mat.rows`", "MAX_MAT_SIDE"],
    );
    simulate_refuses(
        &["mat.rows=4294967296", "mat.cols=4294967296"],
        &["key `mat.rows`", "MAX_MAT_SIDE"],
    );
    // Each side within its bound, the product past the taxel bound.
    simulate_refuses(
        &["mat.rows=4096", "mat.cols=4096"],
        &["key `mat.rows`", "at most 1000000", "MAX_MAT_TAXELS"],
    );
    // Padding that takes the padded grid past its bound.
    simulate_refuses(
        &["mat.rows=1000", "mat.cols=1000", "mat.pad=256"],
        &["key `mat.pad`", "MAX_PADDED_TAXELS"],
    );
}

#[test]
fn hostile_spec_simulator_size_bounds() {
    for (set, needles) in [
        (
            "participants.n_cv=1000000000",
            ["key `participants.n_cv`", "MAX_PARTICIPANTS"],
        ),
        (
            "motion.arm_sweep_frames=1000000000000",
            ["key `motion.arm_sweep_frames`", "MAX_FRAMES_PER_MOTION"],
        ),
        (
            "sensor.subsamples=1000000",
            ["key `sensor.subsamples`", "MAX_SENSOR_SUBSAMPLES"],
        ),
        (
            "bed.margin_taxels=1000000",
            ["key `bed.margin_taxels`", "MAX_BED_MARGIN_TAXELS"],
        ),
        ("mat.rows=1e11", ["key `mat.rows`", "expected integer"]),
    ] {
        simulate_refuses(&[set], &needles);
    }
    // A config file's `[simulate]` table goes through the same checks.
    let d = tempfile::tempdir().unwrap();
    let cfg = write(
        d.path(),
        "sim.toml",
        "[simulate]\npreset = \"tiny\"\n[simulate.mat]\nrows = 100000000000\n",
    );
    let out = d.path().join("out");
    let o = bedpose_limited(
        d.path(),
        &[
            "simulate",
            "--quiet",
            "--config",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
    );
    check_refused(
        &o,
        "simulate --config",
        "[simulate]",
        &["key `mat.rows`", "MAX_MAT_SIDE"],
    );
}

#[test]
fn hostile_spec_hog_orientations_are_bounded() {
    plan_refuses(
        "hog.toml",
        &spec("", "knn", "hog = { orientations = 100000000000 }"),
        &[
            "key `model.hog.orientations`",
            "at most 180",
            "MAX_HOG_ORIENTATIONS",
        ],
    );
    // Each HOG parameter within its bound, the feature vector on the tiny mat past its bound.
    plan_refuses(
        "hog_features.toml",
        &spec(
            "",
            "ridge",
            "hog = { orientations = 180, block = 4, cell = 1 }",
        ),
        &["key `model.hog`", "MAX_HOG_FEATURES"],
    );
}

#[test]
fn hostile_spec_huge_k_is_refused() {
    plan_refuses(
        "k.toml",
        &spec("", "knn", "k = 1000000000000000000"),
        &["key `model.k`", "at most 10000", "MAX_KNN_K"],
    );
}

#[test]
fn hostile_spec_training_sizes_are_bounded() {
    let base = spec("", "mean_pose", "");
    for (name, text, needles) in [
        (
            "epochs.toml",
            format!("{base}[train]\nepochs = 1000000000000\n"),
            ["key `train.epochs`", "MAX_TRAIN_EPOCHS"],
        ),
        (
            "batch.toml",
            format!("{base}[train]\nbatch = 1000000000000\n"),
            ["key `train.batch`", "MAX_TRAIN_BATCH"],
        ),
        (
            "stride.toml",
            spec("", "mean_pose", "").replace("[model]", "train_stride = 1000000000000\n[model]"),
            ["key `data.train_stride`", "MAX_FRAME_STRIDE"],
        ),
        (
            "mc.toml",
            spec("", "direct", "mc_passes = 1000000000"),
            ["key `model.mc_passes`", "MAX_MC_PASSES"],
        ),
        (
            "pretrain.toml",
            spec("", "kinematic", "pretrain = { epochs = 1000000000000 }"),
            ["key `model.pretrain.epochs`", "MAX_PRETRAIN_EPOCHS"],
        ),
        (
            "pretrain_stride.toml",
            spec("", "kinematic", "pretrain = { stride = 1000000000000 }"),
            ["key `model.pretrain.stride`", "MAX_PRETRAIN_STRIDE"],
        ),
        (
            "shift.toml",
            format!("{base}[augment]\nshift_max_taxels = 2000000000\n"),
            ["key `augment.shift_max_taxels`", "MAX_SHIFT_TAXELS"],
        ),
    ] {
        plan_refuses(name, &text, &needles);
    }
}

#[test]
fn hostile_spec_sweep_of_64_two_valued_axes_is_refused() {
    // 2⁶⁴ points: wraps to 0 (plans nothing, exit 0) without checked arithmetic.
    let mut text = format!("{}[sweep]\n", spec("", "mean_pose", ""));
    for a in 0..64 {
        text.push_str(&format!("\"description{a}\" = [\"x\", \"y\"]\n"));
    }
    plan_refuses(
        "axes64.toml",
        &text,
        &[
            "key `sweep`",
            "18446744073709551616 or more points",
            "at most 10000",
            "MAX_SWEEP_POINTS",
        ],
    );
}

/// A sweep of `axes` axes of 10 values each over keys that every positive integer makes valid.
fn decimal_sweep(axes: usize) -> String {
    let keys = [
        "train.epochs",
        "train.batch",
        "seed",
        "train.checkpoint_every",
        "data.test_stride",
    ];
    let mut text = format!("{}[sweep]\n", spec("", "mean_pose", ""));
    for k in &keys[..axes] {
        text.push_str(&format!("\"{k}\" = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]\n"));
    }
    text
}

#[test]
fn hostile_spec_sweep_of_100000_points_is_refused_quickly() {
    plan_refuses(
        "big_sweep.toml",
        &decimal_sweep(5),
        &["key `sweep`", "100000 points", "MAX_SWEEP_POINTS"],
    );
}

#[test]
fn hostile_spec_double_include_chain_is_refused_quickly() {
    // Level l includes level l − 1 twice: 2²⁸ loads of l0.toml without memoisation.
    let d = tempfile::tempdir().unwrap();
    write(d.path(), "l0.toml", &spec("", "mean_pose", ""));
    for l in 1..=28 {
        write(
            d.path(),
            &format!("l{l}.toml"),
            &format!("include = [\"l{0}.toml\", \"l{0}.toml\"]\n", l - 1),
        );
    }
    let top = d.path().join("l28.toml");
    let o = bedpose_limited(
        d.path(),
        &["plan", top.to_str().unwrap(), "--results", "results"],
    );
    check_refused(
        &o,
        "plan l28.toml",
        ".toml",
        &["key `include`", "more than 16 levels", "MAX_INCLUDE_DEPTH"],
    );
    // At the bound (16 levels, 2¹⁶ includes) it loads and plans, each file read once.
    let o = bedpose_limited(
        d.path(),
        &[
            "plan",
            d.path().join("l16.toml").to_str().unwrap(),
            "--results",
            "results",
        ],
    );
    assert_eq!(o.code, Some(0), "plan l16.toml: {}", o.stderr);
    assert!(o.took < Duration::from_secs(10), "{:?}", o.took);
}

#[test]
fn hostile_spec_include_cycle_is_refused() {
    let d = tempfile::tempdir().unwrap();
    write(
        d.path(),
        "a.toml",
        &format!("include = \"b.toml\"\n{}", spec("", "mean_pose", "")),
    );
    write(d.path(), "b.toml", "include = [\"c.toml\", \"c.toml\"]\n");
    write(d.path(), "c.toml", "include = \"a.toml\"\n");
    let o = bedpose_limited(
        d.path(),
        &[
            "plan",
            d.path().join("a.toml").to_str().unwrap(),
            "--results",
            "results",
        ],
    );
    check_refused(
        &o,
        "plan a.toml",
        ".toml",
        &["key `include`", "include cycle"],
    );
}

#[test]
fn hostile_spec_valid_sweep_plans_in_bounded_time() {
    // 1000 points × 3 folds of the tiny study: plans (exit 0) under the same limits. The
    // 10,000-point case, at the cap, is timed at the unit level in `spec::sweep` (it loads in
    // well under a second): planning it takes tens of seconds, spent in the planner's own
    // per-unit work (`runner::plan`), not in loading the spec.
    let d = tempfile::tempdir().unwrap();
    let spec = write(d.path(), "ok_sweep.toml", &decimal_sweep(3));
    let o = bedpose_limited(
        d.path(),
        &["plan", spec.to_str().unwrap(), "--results", "results"],
    );
    assert_eq!(o.code, Some(0), "stderr: {}", o.stderr);
    assert!(o.took < Duration::from_secs(15), "{:?}", o.took);
    assert!(
        o.stdout.contains("3000 units: 0 cached, 3000 pending"),
        "{}",
        &o.stdout[o.stdout.len().saturating_sub(2000)..]
    );
}

//! `bedpose bench baselines`: fit + predict of our KNN, ridge and kernel ridge against
//! scikit-learn (tools/sklearn_ref.py, run as a python subprocess in the same invocation) on the
//! same random HOG-like problem, printing both timings, the ratio and the largest relative
//! difference of the predictions. Default size modest (4,000 × 3,328, 500 queries); `--full` is
//! one paper fold (15,480 × 3,328, 1,720 queries; kernel ridge then needs ~2.3 GB here and
//! ~6.3 GB in scikit-learn). Units: seconds; predictions in the targets' (mm-like) units.

use crate::cli::CliError;
use bedpose::models::kernel_ridge::fit_kernel_ridge;
use bedpose::models::knn::{knn_predict, KnnSearch, KnnWeights};
use bedpose::models::ridge::fit_ridge;
use faer::Par;
use ndarray::Array2;
use rand::{Rng, SeedableRng};
use std::path::Path;
use std::time::Instant;

/// The Python side, embedded so that the installed binary does not depend on the source tree.
pub const SKLEARN_REF_PY: &str = include_str!("../../tools/sklearn_ref.py");

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Training samples.
    #[arg(long, default_value_t = 4000)]
    pub n_train: usize,
    /// Query samples.
    #[arg(long, default_value_t = 500)]
    pub n_test: usize,
    /// Features (the paper's HOG has 3328).
    #[arg(long, default_value_t = 3328)]
    pub features: usize,
    /// One paper fold's size: 15,480 training images, 1,720 queries.
    #[arg(long)]
    pub full: bool,
    /// Threads for both sides (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Comma-separated subset of knn, ridge, kernel_ridge.
    #[arg(long, default_value = "knn,ridge,kernel_ridge")]
    pub models: String,
    /// Python interpreter.
    #[arg(long, default_value = "python3")]
    pub python: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// A HOG-like random problem: non-negative features in blocks of 8 summing to ≤ 1, 30 targets
/// a smooth function of them (mm-scale) plus noise.
pub fn random_problem(
    n: usize,
    nt: usize,
    d: usize,
    seed: u64,
) -> (Array2<f64>, Array2<f64>, Array2<f64>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let feats = |rows: usize, rng: &mut rand_chacha::ChaCha8Rng| {
        let mut x = Array2::from_shape_fn((rows, d), |_| rng.gen_range(0.0..1.0f64).powi(3));
        for mut r in x.rows_mut() {
            for chunk in r.as_slice_mut().expect("row").chunks_mut(8) {
                let s: f64 = chunk.iter().sum::<f64>() + 1e-5;
                chunk.iter_mut().for_each(|v| *v /= s);
            }
        }
        x
    };
    let x = feats(n, &mut rng);
    let q = feats(nt, &mut rng);
    let w = Array2::from_shape_fn((d, 30), |_| rng.gen_range(-1.0..1.0f64));
    let noise = Array2::from_shape_fn((n, 30), |_| rng.gen_range(-5.0..5.0f64));
    let y = x.dot(&w).mapv(|v| 500.0 + 100.0 * (v / 8.0).tanh()) + noise;
    (x, y, q)
}

/// Fit and predict with our implementation: (fit_s, predict_s, predictions).
pub fn ours(
    model: &str,
    x: &Array2<f64>,
    y: &Array2<f64>,
    q: &Array2<f64>,
    threads: usize,
) -> Result<(f64, f64, Array2<f64>), String> {
    let par = Par::rayon(threads.max(1));
    bedpose::core::pool::install(threads, || -> Result<(f64, f64, Array2<f64>), String> {
        let t0 = Instant::now();
        match model {
            "knn" => {
                let p = knn_predict(x, y, q, 10, KnnWeights::Distance, KnnSearch::Brute)
                    .map_err(|e| e.to_string())?;
                Ok((0.0, t0.elapsed().as_secs_f64(), p))
            }
            "ridge" => {
                let f = fit_ridge(x, y, 0.7, true, par).map_err(|e| e.to_string())?;
                let t1 = Instant::now();
                let p = f.predict(q);
                Ok(((t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64(), p))
            }
            "kernel_ridge" => {
                let f =
                    fit_kernel_ridge(x.clone(), y, 0.4, None, par).map_err(|e| e.to_string())?;
                let t1 = Instant::now();
                let p = f.predict(q, par);
                Ok(((t1 - t0).as_secs_f64(), t1.elapsed().as_secs_f64(), p))
            }
            other => Err(format!(
                "unknown model `{other}` (knn, ridge, kernel_ridge)"
            )),
        }
    })
    .map_err(|e| e.to_string())?
}

/// Run scikit-learn on the problem saved in `dir`: Ok(None) when python or scikit-learn is not
/// available (the message says why), else (fit_s, predict_s, predictions).
pub fn sklearn(
    python: &str,
    model: &str,
    dir: &Path,
    threads: usize,
) -> Result<Option<(f64, f64, Array2<f64>)>, String> {
    let script = dir.join("sklearn_ref.py");
    if !script.exists() {
        std::fs::write(&script, SKLEARN_REF_PY)
            .map_err(|e| format!("{}: {e}", script.display()))?;
    }
    let out = dir.join(format!("pred_{model}.npy"));
    let s = |p: &str| dir.join(p).to_string_lossy().into_owned();
    let res = std::process::Command::new(python)
        .arg(&script)
        .args([
            model,
            &s("x.npy"),
            &s("y.npy"),
            &s("q.npy"),
            &out.to_string_lossy(),
            "--threads",
            &threads.to_string(),
        ])
        .env("OPENBLAS_CORETYPE", "Haswell")
        .output();
    let o = match res {
        Ok(o) => o,
        Err(e) => {
            eprintln!("scikit-learn side skipped: cannot run {python}: {e}");
            return Ok(None);
        }
    };
    if !o.status.success() {
        let err = String::from_utf8_lossy(&o.stderr);
        if err.contains("No module named") {
            eprintln!(
                "scikit-learn side skipped: {}",
                err.lines().last().unwrap_or("")
            );
            return Ok(None);
        }
        return Err(format!(
            "sklearn_ref.py {model} failed ({}): {err}",
            o.status
        ));
    }
    let line = String::from_utf8_lossy(&o.stdout);
    let v: serde_json::Value = serde_json::from_str(line.trim())
        .map_err(|e| format!("sklearn_ref.py output `{line}`: {e}"))?;
    let pred: Array2<f64> =
        ndarray_npy::read_npy(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    Ok(Some((
        v["fit_s"].as_f64().unwrap_or(f64::NAN),
        v["predict_s"].as_f64().unwrap_or(f64::NAN),
        pred,
    )))
}

/// Largest |a − b| / max(|b|, 1).
pub fn max_rel_diff(a: &Array2<f64>, b: &Array2<f64>) -> f64 {
    if a.dim() != b.dim() {
        return f64::INFINITY;
    }
    a.iter()
        .zip(b.iter())
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}

pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    let (n, nt) = if args.full {
        (15_480, 1_720)
    } else {
        (args.n_train, args.n_test)
    };
    if n < 10 || nt == 0 || args.features == 0 {
        return Err(CliError::arg("need --n-train ≥ 10, --n-test ≥ 1, --features ≥ 1").into());
    }
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|x| x.get())
            .unwrap_or(1)
    });
    let models: Vec<&str> = args
        .models
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    for m in &models {
        if !["knn", "ridge", "kernel_ridge"].contains(m) {
            return Err(CliError::arg(format!(
                "--models: unknown model `{m}` (knn, ridge, kernel_ridge)"
            ))
            .into());
        }
    }
    let (x, y, q) = random_problem(n, nt, args.features, args.seed);
    let dir = tempfile::tempdir().map_err(|e| CliError::failed("tempdir", e))?;
    for (name, a) in [("x.npy", &x), ("y.npy", &y), ("q.npy", &q)] {
        ndarray_npy::write_npy(dir.path().join(name), a)
            .map_err(|e| CliError::failed(name.to_string(), e))?;
    }
    println!(
        "bench baselines: {n} train × {} features, {nt} queries, 30 outputs, {threads} thread(s)",
        args.features
    );
    println!(
        "{:<13} {:>10} {:>10} {:>10} {:>10} {:>10} {:>9} {:>12}",
        "model",
        "ours fit",
        "ours pred",
        "skl fit",
        "skl pred",
        "ours tot",
        "skl/ours",
        "max rel diff"
    );
    for m in models {
        let (f, p, pred) =
            ours(m, &x, &y, &q, threads).map_err(|e| CliError::failed("drawing", e))?;
        match sklearn(&args.python, m, dir.path(), threads)
            .map_err(|e| CliError::failed("drawing", e))?
        {
            Some((sf, sp, spred)) => {
                let ratio = (sf + sp) / (f + p);
                println!("{m:<13} {f:>9.3}s {p:>9.3}s {sf:>9.3}s {sp:>9.3}s {:>9.3}s {ratio:>8.2}× {:>12.2e}", f + p, max_rel_diff(&pred, &spred));
            }
            None => println!(
                "{m:<13} {f:>9.3}s {p:>9.3}s {:>10} {:>10} {:>9.3}s {:>9} {:>12}",
                "-",
                "-",
                f + p,
                "-",
                "-"
            ),
        }
    }
    println!("(skl/ours > 1: ours is faster)");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parity with scikit-learn on a small random problem (~1e-4 relative). Skips (saying so)
    /// only when python3 with numpy and scikit-learn is absent, and never under
    /// `BEDPOSE_REQUIRE_REFERENCES=1`; any other Python failure fails the test.
    #[test]
    fn baselines_match_sklearn() {
        if !bedpose::core::reference::available("baselines_match_sklearn", &["numpy", "sklearn"]) {
            return;
        }
        // More samples than features (ridge's primal form), then fewer (its dual form).
        for (n, seed) in [(300, 11), (40, 12)] {
            let (x, y, q) = random_problem(n, 25, 64, seed);
            let dir = tempfile::tempdir().expect("tempdir");
            for (name, a) in [("x.npy", &x), ("y.npy", &y), ("q.npy", &q)] {
                ndarray_npy::write_npy(dir.path().join(name), a).expect("write npy");
            }
            for m in ["knn", "ridge", "kernel_ridge"] {
                let (_, _, ours) = ours(m, &x, &y, &q, 1).expect("ours");
                let (_, _, skl) = sklearn("python3", m, dir.path(), 1)
                    .expect("sklearn_ref.py ran")
                    .expect("scikit-learn was importable a moment ago");
                let d = max_rel_diff(&ours, &skl);
                eprintln!("{m} (n = {n}, d = 64) vs scikit-learn: max relative difference {d:e}");
                assert!(d < 1e-4, "{m}: max rel diff {d}");
            }
        }
    }
}

//! The shipped profiles: in `experiments/quick/` every method sees the same study, the same folds
//! and the same training and test frames (one shared base), so that a difference between two rows
//! of its Table I is a difference between methods, not between budgets.

use std::path::Path;

#[test]
fn the_six_quick_specs_resolve_to_the_same_folds_and_frames() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/quick");
    let mut specs: Vec<_> = std::fs::read_dir(&dir)
        .expect("experiments/quick")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    specs.sort();
    assert_eq!(specs.len(), 6, "{specs:?}");
    let mut seen: Option<(String, serde_json::Value)> = None;
    for p in &specs {
        let f = bedpose::spec::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert_eq!(
            f.points.len(),
            1,
            "{}: a quick spec is one experiment",
            p.display()
        );
        let s = &f.points[0].spec;
        let j = s.to_json();
        // The augmentation shared by all six (the baselines never scale, by design).
        let aug = &j["augment"];
        let shared_aug = serde_json::json!({
            "flip": aug["flip"], "shift": aug["shift"], "shift_sigma_taxels": aug["shift_sigma_taxels"],
            "shift_max_taxels": aug["shift_max_taxels"], "noise": aug["noise"],
            "noise_sigma": aug["noise_sigma"], "noise_max": aug["noise_max"],
            "seated_rule": aug["seated_rule"],
        });
        assert_eq!(
            (aug["shift_sigma_taxels"].as_f64(), aug["noise"].as_bool()),
            (Some(1.0), Some(true)),
            "{}: the paper's shift sigma (1 taxel) and noise for every method",
            p.display()
        );
        let key = serde_json::json!({ "data": j["data"], "folds": j["folds"], "seed": j["seed"], "augment": shared_aug });
        match &seen {
            None => seen = Some((p.display().to_string(), key)),
            Some((first, k)) => assert_eq!(
                k,
                &key,
                "{} and {first} differ in their data, folds, seed or augmentation",
                p.display()
            ),
        }
    }
}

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

/// `experiments/quick-v1/` is the quick profile on the first version of the study: each spec
/// resolves to its quick twin with only the study's preset changed.
#[test]
fn the_quick_v1_specs_differ_from_quick_only_in_the_study() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments");
    let mut n = 0;
    for e in std::fs::read_dir(root.join("quick-v1")).expect("experiments/quick-v1") {
        let p = e.expect("entry").path();
        if p.extension().is_none_or(|x| x != "toml") {
            continue;
        }
        n += 1;
        let load = |p: &Path| {
            let f = bedpose::spec::load(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert_eq!(f.points.len(), 1);
            f.points[0].spec.to_json()
        };
        let mut v1 = load(&p);
        let mut quick = load(&root.join("quick").join(p.file_name().unwrap()));
        assert_eq!(
            v1["data"]["simulate"]["preset"],
            "paper-v1",
            "{}",
            p.display()
        );
        assert_eq!(quick["data"]["simulate"]["preset"], "paper");
        for j in [&mut v1, &mut quick] {
            j["data"]["simulate"]["preset"] = serde_json::Value::Null;
            j["name"] = serde_json::Value::Null;
        }
        assert_eq!(v1, quick, "{}", p.display());
    }
    assert_eq!(n, 6);
}

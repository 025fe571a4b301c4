//! Evaluation protocols: named, versioned presets that fix what a number means on an imported
//! public dataset (docs/slp.md "Protocols"): the split, the joint map the labels came through,
//! the units, and whether the errors are 2D (mat plane) or 3D. A spec names one with the
//! top-level key `protocol = "slp-80-22"`; the protocol then sets `[folds]` (a spec that also
//! sets `[folds]` is refused), the runner refuses a dataset whose labels do not match it, and
//! the resolved protocol is stored with every result and printed on every table, so that numbers
//! of different protocols are never compared by accident (a report that mixes them is refused).

use super::schema::{FoldScheme, FoldsSpec, SplitDef};
use serde::{Deserialize, Serialize};

/// A resolved protocol, as stored in each result's spec.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Protocol {
    pub name: String,
    pub version: u32,
    /// The split, in words.
    pub split: String,
    /// The joint map the dataset's labels must have come through (manifest `labels.joint_map`).
    pub joint_map: String,
    /// 2: errors in the mat plane (x, y); 3: errors in 3D.
    pub dims: usize,
    pub units: String,
}

impl Protocol {
    /// The short form printed on every table: `slp-80-22 v1 (2D errors, slp-lsp14-2d/v1)`.
    pub fn label(&self) -> String {
        format!(
            "{} v{} ({}D errors, {})",
            self.name, self.version, self.dims, self.joint_map
        )
    }
    /// The folds the protocol fixes.
    pub fn folds(&self) -> FoldsSpec {
        let split = |id: &str, train: [u32; 2], test: [u32; 2]| FoldsSpec {
            scheme: FoldScheme::Split,
            split: Some(SplitDef {
                id: id.to_string(),
                train,
                test,
            }),
            ..FoldsSpec::default()
        };
        match self.name.as_str() {
            "slp-80-22" | "slp-80-22-3d" => split("slp-1-80_81-102", [1, 80], [81, 102]),
            "slp-90-12" => split("slp-1-90_91-102", [1, 90], [91, 102]),
            _ => FoldsSpec::default(),
        }
    }
}

const UNITS: &str =
    "mm; pressure input in mmHg (raw × PMcali, kPa → mmHg); positions in the mat frame";
const MAP_2D: &str = crate::data::import_slp::joint_map::JOINT_MAP_2D;
const MAP_3D: &str = crate::data::import_slp::joint_map::JOINT_MAP_3D;

/// The protocols this version knows (name, then the preset).
pub fn presets() -> Vec<Protocol> {
    let p = |name: &str, split: &str, map: &str, dims: usize| Protocol {
        name: name.to_string(),
        version: 1,
        split: split.to_string(),
        joint_map: map.to_string(),
        dims,
        units: UNITS.to_string(),
    };
    vec![
        p(
            "slp-lopo",
            "leave one participant out over every imported participant (102 folds on the full danaLab)",
            MAP_2D,
            2,
        ),
        p(
            "slp-80-22",
            "train on participants 1–80, test on 81–102 (the participant ranges of BodyPressure's and BodyMAP's split; they also leave subject 7 out, which this importer keeps, patched)",
            MAP_2D,
            2,
        ),
        p(
            "slp-90-12",
            "train on participants 1–90, test on 91–102 (SLP's own 2D benchmark split)",
            MAP_2D,
            2,
        ),
        p(
            "slp-lopo-3d",
            "leave one participant out, 3D joints (imported with --joints-3d)",
            MAP_3D,
            3,
        ),
        p(
            "slp-80-22-3d",
            "train on 1–80, test on 81–102, 3D joints (imported with --joints-3d)",
            MAP_3D,
            3,
        ),
    ]
}

/// The preset of `name`, if known.
pub fn preset(name: &str) -> Option<Protocol> {
    presets().into_iter().find(|p| p.name == name)
}

/// The names of the presets, for messages.
pub fn names() -> Vec<String> {
    presets().into_iter().map(|p| p.name).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_fix_their_folds() {
        let p = preset("slp-80-22").unwrap();
        let f = p.folds();
        assert_eq!(f.scheme, FoldScheme::Split);
        let s = f.split.unwrap();
        assert_eq!((s.train, s.test), ([1, 80], [81, 102]));
        assert_eq!(
            preset("slp-90-12").unwrap().folds().split.unwrap().test,
            [91, 102]
        );
        assert_eq!(preset("slp-lopo").unwrap().folds().scheme, FoldScheme::Loso);
        assert_eq!(preset("slp-lopo-3d").unwrap().dims, 3);
        assert!(preset("slp-80-20").is_none());
        assert_eq!(
            p.label(),
            "slp-80-22 v1 (2D errors, slp-lsp14-2d/v1)".to_string()
        );
        for p in presets() {
            p.folds().validate().unwrap();
        }
    }

    #[test]
    fn a_spec_names_its_protocol_and_cannot_also_set_folds() {
        use super::super::test_util::{write, BASE};
        let d = tempfile::tempdir().unwrap();
        let ok = write(
            d.path(),
            "a.toml",
            &format!("protocol = \"slp-90-12\"\n{BASE}"),
        );
        let spec = &super::super::load(&ok).unwrap().points[0].spec;
        assert_eq!(spec.protocol.as_ref().unwrap().name, "slp-90-12");
        assert_eq!(spec.folds.split.as_ref().unwrap().train, [1, 90]);
        assert_eq!(spec.to_json()["protocol"]["dims"], 2);
        let both = write(
            d.path(),
            "b.toml",
            &format!("protocol = \"slp-lopo\"\n{BASE}[folds]\nscheme = \"loso\"\n"),
        );
        let e = super::super::load(&both).unwrap_err().to_string();
        assert!(e.contains("key `folds`") && e.contains("slp-lopo"), "{e}");
        let typo = write(
            d.path(),
            "c.toml",
            &format!("protocol = \"slp-80-23\"\n{BASE}"),
        );
        let e = super::super::load(&typo).unwrap_err().to_string();
        assert!(e.contains("did you mean `slp-80-22`"), "{e}");
        // Without a protocol the stored spec has no `protocol` key (older hashes unchanged).
        let plain = write(d.path(), "d.toml", BASE);
        let spec = &super::super::load(&plain).unwrap().points[0].spec;
        assert!(spec.to_json().get("protocol").is_none());
        assert!(spec.to_json()["folds"].get("split").is_none());
    }
}

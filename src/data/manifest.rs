//! `manifest.toml`: what made a dataset, its mat, its motions and its participants.

use super::{DataError, MatGeometry, MAX_ARRAY_BYTES, MAX_FRAMES, MAX_MANIFEST_BYTES};
use crate::core::ParamError;
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const FORMAT_VERSION: u32 = 1;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    /// Network-design participants (2–8 in the paper).
    Design,
    /// Cross-validation participants (9–18 in the paper).
    Cv,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticipantInfo {
    pub id: u32,
    pub role: Role,
    /// "M" or "F".
    pub sex: String,
    pub height_m: f64,
    pub weight_kg: f64,
    /// Number of frames in `p<ID>.npz`.
    pub frames: usize,
    /// sha256 of `p<ID>.npz`, so that the manifest's hash covers the data.
    #[serde(default)]
    pub sha256: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionInfo {
    pub id: u8,
    pub name: String,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format_version: u32,
    /// e.g. "bedpose-sim 0.1.0" or "bedpose import-original 0.1.0".
    pub generator: String,
    /// Free text: the preset, or the source folder of an import.
    #[serde(default)]
    pub source: String,
    #[serde(default)]
    pub seed: Option<u64>,
    pub mat: MatGeometry,
    pub motions: Vec<MotionInfo>,
    pub participants: Vec<ParticipantInfo>,
    /// The generator's parameters (the simulator's whole TOML section), or import details.
    #[serde(default)]
    pub params: toml::Table,
}

impl Manifest {
    /// Read and check `dir/manifest.toml` (at most [`MAX_MANIFEST_BYTES`]). A dataset that an
    /// interrupted [`Dataset::write`](super::Dataset::write) moved aside (leaving `dir` missing)
    /// is put back first.
    pub fn read(dir: &Path) -> Result<Self, DataError> {
        super::npz::recover_interrupted_write(dir);
        let path = dir.join("manifest.toml");
        if !path.exists() {
            return Err(DataError::NotADataset {
                path: dir.to_path_buf(),
            });
        }
        let io = |source| DataError::Io {
            path: path.clone(),
            source,
        };
        let file = crate::core::fs::open_regular(&path).map_err(io)?;
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(
            &mut std::io::Read::take(file, MAX_MANIFEST_BYTES + 1),
            &mut bytes,
        )
        .map_err(io)?;
        if bytes.len() as u64 > MAX_MANIFEST_BYTES {
            return Err(DataError::Manifest {
                path,
                msg: format!(
                    "larger than the maximum of {MAX_MANIFEST_BYTES} bytes (`MAX_MANIFEST_BYTES`)"
                ),
            });
        }
        let text = String::from_utf8(bytes).map_err(|_| DataError::Manifest {
            path: path.clone(),
            msg: "not UTF-8 text".into(),
        })?;
        let m: Manifest = toml::from_str(&text).map_err(|e| DataError::Manifest {
            path: path.clone(),
            msg: e.to_string(),
        })?;
        m.validate().map_err(|e| DataError::Manifest {
            path,
            msg: e.to_string(),
        })?;
        Ok(m)
    }

    /// Check the manifest; the error names the key (`mat.rows`, `participants.9.weight_kg`).
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.format_version != FORMAT_VERSION {
            return Err(ParamError::new(
                "format_version",
                format!(
                    "{} is not supported (expected {})",
                    self.format_version, FORMAT_VERSION
                ),
            ));
        }
        self.mat
            .validate()
            .map_err(|e| ParamError::new(format!("mat.{}", e.key), e.reason))?;
        if let Some(d) = self.label_table().and_then(|t| t.get("dims")) {
            if !matches!(d, toml::Value::Integer(2 | 3)) {
                return Err(ParamError::new(
                    "params.labels.dims",
                    format!("{d} is not 2 or 3"),
                ));
            }
        }
        let mut seen = std::collections::BTreeSet::new();
        for p in &self.participants {
            let key = |k: &str| format!("participants.{}.{k}", p.id);
            if !seen.insert(p.id) {
                return Err(ParamError::new(key("id"), "listed twice"));
            }
            if !(p.height_m.is_finite() && p.height_m > 0.0) {
                return Err(ParamError::new(key("height_m"), "must be positive"));
            }
            if !(p.weight_kg.is_finite() && p.weight_kg > 0.0) {
                return Err(ParamError::new(key("weight_kg"), "must be positive"));
            }
            if p.frames > MAX_FRAMES {
                return Err(ParamError::new(
                    key("frames"),
                    format!(
                        "{} exceeds the maximum of {MAX_FRAMES} frames (`MAX_FRAMES`)",
                        p.frames
                    ),
                ));
            }
            // The pressure array, N × rows × cols float32, must stay within MAX_ARRAY_BYTES.
            let bytes = self
                .mat
                .taxels()
                .and_then(|t| t.checked_mul(p.frames))
                .and_then(|n| n.checked_mul(4))
                .map(|b| b as u64);
            if bytes.is_none_or(|b| b > MAX_ARRAY_BYTES) {
                return Err(ParamError::new(
                    key("frames"),
                    format!(
                        "{} frames of {}×{} float32 taxels exceed the maximum of \
                         {MAX_ARRAY_BYTES} bytes per array (`MAX_ARRAY_BYTES`)",
                        p.frames, self.mat.rows, self.mat.cols
                    ),
                ));
            }
            if !p.sha256.is_empty() && !is_sha256_hex(&p.sha256) {
                return Err(ParamError::new(
                    key("sha256"),
                    format!("`{}` is not 64 lowercase hex digits", p.sha256),
                ));
            }
        }
        Ok(())
    }

    /// How many coordinates of the markers are labels: 3 (the default: the simulator and the
    /// paper's recording), or 2 when `[params.labels] dims = 2` says that the labels lie in the
    /// mat plane (z = 0, an imported 2D dataset): then every error is computed in x and y only.
    pub fn label_dims(&self) -> usize {
        match self.label_table().and_then(|t| t.get("dims")) {
            Some(toml::Value::Integer(2)) => 2,
            _ => 3,
        }
    }
    /// The name and version of the joint map the labels came through (`[params.labels]
    /// joint_map`), `None` for the simulator's and the paper's own markers.
    pub fn joint_map(&self) -> Option<&str> {
        self.label_table()
            .and_then(|t| t.get("joint_map"))
            .and_then(|v| v.as_str())
    }
    fn label_table(&self) -> Option<&toml::Table> {
        self.params.get("labels").and_then(|v| v.as_table())
    }

    pub fn participant(&self, id: u32) -> Option<&ParticipantInfo> {
        self.participants.iter().find(|p| p.id == id)
    }
    pub fn ids_with_role(&self, role: Role) -> Vec<u32> {
        self.participants
            .iter()
            .filter(|p| p.role == role)
            .map(|p| p.id)
            .collect()
    }
    pub fn motion_name(&self, id: u8) -> &str {
        self.motions
            .iter()
            .find(|m| m.id == id)
            .map(|m| m.name.as_str())
            .unwrap_or("unknown")
    }
    /// Content hash of the dataset: sha256 of the canonical manifest (which holds each file's sha256).
    pub fn content_hash(&self) -> String {
        use sha2::{Digest, Sha256};
        let text = toml::to_string(self).unwrap_or_default();
        hex::encode(Sha256::digest(text.as_bytes()))
    }
}

/// 64 lowercase hex digits.
pub(crate) fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64 && s.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_problem() {
        let info = |id| ParticipantInfo {
            id,
            role: Role::Design,
            sex: "M".into(),
            height_m: 1.7,
            weight_kg: 70.0,
            frames: 1,
            sha256: String::new(),
        };
        let mut m = Manifest {
            format_version: FORMAT_VERSION,
            generator: "t".into(),
            source: String::new(),
            seed: None,
            mat: MatGeometry::paper(),
            motions: vec![],
            participants: vec![info(2), info(3)],
            params: toml::Table::new(),
        };
        m.validate().unwrap();
        assert_eq!(m.ids_with_role(Role::Design), vec![2, 3]);
        assert_eq!(m.motion_name(4), "unknown");
        let h = m.content_hash();
        m.participants[1].sha256 = "x".into();
        assert_ne!(h, m.content_hash());
        m.participants[1].id = 2;
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("listed twice"));
        m.participants[1].id = 3;
        m.participants[1].weight_kg = -1.0;
        assert!(m.validate().unwrap_err().to_string().contains("weight_kg"));
        m.participants[1].weight_kg = 70.0;
        m.format_version = 9;
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("format_version"));
        m.format_version = FORMAT_VERSION;
        m.mat.rows = 0;
        assert!(m.validate().unwrap_err().to_string().contains("`mat."));
        m.mat.rows = 64;
        m.participants[1].sha256 = String::new();
        m.validate().unwrap();
        assert_eq!((m.label_dims(), m.joint_map()), (3, None));
        let labels: toml::Table = toml::from_str("dims = 2\njoint_map = \"m/v1\"").unwrap();
        m.params.insert("labels".into(), toml::Value::Table(labels));
        assert_eq!((m.label_dims(), m.joint_map()), (2, Some("m/v1")));
        m.validate().unwrap();
        let labels: toml::Table = toml::from_str("dims = 4").unwrap();
        m.params.insert("labels".into(), toml::Value::Table(labels));
        assert!(m
            .validate()
            .unwrap_err()
            .to_string()
            .contains("params.labels.dims"));
    }
}

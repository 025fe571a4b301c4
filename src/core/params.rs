//! The error of a parameter that fails its check: the key (relative to the table it lives in,
//! e.g. `k`, `pretrain.epochs`, `hog.cell`) and the reason. The spec loader adds the file and
//! the section.

/// A bad parameter value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ParamError {
    pub key: String,
    pub reason: String,
}

impl ParamError {
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            reason: reason.into(),
        }
    }
}

/// Deserialise an optional spec value that may also be written `"none"`: a sweep can then list
/// the default (absent) next to values (`"train.adam_reset_epoch" = ["none", 7]`), and the
/// `"none"` point resolves to the same spec, and the same unit, as leaving the key out.
pub fn none_or<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    use serde::de::Error;
    use serde::Deserialize;
    #[derive(serde::Deserialize)]
    #[serde(untagged)]
    enum NoneOr<T> {
        Value(T),
        Word(String),
    }
    match NoneOr::<T>::deserialize(d)? {
        NoneOr::Value(v) => Ok(Some(v)),
        NoneOr::Word(w) if w == "none" => Ok(None),
        NoneOr::Word(w) => Err(D::Error::custom(format!(
            "\"{w}\" is not a value here (give a value, or \"none\" for the default)"
        ))),
    }
}

#[cfg(test)]
mod tests {
    #[derive(serde::Deserialize, Debug, PartialEq)]
    struct T {
        #[serde(default, deserialize_with = "super::none_or")]
        v: Option<usize>,
    }

    #[test]
    fn none_or_reads_none_values_and_absence_alike() {
        let r = |s: &str| {
            toml::from_str::<T>(s)
                .map(|t| t.v)
                .map_err(|e| e.to_string())
        };
        assert_eq!(r(""), Ok(None));
        assert_eq!(r("v = \"none\""), Ok(None));
        assert_eq!(r("v = 7"), Ok(Some(7)));
        assert!(r("v = \"seven\"")
            .unwrap_err()
            .contains("\"seven\" is not a value here"));
        assert!(r("v = -1").is_err());
    }
}

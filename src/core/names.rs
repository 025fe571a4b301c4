//! "Did you mean …?" for unknown keys, kinds and presets: the closest candidate by Jaro–Winkler
//! similarity, offered only when it is close enough to be a likely typo.

/// Similarity at or above which a candidate is offered (Jaro–Winkler, 0–1).
pub const SUGGEST_SIMILARITY: f64 = 0.75;

/// The closest of `candidates` to `word`, if it is close enough to be a likely typo.
pub fn did_you_mean<'a>(word: &str, candidates: &[&'a str]) -> Option<&'a str> {
    candidates
        .iter()
        .map(|c| (strsim::jaro_winkler(word, c), *c))
        .filter(|(s, _)| *s >= SUGGEST_SIMILARITY)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

/// `" (did you mean `x`?)"` for the closest candidate, or `""`: ready to append to a message.
pub fn suggestion(word: &str, candidates: &[&str]) -> String {
    match did_you_mean(word, candidates) {
        Some(c) => format!(" (did you mean `{c}`?)"),
        None => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suggests_close_names_only() {
        assert_eq!(
            did_you_mean("noize_sd", &["noise_sd", "gain"]),
            Some("noise_sd")
        );
        assert_eq!(did_you_mean("xyzzy", &["noise_sd", "gain"]), None);
        assert_eq!(
            suggestion("papr", &["paper", "tiny"]),
            " (did you mean `paper`?)"
        );
        assert_eq!(suggestion("qqq", &["paper"]), "");
    }
}

//! Exit codes by error type: 2 when the error is bad input from outside (a spec, a dataset, a
//! pickle, a results folder, a flag), 1 when the program failed, 0 on success.
//!
//! Every error type of the library and of the binary implements [`InputClass`], and
//! [`exit_code`] walks an error's chain and asks each error it recognises. The list of
//! recognised types is written once, in [`classify`]; the test at the bottom reads the sources
//! and fails when a `thiserror` type is missing from it, so that a new error type cannot exit 1
//! silently because nobody listed it.

use super::CliError;

/// Whether an error was caused by bad input from outside (exit 2) rather than by a failure of
/// the program while it ran (exit 1).
pub trait InputClass {
    fn is_input(&self) -> bool;
}

/// Types that already say it themselves (an inherent `is_input`).
macro_rules! by_inherent {
    ($($t:ty),* $(,)?) => { $( impl InputClass for $t { fn is_input(&self) -> bool { <$t>::is_input(self) } } )* };
}
by_inherent!(
    CliError,
    bedpose::spec::SpecError,
    bedpose::data::DataError,
    bedpose::data::import_original::ImportError,
    bedpose::sim::SimError,
    bedpose::results::StoreError,
    bedpose::runner::RunnerError,
    bedpose::report::ReportError,
    bedpose::models::ModelError,
    bedpose::models::convnet::PredictError,
);

/// A value that no line of a submit script can carry (a path or a `--slurm-*` flag).
impl InputClass for bedpose::runner::emit::EmitError {
    fn is_input(&self) -> bool {
        true
    }
}

/// Bytes of a pickle file: always outside data.
impl InputClass for bedpose::data::import_original::pickle::PickleError {
    fn is_input(&self) -> bool {
        true
    }
}
/// A key of a spec or of a simulator parameter table.
impl InputClass for bedpose::core::toml_ext::TomlKeyError {
    fn is_input(&self) -> bool {
        true
    }
}
impl InputClass for bedpose::core::ParamError {
    fn is_input(&self) -> bool {
        true
    }
}
/// The machine could not start the threads it was asked for.
impl InputClass for bedpose::core::pool::PoolError {
    fn is_input(&self) -> bool {
        false
    }
}
/// A figure could not be drawn.
impl InputClass for bedpose::report::DrawError {
    fn is_input(&self) -> bool {
        false
    }
}
/// A statistic could not be computed from what was run.
impl InputClass for bedpose::eval::EvalError {
    fn is_input(&self) -> bool {
        false
    }
}
/// A unit failed: bad input where its cause is (a dataset, a model's settings, a stored result,
/// a dataset that changed since it was planned), a failure otherwise.
impl InputClass for bedpose::runner::exec::UnitError {
    fn is_input(&self) -> bool {
        use bedpose::runner::exec::UnitError as U;
        match self {
            U::Model(e) => e.is_input(),
            U::Data(e) => e.is_input(),
            U::Sim { source, .. } => source.is_input(),
            U::Store(e) => e.is_input(),
            U::DatasetChanged { .. } => true,
            _ => false,
        }
    }
}

/// The class of `e` when it is one of the crate's error types.
fn classify(e: &(dyn std::error::Error + 'static)) -> Option<bool> {
    macro_rules! first_of {
        ($($t:ty),* $(,)?) => { $( if let Some(x) = e.downcast_ref::<$t>() { return Some(x.is_input()); } )* };
    }
    first_of!(
        CliError,
        bedpose::spec::SpecError,
        bedpose::data::DataError,
        bedpose::data::import_original::ImportError,
        bedpose::data::import_original::pickle::PickleError,
        bedpose::sim::SimError,
        bedpose::results::StoreError,
        bedpose::runner::RunnerError,
        bedpose::runner::exec::UnitError,
        bedpose::runner::emit::EmitError,
        bedpose::report::ReportError,
        bedpose::report::DrawError,
        bedpose::models::ModelError,
        bedpose::models::convnet::PredictError,
        bedpose::eval::EvalError,
        bedpose::core::toml_ext::TomlKeyError,
        bedpose::core::ParamError,
        bedpose::core::pool::PoolError,
    );
    None
}

/// 2 when any of the crate's errors in the chain is bad input, 1 otherwise (ripgrep's way:
/// decide by type, never by message).
pub fn exit_code(e: &anyhow::Error) -> i32 {
    let input = e.chain().filter_map(classify).any(|input| input);
    if input {
        2
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The names of every `thiserror` type under `src/`, with the file that declares it.
    fn error_types() -> Vec<(String, String)> {
        fn walk(dir: &Path, out: &mut Vec<(String, String)>) {
            for e in std::fs::read_dir(dir).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    walk(&p, out);
                } else if p.extension().is_some_and(|x| x == "rs") {
                    let text = std::fs::read_to_string(&p).unwrap();
                    let lines: Vec<&str> = text.lines().collect();
                    for (i, l) in lines.iter().enumerate() {
                        if !(l.trim_start().starts_with("#[derive(")
                            && l.contains("thiserror::Error"))
                        {
                            continue;
                        }
                        let decl = lines[i + 1..]
                            .iter()
                            .find(|l| l.contains("enum ") || l.contains("struct "))
                            .expect("a type after the derive");
                        let name = decl
                            .split_whitespace()
                            .skip_while(|w| *w != "enum" && *w != "struct")
                            .nth(1)
                            .unwrap()
                            .chars()
                            .take_while(|c| c.is_alphanumeric() || *c == '_')
                            .collect::<String>();
                        out.push((name, p.display().to_string()));
                    }
                }
            }
        }
        let mut out = Vec::new();
        walk(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"), &mut out);
        out
    }

    #[test]
    fn every_error_type_has_an_exit_code() {
        let source = include_str!("errors.rs");
        let listed =
            &source[source.find("fn classify").unwrap()..source.find("pub fn exit_code").unwrap()];
        let types = error_types();
        assert!(types.len() >= 15, "found only {types:?}");
        let missing: Vec<_> = types
            .iter()
            .filter(|(name, _)| {
                !listed.contains(&format!("::{name},")) && !listed.contains(&format!(" {name},"))
            })
            .collect();
        assert!(missing.is_empty(), "error types that `classify` does not list (so they would exit 1 whatever they mean): {missing:?}");
    }

    #[test]
    fn input_errors_exit_2_and_failures_exit_1() {
        let spec = anyhow::Error::new(bedpose::spec::SpecError::key(
            Path::new("x.toml"),
            "model.k",
            "must be ≥ 1",
        ));
        assert_eq!(exit_code(&spec), 2);
        assert_eq!(exit_code(&spec.context("loading the spec")), 2);
        let interrupted = anyhow::Error::new(CliError::Interrupted);
        assert_eq!(exit_code(&interrupted), 1);
        let other = anyhow::anyhow!("something else");
        assert_eq!(exit_code(&other), 1);
        let pickle = anyhow::Error::new(
            bedpose::data::import_original::pickle::PickleError::Truncated {
                pos: 3,
                what: "a string".into(),
            },
        );
        assert_eq!(exit_code(&pickle), 2);
    }
}

//! The library's architecture, checked on its sources.
//!
//! The modules of src/lib.rs form layers, declared bottom first in [`bedpose::LAYERS`]; a module
//! may use only the layers below it. For every `src/<layer>.rs` and `src/<layer>/**.rs`,
//! [`check`] finds each `crate::<name>` reference (in `use` lines, grouped
//! `use crate::{a::X, b}` forms spread over any number of lines, and inline paths such as
//! `crate::runner::foo()`) and reports, with file:line and both layers, each `<name>` that is a
//! layer above the file's own.
//!
//! Not checked: comments (`//`, `///`, `//!`, `/* */`), the insides of string and character
//! literals, and everything from a line `#[cfg(test)]` to the end of a file: unit tests may use
//! higher layers to build their fixtures.
//!
//! Also checked: src/lib.rs declares only the modules of `LAYERS` (never `cli` or `bench`), and
//! no file outside the binary (src/main.rs, src/cli/, src/bench/) uses `clap`. [`check_docs`]
//! keeps comments from pointing at notes that are gone or at issue numbers.

use std::path::Path;

/// The text files under `src/`, as (path relative to the crate root with `/` separators, text),
/// sorted by path; `.rs` files only when `rust_only`.
fn sources(rust_only: bool) -> Vec<(String, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = crate::util::find(&root.join("src"), |p| {
        !rust_only || p.extension().is_some_and(|e| e == "rs")
    });
    files
        .into_iter()
        .filter_map(|p| {
            let text = std::fs::read_to_string(&p).ok()?;
            let rel = p
                .strip_prefix(root)
                .unwrap()
                .components()
                .map(|c| c.as_os_str().to_string_lossy())
                .collect::<Vec<_>>()
                .join("/");
            Some((rel, text))
        })
        .collect()
}

fn is_ident(c: char) -> bool {
    c.is_alphanumeric() || c == '_'
}

/// `text` with every comment and the inside of every string and character literal replaced by
/// spaces; newlines are kept, so line numbers stay those of `text`.
fn code_only(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let blank = |ch: char| if ch == '\n' { '\n' } else { ' ' };
    let mut i = 0;
    while i < c.len() {
        let at = |k: usize| c.get(k).copied().unwrap_or('\0');
        if c[i] == '/' && at(i + 1) == '/' {
            while i < c.len() && c[i] != '\n' {
                out.push(' ');
                i += 1;
            }
        } else if c[i] == '/' && at(i + 1) == '*' {
            // Block comments nest.
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && at(i + 1) == '*' {
                    depth += 1;
                    out.push_str("  ");
                    i += 2;
                } else if c[i] == '*' && at(i + 1) == '/' {
                    depth -= 1;
                    out.push_str("  ");
                    i += 2;
                    if depth == 0 {
                        break;
                    }
                } else {
                    out.push(blank(c[i]));
                    i += 1;
                }
            }
        } else if c[i] == 'r'
            && (i == 0
                || !is_ident(c[i - 1])
                || (c[i - 1] == 'b' && (i == 1 || !is_ident(c[i - 2]))))
            && matches!(at(i + 1), '"' | '#')
            && {
                let mut k = i + 1;
                while at(k) == '#' {
                    k += 1;
                }
                at(k) == '"'
            }
        {
            // Raw string r#"…"#.
            let mut hashes = 0;
            out.push('r');
            i += 1;
            while c[i] == '#' {
                hashes += 1;
                out.push('#');
                i += 1;
            }
            out.push('"');
            i += 1;
            while i < c.len() {
                if c[i] == '"' && (1..=hashes).all(|h| at(i + h) == '#') {
                    out.push('"');
                    out.extend(std::iter::repeat_n('#', hashes));
                    i += 1 + hashes;
                    break;
                }
                out.push(blank(c[i]));
                i += 1;
            }
        } else if c[i] == '"' {
            out.push('"');
            i += 1;
            while i < c.len() && c[i] != '"' {
                if c[i] == '\\' {
                    out.push(' ');
                    i += 1;
                }
                if i < c.len() {
                    out.push(blank(c[i]));
                    i += 1;
                }
            }
            if i < c.len() {
                out.push('"');
                i += 1;
            }
        } else if c[i] == '\'' && (at(i + 1) == '\\' || (at(i + 2) == '\'' && at(i + 1) != '\'')) {
            // A character literal ('x', '\n', '\'', '\u{1F600}'); a lone `'` is a lifetime.
            let mut end = if at(i + 1) == '\\' { i + 3 } else { i + 2 };
            while end < c.len() && c[end] != '\'' && c[end] != '\n' {
                end += 1;
            }
            out.push('\'');
            for _ in i + 1..end.min(c.len()) {
                out.push(' ');
            }
            if end < c.len() && c[end] == '\'' {
                out.push('\'');
                end += 1;
            }
            i = end;
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

/// The code before the first line `#[cfg(test)]` (the unit tests, exempt from the layering).
fn before_tests(code: &str) -> &str {
    let mut at = 0;
    for line in code.split_inclusive('\n') {
        if line.trim() == "#[cfg(test)]" {
            return &code[..at];
        }
        at += line.len();
    }
    code
}

/// The layer (index into `LAYERS`) of a library file `src/<layer>.rs` or `src/<layer>/**.rs`.
fn layer_of(path: &str) -> Option<usize> {
    let rest = path.strip_prefix("src/")?;
    let first = match rest.split_once('/') {
        Some((dir, _)) => dir,
        None => rest.strip_suffix(".rs")?,
    };
    bedpose::LAYERS.iter().position(|l| *l == first)
}

/// The 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at].matches('\n').count() + 1
}

/// Every identifier at `crate::<name>`, with its 1-based line: `crate::a::X`, and each item of
/// `crate::{a::X, b, c::{d, e}}` (a, b and c), over as many lines as the group spans.
fn crate_refs(code: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let ident_at =
        |from: usize| -> String { code[from..].chars().take_while(|&c| is_ident(c)).collect() };
    let skip_ws = |mut j: usize| {
        while let Some(c) = code[j..].chars().next().filter(|c| c.is_whitespace()) {
            j += c.len_utf8();
        }
        j
    };
    for (at, _) in code.match_indices("crate::") {
        if code[..at].chars().next_back().is_some_and(is_ident) {
            continue; // e.g. `mycrate::`
        }
        let j = skip_ws(at + "crate::".len());
        match code[j..].chars().next() {
            Some('{') => {
                let (mut depth, mut want_item, mut k) = (1usize, true, j + 1);
                while let Some(ch) = code[k..].chars().next() {
                    if ch.is_whitespace() {
                        k += ch.len_utf8();
                        continue;
                    }
                    if depth == 1 && want_item && is_ident(ch) {
                        let name = ident_at(k);
                        out.push((line_of(code, k), name.clone()));
                        k += name.len();
                        want_item = false;
                        continue;
                    }
                    match ch {
                        '{' => depth += 1,
                        '}' => {
                            depth -= 1;
                            if depth == 0 {
                                break;
                            }
                        }
                        ',' if depth == 1 => {
                            want_item = true;
                            k += 1;
                            continue;
                        }
                        _ => {}
                    }
                    want_item = false;
                    k += ch.len_utf8();
                }
            }
            Some(c) if is_ident(c) => out.push((line_of(code, j), ident_at(j))),
            _ => {}
        }
    }
    out
}

/// Whether the binary (never the library) owns `path`.
fn in_binary(path: &str) -> bool {
    path == "src/main.rs" || path.starts_with("src/cli/") || path.starts_with("src/bench/")
}

/// The uses of `clap` in `code`, by line: a `clap::` path, `use clap`, `extern crate clap`.
fn clap_uses(code: &str) -> Vec<usize> {
    let mut lines = Vec::new();
    for (at, _) in code.match_indices("clap") {
        let before = &code[..at];
        let after = &code[at + 4..];
        if before.chars().next_back().is_some_and(is_ident)
            || after.chars().next().is_some_and(is_ident)
        {
            continue;
        }
        let prev_word: String = {
            let t = before.trim_end();
            let w: Vec<char> = t.chars().rev().take_while(|&c| is_ident(c)).collect();
            w.into_iter().rev().collect()
        };
        if after.trim_start().starts_with("::") || prev_word == "use" || prev_word == "crate" {
            lines.push(line_of(code, at));
        }
    }
    lines.dedup();
    lines
}

/// The architecture's violations in `files` (path relative to the crate root, text), one line
/// each, naming file:line; empty when there are none.
pub fn check(files: &[(String, String)]) -> Vec<String> {
    let layers = bedpose::LAYERS;
    let mut v = Vec::new();
    for (path, text) in files {
        let src_line = |n: usize| text.lines().nth(n - 1).unwrap_or("").trim().to_string();
        let code = code_only(text);
        // Layers.
        if let Some(own) = layer_of(path) {
            for (line, name) in crate_refs(before_tests(&code)) {
                if let Some(used) = layers.iter().position(|l| *l == name) {
                    if used > own {
                        v.push(format!(
                            "{path}:{line}: layer `{}` uses layer `{}`, which is above it: `{}`",
                            layers[own],
                            layers[used],
                            src_line(line)
                        ));
                    }
                }
            }
        }
        // The library's modules are the layers, and the command line is not among them.
        if path == "src/lib.rs" {
            let mut declared = Vec::new();
            for (n, line) in before_tests(&code).lines().enumerate() {
                let mut t = line.trim();
                if let Some(r) = t.strip_prefix("pub") {
                    t = r.trim_start();
                    if t.starts_with('(') {
                        t = t.split_once(')').map(|x| x.1.trim_start()).unwrap_or(t);
                    }
                }
                let Some(r) = t.strip_prefix("mod ") else {
                    continue;
                };
                let name: String = r
                    .trim_start()
                    .chars()
                    .take_while(|&c| is_ident(c))
                    .collect();
                if name == "cli" || name == "bench" {
                    v.push(format!(
                        "src/lib.rs:{}: the library declares `mod {name}`: the command line and the benchmarks' arguments live in the binary (src/main.rs, src/cli/, src/bench/)",
                        n + 1
                    ));
                } else if !layers.contains(&name.as_str()) {
                    v.push(format!("src/lib.rs:{}: module `{name}` is not a layer of bedpose::LAYERS {layers:?}", n + 1));
                }
                declared.push(name);
            }
            for l in layers {
                if !declared.iter().any(|d| d == l) {
                    v.push(format!("src/lib.rs: bedpose::LAYERS names `{l}`, but src/lib.rs declares no module `{l}`"));
                }
            }
        }
        // clap belongs to the binary.
        if path.starts_with("src/") && !in_binary(path) {
            for line in clap_uses(&code) {
                v.push(format!(
                    "{path}:{line}: uses clap outside the binary (src/main.rs, src/cli/, src/bench/): `{}`",
                    src_line(line)
                ));
            }
        }
    }
    v
}

/// Mentions, anywhere in `files` (comments included), of notes that are gone
/// (`original-method.md`, `simulator.md` other than `docs/simulator.md`, `design.md`,
/// `rust-stack-notes.md`) and of issue numbers (`issue 12`, `Issue #12`, `issues 3`), one line
/// each, naming file:line.
pub fn check_docs(files: &[(String, String)]) -> Vec<String> {
    let mut v = Vec::new();
    for (path, text) in files {
        for (n, line) in text.lines().enumerate() {
            let low = line.to_lowercase();
            let mut found: Vec<String> = Vec::new();
            let boundary = |at: usize| {
                !low[..at]
                    .chars()
                    .next_back()
                    .is_some_and(|c| is_ident(c) || c == '-' || c == '.')
            };
            for note in [
                "original-method.md",
                "simulator.md",
                "design.md",
                "rust-stack-notes.md",
            ] {
                for (at, _) in low.match_indices(note) {
                    if !boundary(at) || (note == "simulator.md" && low[..at].ends_with("docs/")) {
                        continue;
                    }
                    found.push(note.to_string());
                }
            }
            for (at, _) in low.match_indices("issue") {
                if low[..at].chars().next_back().is_some_and(is_ident) {
                    continue;
                }
                let mut rest = &low[at + "issue".len()..];
                rest = rest.strip_prefix('s').unwrap_or(rest).trim_start();
                rest = rest.strip_prefix('#').unwrap_or(rest);
                if rest.chars().next().is_some_and(|c| c.is_ascii_digit()) {
                    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
                    found.push(format!("issue {digits}"));
                }
            }
            found.dedup();
            for f in found {
                let shown: String = line.trim().chars().take(120).collect();
                v.push(format!("{path}:{}: mentions `{f}`: {shown}", n + 1));
            }
        }
    }
    v
}

#[test]
fn no_module_uses_a_layer_above_it() {
    let files = sources(true);
    // The checker must have read the library: every layer has at least one file.
    for l in bedpose::LAYERS {
        assert!(
            files
                .iter()
                .any(|(p, _)| layer_of(p).is_some_and(|i| bedpose::LAYERS[i] == l)),
            "no source file for layer `{l}`"
        );
    }
    assert!(
        files.iter().any(|(p, _)| p == "src/lib.rs"),
        "src/lib.rs not read"
    );
    let refs: usize = files
        .iter()
        .filter(|(p, _)| layer_of(p).is_some())
        .map(|(_, t)| crate_refs(before_tests(&code_only(t))).len())
        .sum();
    assert!(
        refs > 0,
        "no `crate::` reference found: the checker read nothing"
    );
    let v = check(&files);
    assert!(
        v.is_empty(),
        "{} architecture violation(s) in {} files:\n{}",
        v.len(),
        files.len(),
        v.join("\n")
    );
    eprintln!(
        "architecture: {} files under src/, {refs} `crate::` references checked, no violation",
        files.len()
    );
}

#[test]
fn the_checker_reports_each_kind_of_violation() {
    let f = |p: &str, t: &str| (p.to_string(), t.to_string());
    let files = vec![
        f("src/data/x.rs", "use crate::runner::Foo;\n"),
        f(
            "src/features/y.rs",
            "//! A doc comment naming crate::runner is fine.\n\
             use crate::{core::Seed, data::Frames};\n\
             use crate::{\n    data,\n    eval::mpjpe,\n    models::{Model, knn::Knn},\n};\n\
             // use crate::report::Ignored;\n\
             pub fn f() -> String {\n    let _ = \"crate::runner in a string\";\n    crate::report::build(); // crate::spec in a comment\n    String::new()\n}\n\
             #[cfg(test)]\n\
             mod tests {\n    use crate::runner::Fixture;\n}\n",
        ),
        f("src/runner/mod.rs", "use crate::{report, eval::Stats, core};\nuse clap::Parser;\n"),
        f("src/core.rs", "pub fn g() { crate::data::x(); }\n"),
        f("src/cli/run.rs", "use clap::Args;\nuse bedpose::runner;\n"),
        f("src/report/cli_args.rs", "#[derive(clap::Parser)]\nstruct A;\n"),
    ];
    // A lib.rs declaring every layer but `runner`, and two modules that are no layers.
    let mut lib =
        String::from("pub const LAYERS: [&str; 1] = [\"core\"];\npub mod cli;\nmod extra;\n");
    for l in bedpose::LAYERS.iter().filter(|l| **l != "runner") {
        lib.push_str(&format!("pub mod {l};\n"));
    }
    let files = [files, vec![("src/lib.rs".to_string(), lib)]].concat();
    let v = check(&files);
    for line in &v {
        eprintln!("{line}");
    }
    let has = |needle: &str| v.iter().any(|l| l.contains(needle));
    assert!(has("src/data/x.rs:1: layer `data` uses layer `runner`, which is above it: `use crate::runner::Foo;`"), "{v:#?}");
    assert!(has("src/features/y.rs:5: layer `features` uses layer `eval`, which is above it: `eval::mpjpe,`"), "{v:#?}");
    assert!(
        has("src/features/y.rs:6: layer `features` uses layer `models`"),
        "{v:#?}"
    );
    assert!(
        has("src/features/y.rs:11: layer `features` uses layer `report`"),
        "{v:#?}"
    );
    assert!(
        has("src/runner/mod.rs:2: uses clap outside the binary"),
        "{v:#?}"
    );
    assert!(
        has("src/core.rs:1: layer `core` uses layer `data`"),
        "{v:#?}"
    );
    assert!(has("src/report/cli_args.rs:1: uses clap"), "{v:#?}");
    assert!(
        has("src/lib.rs:2: the library declares `mod cli`"),
        "{v:#?}"
    );
    assert!(has("src/lib.rs:3: module `extra` is not a layer"), "{v:#?}");
    assert!(
        has("bedpose::LAYERS names `runner`, but src/lib.rs declares no module `runner`"),
        "{v:#?}"
    );
    assert_eq!(
        v.iter()
            .filter(|l| l.contains("declares no module"))
            .count(),
        1,
        "{v:#?}"
    );
    // Nothing else: not the layers below (`core`, `data`), comments, strings, the
    // `#[cfg(test)]` module, the runner's use of lower layers, or the binary's own clap.
    let layer_hits = v.iter().filter(|l| l.contains(" uses layer ")).count();
    assert_eq!(layer_hits, 5, "{v:#?}");
    assert!(!v.iter().any(|l| l.starts_with("src/cli/")), "{v:#?}");
    assert!(!has("src/runner/mod.rs:1"), "{v:#?}");
    let clap_hits = v.iter().filter(|l| l.contains("uses clap")).count();
    assert_eq!(clap_hits, 2, "{v:#?}");
}

#[test]
fn the_lexer_keeps_lines_and_drops_comments_and_literals() {
    let text = "let a = 'x'; let b = '\\''; fn f<'a>(s: &'a str) {}\n/* crate::runner\n /* nested */ crate::runner */ let c = r#\"crate::runner \"quoted\"\"#;\nlet d = \"a\\\"crate::runner\"; crate::data::x();\n";
    let code = code_only(text);
    assert_eq!(code.lines().count(), text.lines().count());
    assert!(code.contains("fn f<'a>(s: &'a str)"), "{code}");
    assert_eq!(crate_refs(&code), vec![(4, "data".to_string())], "{code}");
    assert_eq!(before_tests("a\n#[cfg(test)]\nb\n"), "a\n");
}

#[test]
fn no_source_mentions_removed_notes_or_issue_numbers() {
    let files = sources(false);
    let v = check_docs(&files);
    assert!(
        v.is_empty(),
        "{} stale reference(s) under src/:\n{}",
        v.len(),
        v.join("\n")
    );
}

#[test]
fn the_docs_checker_reports_each_kind_of_mention() {
    let text = "//! See original-method.md §3.\n\
                /// simulator.md \"Frame\" (not docs/simulator.md, which is fine)\n\
                // docs/simulator.md is fine\n\
                // design.md, rust-stack-notes.md\n\
                // Fixed in Issue #12 and issue 7; issues 3 and 4.\n\
                // A tissue 5 mm thick; no issue here; reissue 9.\n";
    let v = check_docs(&[("src/x.rs".to_string(), text.to_string())]);
    for line in &v {
        eprintln!("{line}");
    }
    let at = |n: usize, what: &str| {
        v.iter()
            .any(|l| l.starts_with(&format!("src/x.rs:{n}: mentions `{what}`")))
    };
    assert!(
        at(1, "original-method.md")
            && at(2, "simulator.md")
            && at(4, "design.md")
            && at(4, "rust-stack-notes.md"),
        "{v:#?}"
    );
    assert!(
        at(5, "issue 12") && at(5, "issue 7") && at(5, "issue 3"),
        "{v:#?}"
    );
    assert_eq!(v.len(), 7, "{v:#?}");
}

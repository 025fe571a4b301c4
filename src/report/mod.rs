//! Tables and figures of the paper (paper §V, Table I and Figs. 6–8; docs/original-code.md
//! §7–§8), rendered from loaded fold results only: nothing here finds, plans or trains. The
//! runner loads the folds and groups them into rows (`input::Collected`); the report renders.
//! - `input`: the rows a report is drawn from;
//! - `tables`: Table I, the paper's findings tested per held-out participant
//!   (`tables::findings`, with `eval::inference`), the paper's t-tests (§7.4), the uncertainty
//!   test (§7.5), the ablation table, as Markdown, LaTeX (booktabs) and CSV;
//! - `figures`: the per-joint error bars (§8.2), the discard (§7.6) and error-threshold (§8.3)
//!   curves, the ablation bars, the pressure map with the estimate and its MC samples (§8.7);
//! - `pressure_map`: the pressure image as a heat map with markers on it;
//! - `build`: the whole `bedpose report` output folder with its README; `paper` and `ablation`:
//!   the two kinds of report, one function per artefact;
//! - `html`: the paper's report as one self-contained browsable page (`index.html`) with a case
//!   browser of the stored test frames.
//!
//! Units: millimetres; pressure in sensor units.

pub mod ablation;
pub mod build;
pub mod figures;
pub mod html;
pub mod input;
pub mod paper;
pub mod pressure_map;
pub mod tables;

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Bad input: a path that does not exist, a spec that does not load, nothing to report.
    #[error("{path}: {msg}")]
    Input { path: PathBuf, msg: String },
    /// A stored result that cannot be read.
    #[error(transparent)]
    Store(#[from] crate::results::StoreError),
    /// Writing an output failed.
    #[error("{path}: {msg}")]
    Write { path: PathBuf, msg: String },
    /// Drawing a figure failed.
    #[error("figure {path}: {msg}")]
    Plot { path: PathBuf, msg: String },
}

/// A figure that could not be drawn: the plotting backend's message. Whoever writes the file
/// turns it into `ReportError::Plot` with the file's path.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct DrawError(pub String);

impl<E: std::error::Error + Send + Sync> From<plotters::drawing::DrawingAreaErrorKind<E>>
    for DrawError
{
    fn from(e: plotters::drawing::DrawingAreaErrorKind<E>) -> Self {
        Self(e.to_string())
    }
}

impl ReportError {
    /// Exit 2 (bad input) or 1 (failed).
    pub fn is_input(&self) -> bool {
        matches!(self, Self::Input { .. } | Self::Store(_))
    }
}

/// DejaVu Sans, the one font every figure uses (registered for plotters' "sans-serif").
pub static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Register the bundled font as "sans-serif" with plotters, once per process. Every drawing
/// function calls this first (pressure_map may call it too: it is idempotent).
pub fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        use plotters::style::FontStyle;
        for style in [
            FontStyle::Normal,
            FontStyle::Bold,
            FontStyle::Italic,
            FontStyle::Oblique,
        ] {
            // The bundled font is valid; an error here would only mean text is not drawn.
            let _ = plotters::style::register_font("sans-serif", style, FONT_BYTES);
        }
    });
}

//! Errors located in a user's input file (spec or scenario): file, line, column, what was
//! found and what is allowed, rendered with source snippets by miette.

use miette::{Diagnostic, NamedSource, SourceSpan};
use std::ops::Range;
use std::path::Path;

/// One input problem, located in its source file.
#[derive(Debug, thiserror::Error, Diagnostic)]
#[error("{file}:{line}:{column}: {message}")]
#[diagnostic(code(cassie::input))]
pub struct LocatedError {
    /// File as given (relative to the workspace root when found through it).
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub message: String,
    /// What was expected / the allowed range.
    #[help]
    pub expected: Option<String>,
    #[source_code]
    src: NamedSource<String>,
    #[label("here")]
    span: SourceSpan,
}

/// All problems found in one or more files (validation reports every error, not just the first).
#[derive(Debug, thiserror::Error, Diagnostic)]
#[error("{} input error(s):\n{}", .errors.len(), render_list(.errors))]
pub struct LocatedErrors {
    #[related]
    pub errors: Vec<LocatedError>,
}

fn render_list(errors: &[LocatedError]) -> String {
    errors
        .iter()
        .map(|e| match &e.expected {
            Some(x) => format!("  {e} (expected {x})"),
            None => format!("  {e}"),
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Source text of an input file with its display name; creates located errors.
#[derive(Debug, Clone)]
pub struct SourceFile {
    pub name: String,
    pub text: String,
}

impl SourceFile {
    pub fn read(path: &Path, display_name: &str) -> Result<Self, LocatedErrors> {
        match std::fs::read_to_string(path) {
            Ok(text) => Ok(Self {
                name: display_name.to_string(),
                text,
            }),
            Err(e) => Err(LocatedErrors {
                errors: vec![
                    SourceFile {
                        name: display_name.to_string(),
                        text: String::new(),
                    }
                    .error(0..0, format!("cannot read file: {e}"), None),
                ],
            }),
        }
    }

    pub fn error(
        &self,
        span: Range<usize>,
        message: String,
        expected: Option<String>,
    ) -> LocatedError {
        let start = span.start.min(self.text.len());
        let end = span.end.clamp(start, self.text.len());
        let before = &self.text[..start];
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        LocatedError {
            file: self.name.clone(),
            line,
            column,
            message,
            expected,
            src: NamedSource::new(self.name.clone(), self.text.clone()),
            span: (start, end - start).into(),
        }
    }
}

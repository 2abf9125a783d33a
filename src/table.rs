//! A small reader of comma-separated tables with a header row, that knows the file and
//! line of every cell, so every message can name them.
//!
//! Fields may be wrapped in double quotes (a doubled quote inside stands for one); blank
//! lines are skipped.

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

/// What is wrong with a table file; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: the file is empty; a header row is required")]
    Empty { path: PathBuf },
    #[error("{path}:{line}: {message}")]
    Line {
        path: PathBuf,
        line: usize,
        message: String,
    },
    #[error("{path}: header: {message}")]
    Header { path: PathBuf, message: String },
}

/// Text from a file as a message shows it: control characters escaped, at most 60
/// characters shown (a message stays one short line whatever the file holds).
pub fn shown(text: &str) -> String {
    clipped(text, 60)
}

/// `text` with control characters escaped, cut once `max` characters are shown (the
/// escapes counted).
pub fn clipped(text: &str, max: usize) -> String {
    let mut out = String::new();
    let mut shown = 0;
    for c in text.chars() {
        let piece: String = if c.is_control() {
            c.escape_default().collect()
        } else {
            c.to_string()
        };
        shown += piece.chars().count();
        if shown > max {
            out.push_str("...");
            break;
        }
        out.push_str(&piece);
    }
    out
}

/// Names from a file's header as a message lists them: each `shown`, as many as fit in
/// about 300 characters, then how many more.
pub fn listed(names: &[String]) -> String {
    let mut out = String::new();
    for (i, n) in names.iter().enumerate() {
        let n = shown(n);
        if i > 0 && out.len() + n.len() > 300 {
            out.push_str(&format!(", ... ({} more)", names.len() - i));
            break;
        }
        if i > 0 {
            out.push_str(", ");
        }
        out.push_str(&n);
    }
    out
}

/// Splits one line into fields, unquoting. `None` on an unterminated quote.
pub(crate) fn split_fields(line: &str, out: &mut Vec<String>) -> Option<()> {
    out.clear();
    let mut chars = line.chars().peekable();
    loop {
        let mut field = String::new();
        while chars.peek() == Some(&' ') {
            chars.next();
        }
        if chars.peek() == Some(&'"') {
            chars.next();
            loop {
                match chars.next() {
                    Some('"') if chars.peek() == Some(&'"') => {
                        chars.next();
                        field.push('"');
                    }
                    Some('"') => break,
                    Some(c) => field.push(c),
                    None => return None,
                }
            }
            while let Some(&c) = chars.peek() {
                if c == ',' {
                    break;
                }
                chars.next();
            }
        } else {
            while let Some(&c) = chars.peek() {
                if c == ',' {
                    break;
                }
                field.push(c);
                chars.next();
            }
        }
        out.push(field.trim().to_string());
        if chars.next().is_none() {
            return Some(());
        }
    }
}

/// A table being read row by row.
pub struct TableReader {
    path: PathBuf,
    lines: std::io::Lines<Box<dyn BufRead + Send>>,
    line: usize,
    header: Vec<String>,
    fields: Vec<String>,
}

impl TableReader {
    /// Opens `path` and reads its header row.
    pub fn open(path: &Path) -> Result<Self, TableError> {
        let file = File::open(path).map_err(|source| TableError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_reader(path, Box::new(BufReader::new(file)))
    }

    /// Reads a table from `input`; `path` names it in messages.
    pub fn from_reader(path: &Path, input: Box<dyn BufRead + Send>) -> Result<Self, TableError> {
        let mut reader = TableReader {
            path: path.to_owned(),
            lines: input.lines(),
            line: 0,
            header: Vec::new(),
            fields: Vec::new(),
        };
        if !reader.next_row()? {
            return Err(TableError::Empty {
                path: path.to_owned(),
            });
        }
        reader.header = std::mem::take(&mut reader.fields);
        if let Some(first) = reader.header.first_mut() {
            // A byte-order mark from spreadsheet exports.
            *first = first.trim_start_matches('\u{feff}').to_string();
        }
        Ok(reader)
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn header(&self) -> &[String] {
        &self.header
    }

    /// 1-based line number of the current row.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The fields of the current row.
    pub fn fields(&self) -> &[String] {
        &self.fields
    }

    /// Reads the next non-blank row; `false` at the end.
    pub fn next_row(&mut self) -> Result<bool, TableError> {
        loop {
            let Some(text) = self.lines.next() else {
                return Ok(false);
            };
            self.line += 1;
            let text = text.map_err(|e| self.line_error(format!("cannot read: {e}")))?;
            if text.trim().is_empty() {
                continue;
            }
            if split_fields(&text, &mut self.fields).is_none() {
                return Err(self.line_error("a quoted field is not closed".into()));
            }
            if !self.header.is_empty() && self.fields.len() != self.header.len() {
                let hint = if self.fields.len() > self.header.len() {
                    "; a decimal comma? numbers take a decimal point (1.5, not 1,5)"
                } else {
                    ""
                };
                return Err(self.line_error(format!(
                    "{} fields, but the header has {} columns{hint}",
                    self.fields.len(),
                    self.header.len()
                )));
            }
            return Ok(true);
        }
    }

    /// An error at the current line.
    pub(crate) fn line_error(&self, message: String) -> TableError {
        TableError::Line {
            path: self.path.clone(),
            line: self.line,
            message,
        }
    }

    /// An error about the header.
    pub fn header_error(&self, message: String) -> TableError {
        TableError::Header {
            path: self.path.clone(),
            message,
        }
    }

    /// Index of column `name`, if present. A repeated column name is an error.
    pub fn column(&self, name: &str) -> Result<Option<usize>, TableError> {
        let mut found = self.header.iter().enumerate().filter(|(_, h)| *h == name);
        let first = found.next().map(|(i, _)| i);
        if found.next().is_some() {
            return Err(
                self.header_error(format!("column `{}` appears more than once", shown(name)))
            );
        }
        Ok(first)
    }

    /// Index of a required column.
    pub fn required_column(&self, name: &str) -> Result<usize, TableError> {
        self.column(name)?.ok_or_else(|| {
            self.header_error(format!(
                "required column `{name}` is missing (found: {}){}",
                listed(&self.header),
                self.header_hint()
            ))
        })
    }

    /// What a header that is not ours probably is (docs/operating-mistakes.md).
    fn header_hint(&self) -> &'static str {
        let first = self.header.first().map(String::as_str).unwrap_or("");
        if first.trim_matches('"') == "TOA5" {
            "; this is a Campbell Scientific TOA5 file: import it with `inclino import --format toa5 --map ...`"
        } else if self.header.len() == 1 && first.contains(';') {
            "; the file is separated by `;`: inclino reads comma-separated values with a decimal point"
        } else if self.header.len() == 1 && first.contains('\t') {
            "; the file is separated by tabs: inclino reads comma-separated values"
        } else {
            ""
        }
    }

    /// Refuses any column not in `known` (columns prefixed `x_` are always allowed).
    pub fn refuse_unknown_columns(&self, known: &[&str]) -> Result<(), TableError> {
        for h in &self.header {
            if !h.starts_with("x_") && !known.contains(&h.as_str()) {
                return Err(self.header_error(format!(
                    "unknown column `{}` (known: {}; prefix a column with `x_` to carry it along unread){}",
                    shown(h),
                    known.join(", "),
                    self.header_hint()
                )));
            }
        }
        Ok(())
    }

    /// A number that must be present and finite, in column `col`.
    pub fn number(&self, col: usize) -> Result<f64, TableError> {
        let text = &self.fields[col];
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.cell_error(col, "is not a finite number")),
        }
    }

    /// A sensor reading: a number, or `None` when empty, NaN or infinite (a failed reading,
    /// not a file error). Text that is no number at all is an error.
    pub fn reading(&self, col: usize) -> Result<Option<f64>, TableError> {
        let text = &self.fields[col];
        if text.is_empty() {
            return Ok(None);
        }
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(Some(v)),
            Ok(_) => Ok(None),
            Err(_) => Err(self.cell_error(
                col,
                "is not a number (leave it empty or write NaN for a failed reading)",
            )),
        }
    }

    /// An error naming the current line, the column and the cell's text.
    pub fn cell_error(&self, col: usize, what: &str) -> TableError {
        let text = &self.fields[col];
        let hint = if parse_timestamp(text.trim_matches('"')).is_some()
            || parse_timestamp(text.replace('T', " ").trim_end_matches('Z')).is_some()
        {
            "; a date and time: t_s is seconds (Unix time, or since any start), not a calendar time"
        } else {
            ""
        };
        self.line_error(format!(
            "column `{}`: `{}` {what}{hint}",
            shown(&self.header[col]),
            shown(text)
        ))
    }
}

/// `YYYY-MM-DD HH:MM:SS[.fff]` as Unix seconds, the clock taken as UTC.
pub fn parse_timestamp(text: &str) -> Option<f64> {
    let format = time::macros::format_description!(
        "[year]-[month]-[day] [hour]:[minute]:[second][optional [.[subsecond]]]"
    );
    let t = time::PrimitiveDateTime::parse(text, format).ok()?;
    let t = t.assume_utc();
    Some(t.unix_timestamp() as f64 + f64::from(t.nanosecond()) * 1e-9)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_from_a_file_is_shown_short_and_escaped() {
        assert_eq!(shown("a1"), "a1");
        assert_eq!(shown("a\u{0}b"), "a\\u{0}b");
        let long = "\u{0}".repeat(1000);
        assert!(shown(&long).len() <= 63, "{}", shown(&long));
        let names: Vec<String> = (0..500)
            .map(|i| format!("{}{i}", "\u{1e}".repeat(50)))
            .collect();
        let list = listed(&names);
        assert!(list.len() < 400, "{}", list.len());
        assert!(list.ends_with(" more)"), "{list}");
    }

    #[test]
    fn splits_quoted_fields() {
        let mut out = Vec::new();
        split_fields(r#"1, "a,b" ,"say ""hi""",,x"#, &mut out).unwrap();
        assert_eq!(out, vec!["1", "a,b", r#"say "hi""#, "", "x"]);
        assert!(split_fields(r#""open"#, &mut out).is_none());
    }
}

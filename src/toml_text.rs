//! TOML errors as one message, with the line and column of the key they are about.

/// A TOML parse error as one message: `line L, column C: what`.
pub(crate) fn describe_toml_error(text: &str, e: &toml::de::Error) -> String {
    // One short line whatever the text holds (a key's name is quoted in the message).
    let what = crate::table::clipped(e.message().trim(), 300);
    match e.span() {
        Some(span) => {
            let (line, column) = line_column(text, span.start);
            format!("line {line}, column {column}: {what}")
        }
        None => what,
    }
}

/// The line (from 1) of byte `offset` of `text`.
pub(crate) fn line_of(text: &str, offset: usize) -> usize {
    line_column(text, offset).0
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
    (line, column)
}

/// The key whose value starts at `offset` (`key = value`), or the key at `offset` itself.
pub(crate) fn key_at(text: &str, offset: usize) -> Option<String> {
    let offset = offset.min(text.len());
    let is_key = |c: char| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.';
    let after: String = text[offset..].chars().take_while(|c| is_key(*c)).collect();
    let before = text[..offset].trim_end();
    if let Some(b) = before.strip_suffix('=') {
        let b = b.trim_end();
        let start = b
            .char_indices()
            .rev()
            .take_while(|(_, c)| is_key(*c))
            .last()
            .map(|(i, _)| i)?;
        return Some(b[start..].to_string());
    }
    (!after.is_empty()).then_some(after)
}

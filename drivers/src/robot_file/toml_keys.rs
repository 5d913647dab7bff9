//! Where a key is in a TOML text: the dotted path of the key at a byte offset (for toml's parse
//! errors, which carry a span) and the line of a dotted path (for validation errors, which carry
//! a key). A line scanner over the subset the robot files use: `[table]`, `[[array]]` headers
//! (indexed from 0 per array) and `key = value` lines; anything else is not a key line.

use std::collections::HashMap;
use std::ops::Range;

/// A line that names a key: a table header or a `key = value` line.
#[derive(Debug)]
struct KeyLine {
    /// 1-based.
    line: usize,
    /// Byte range of the line in the text.
    bytes: Range<usize>,
    /// Dotted path, `servo[3].id`, `models.DM4310`.
    path: String,
    /// A `[table]` or `[[array]]` header.
    header: bool,
}

fn unquote(key: &str) -> String {
    key.split('.')
        .map(|part| part.trim().trim_matches('"').trim_matches('\''))
        .collect::<Vec<_>>()
        .join(".")
}

fn key_lines(text: &str) -> Vec<KeyLine> {
    let mut out = Vec::new();
    let mut table = String::new();
    let mut array_counts: HashMap<String, usize> = HashMap::new();
    let mut offset = 0;
    for (i, raw) in text.split_inclusive('\n').enumerate() {
        let bytes = offset..offset + raw.len();
        offset += raw.len();
        let line = raw.trim();
        let (path, header) = if let Some(rest) = line.strip_prefix("[[") {
            let name = unquote(rest.split("]]").next().unwrap_or_default());
            let n = array_counts.entry(name.clone()).or_insert(0);
            table = format!("{name}[{n}]");
            *n += 1;
            (table.clone(), true)
        } else if let Some(rest) = line.strip_prefix('[') {
            table = unquote(rest.split(']').next().unwrap_or_default());
            (table.clone(), true)
        } else if line.starts_with('#') {
            continue;
        } else if let Some((key, _)) = line.split_once('=') {
            let key = unquote(key);
            if table.is_empty() {
                (key, false)
            } else {
                (format!("{table}.{key}"), false)
            }
        } else {
            continue;
        };
        out.push(KeyLine {
            line: i + 1,
            bytes,
            path,
            header,
        });
    }
    out
}

/// The key path and line of a parse error: the key line the span starts on (or the last one
/// before it), with the field of a "missing field `x`" message appended to a table's path.
pub(super) fn locate_parse_error(
    text: &str,
    span: Option<Range<usize>>,
    message: &str,
) -> (Option<String>, Option<usize>) {
    let lines = key_lines(text);
    let missing = message
        .strip_prefix("missing field `")
        .and_then(|rest| rest.split('`').next());
    let Some(span) = span else {
        return (missing.map(str::to_owned), None);
    };
    // A span that covers a whole table (a missing field) starts on its header or on the line
    // after it; one on a key starts on that key's line.
    let hit = lines
        .iter()
        .find(|k| k.bytes.contains(&span.start))
        .or_else(|| lines.iter().rev().find(|k| k.bytes.start <= span.start));
    match (hit, missing) {
        (Some(k), Some(field)) => match table_of(&lines, k) {
            // The table the line belongs to, then the missing field.
            Some(table) => (Some(format!("{}.{field}", table.path)), Some(table.line)),
            None => (Some(field.to_owned()), None),
        },
        (Some(k), None) => (Some(k.path.clone()), Some(k.line)),
        (None, Some(field)) => (Some(field.to_owned()), None),
        (None, None) => (None, None),
    }
}

/// The header of the table a key line belongs to: itself for a header, the last header before
/// it otherwise (none: the top level).
fn table_of<'a>(lines: &'a [KeyLine], at: &KeyLine) -> Option<&'a KeyLine> {
    lines
        .iter()
        .rev()
        .filter(|k| k.line <= at.line)
        .find(|k| k.header)
}

/// The 1-based line of `key`, or of its closest enclosing table when the key itself is not
/// written (e.g. a missing field).
pub(super) fn line_of_key(text: &str, key: &str) -> Option<usize> {
    let lines = key_lines(text);
    let mut key = key;
    loop {
        if let Some(k) = lines.iter().find(|k| k.path == key) {
            return Some(k.line);
        }
        let cut = key.rfind(['.', '['])?;
        key = &key[..cut];
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const TEXT: &str = "# comment\nrobot = \"x\"\n\n[buses]\ncan0 = \"leg\"\n\n[models.DM4310]\np_max_rad = 12.5\n\n[[motor]]\njoint = \"a\"\nid = 1\n\n[[motor]]\njoint = \"b\"\nid = 2\n";

    #[test]
    fn paths_of_keys_and_headers() {
        let paths: Vec<_> = key_lines(TEXT).into_iter().map(|k| k.path).collect();
        assert_eq!(
            paths,
            [
                "robot",
                "buses",
                "buses.can0",
                "models.DM4310",
                "models.DM4310.p_max_rad",
                "motor[0]",
                "motor[0].joint",
                "motor[0].id",
                "motor[1]",
                "motor[1].joint",
                "motor[1].id",
            ]
        );
    }

    #[test]
    fn lines_of_keys_fall_back_to_the_table() {
        assert_eq!(line_of_key(TEXT, "motor[1].id"), Some(16));
        assert_eq!(line_of_key(TEXT, "motor[1].kp"), Some(14));
        assert_eq!(line_of_key(TEXT, "models.DM4310.t_max_nm"), Some(7));
        assert_eq!(line_of_key(TEXT, "nothing"), None);
    }

    #[test]
    fn a_span_on_a_value_names_its_key() {
        let at = TEXT.find("id = 2").unwrap() + 5;
        assert_eq!(
            locate_parse_error(TEXT, Some(at..at + 1), "invalid type"),
            (Some("motor[1].id".into()), Some(16))
        );
        let header = TEXT.rfind("[[motor]]").unwrap();
        assert_eq!(
            locate_parse_error(TEXT, Some(header..TEXT.len()), "missing field `kp`"),
            (Some("motor[1].kp".into()), Some(14))
        );
    }
}

//! Where a configuration error is: file, line, column, key — and what to do about it.

use super::*;

/// A configuration error with its place in the file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    pub file: PathBuf,
    /// 1-based; 0 when the error has no place (an unreadable file).
    pub line: usize,
    pub column: usize,
    pub key: String,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 {
            write!(f, "{}: {}", self.file.display(), self.message)
        } else if self.key.is_empty() {
            write!(
                f,
                "{}:{}:{}: {}",
                self.file.display(),
                self.line,
                self.column,
                self.message
            )
        } else {
            write!(
                f,
                "{}:{}:{}: `{}`: {}",
                self.file.display(),
                self.line,
                self.column,
                self.key,
                self.message
            )
        }
    }
}

impl std::error::Error for ConfigError {}

/// 1-based line and column (in characters) of a byte offset.
pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let mut o = offset;
    while !text.is_char_boundary(o) {
        o -= 1;
    }
    let before = &text[..o];
    let line = before.matches('\n').count() + 1;
    let start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    (line, before[start..].chars().count() + 1)
}

/// Byte offset of a `[table]` header, for errors about a key that is missing from it.
pub(super) fn table_offset(text: &str, table: &str) -> Option<usize> {
    let mut off = 0;
    for line in text.split_inclusive('\n') {
        let t = line.trim();
        if let Some(rest) = t.strip_prefix('[') {
            if let Some(name) = rest.split(']').next() {
                if name.trim() == table {
                    return Some(off + (line.len() - line.trim_start().len()));
                }
            }
        }
        off += line.len();
    }
    None
}

/// The key path toml recorded for an error. toml keeps it private and prints it only when it
/// has no source text to show, so render a copy without the source.
fn toml_key_path(e: &toml::de::Error) -> Option<String> {
    let mut bare = e.clone();
    bare.set_input(None);
    let s = bare.to_string();
    let line = s.lines().rev().find(|l| l.starts_with("in `"))?;
    Some(
        line.trim_start_matches("in `")
            .trim_end_matches('`')
            .to_string(),
    )
}

/// toml's and serde's message, with the fix named where it can be: the closest known key for
/// an unknown one (edit distance, as cargo and clap suggest), the key a "duplicate key" is
/// about (toml's message leaves it out; the span points at it).
fn explain(msg: &str, text: &str, span: Option<std::ops::Range<usize>>) -> String {
    if let Some(unknown) = quoted_field(msg, "unknown field ") {
        let known: Vec<&str> = msg
            .split_once("expected one of ")
            .or_else(|| msg.split_once("expected "))
            .map(|(_, list)| list.split(", ").map(|k| k.trim_matches('`')).collect())
            .unwrap_or_default();
        return match closest_key(&unknown, &known) {
            Some(k) => format!("unknown key `{unknown}`; did you mean `{k}`?"),
            None if known.is_empty() => format!("unknown key `{unknown}`"),
            None => format!(
                "unknown key `{unknown}`; this table takes {}",
                known
                    .iter()
                    .map(|k| format!("`{k}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
    }
    if msg.starts_with("duplicate key") && !msg.contains('`') {
        let key = span
            .and_then(|s| text.get(s.start..))
            .map(|rest| {
                rest.chars()
                    .take_while(|c| c.is_alphanumeric() || *c == '_' || *c == '-')
                    .collect::<String>()
            })
            .filter(|k| !k.is_empty());
        if let Some(k) = key {
            return format!("duplicate key `{k}`: it is set twice; keep one");
        }
    }
    msg.to_string()
}

/// The known key nearest to `unknown`, when near enough to be what was meant: a Damerau
/// edit distance of at most a third of its length (`buad` → `baud`, `poses_max` is not
/// `max_poses`), or the same words in another order.
pub(super) fn closest_key<'a>(unknown: &str, known: &[&'a str]) -> Option<&'a str> {
    let words = |s: &str| {
        let mut w: Vec<String> = s.split('_').map(str::to_lowercase).collect();
        w.sort();
        w
    };
    let lower = unknown.to_lowercase();
    known
        .iter()
        .map(|k| (strsim::damerau_levenshtein(&lower, k), *k))
        .filter(|(d, _)| *d <= (unknown.chars().count() / 3).max(1))
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k)
        .or_else(|| known.iter().copied().find(|k| words(k) == words(unknown)))
}

/// The field a serde "unknown field `x`" / "missing field `x`" message is about.
fn quoted_field(msg: &str, prefix: &str) -> Option<String> {
    let rest = msg.strip_prefix(prefix)?.strip_prefix('`')?;
    Some(rest.split('`').next()?.to_string())
}

impl ConfigError {
    /// An error about `key` found only when the configuration is used (a port already taken),
    /// placed at the key's line in `file` as a parse error would be (line 0 when the file
    /// cannot be read again or does not show the key).
    pub fn at_key(file: &Path, key: &str, message: String) -> ConfigError {
        let text = std::fs::read_to_string(file).unwrap_or_default();
        let (line, column) = find_key(&text, key)
            .map(|o| line_col(&text, o))
            .unwrap_or((0, 0));
        ConfigError {
            file: file.to_path_buf(),
            line,
            column,
            key: key.to_string(),
            message: if line == 0 {
                format!("{key}: {message}")
            } else {
                message
            },
        }
    }
}

/// Byte offset of `key = …` for a dotted path `table.key`, inside that table.
pub(super) fn find_key(text: &str, path: &str) -> Option<usize> {
    let (table, key) = path.rsplit_once('.')?;
    let mut off = 0;
    let mut current = String::new();
    for line in text.split_inclusive('\n') {
        let t = line.trim_start();
        let indent = line.len() - t.len();
        if let Some(rest) = t.strip_prefix('[') {
            current = rest.split(']').next().unwrap_or("").trim().to_string();
        } else if current == table {
            if let Some((k, _)) = t.split_once('=') {
                if k.trim() == key {
                    return Some(off + indent);
                }
            }
        }
        off += line.len();
    }
    None
}

impl ConfigError {
    /// The error at a byte offset of the file's text.
    pub(super) fn at_offset(
        file: &Path,
        text: &str,
        offset: usize,
        key: String,
        message: String,
    ) -> ConfigError {
        let (line, column) = line_col(text, offset);
        ConfigError {
            file: file.to_path_buf(),
            line,
            column,
            key,
            message,
        }
    }
}

/// What the TOML reader refused, with the key it was about (an unknown or missing field is
/// named with its table, a duplicate key by name) and a message that says what to do.
pub(super) fn toml_error(file: &Path, text: &str, e: &toml::de::Error) -> ConfigError {
    let msg = e.message().trim().to_string();
    let mut key = toml_key_path(e).unwrap_or_default();
    if let Some(f) = quoted_field(&msg, "unknown field ") {
        if !key.ends_with(&f) {
            key = if key.is_empty() {
                f
            } else {
                format!("{key}.{f}")
            };
        }
    }
    if let Some(f) = quoted_field(&msg, "missing field ") {
        key = if key.is_empty() {
            f
        } else {
            format!("{key}.{f}")
        };
    }
    let offset = e.span().map(|s| s.start).unwrap_or(0);
    if key.is_empty() && msg.starts_with("duplicate key") {
        key = explain(&msg, text, e.span())
            .split('`')
            .nth(1)
            .unwrap_or_default()
            .to_string();
    }
    let msg = explain(&msg, text, e.span());
    ConfigError::at_offset(file, text, offset, key, msg)
}

//! The module graph of a crate from the text of its `src/**/*.rs`, and its cycles: shared by
//! the core's `tests/module_cycles.rs` and the shells' (the workspace root's), which include
//! this file.
//!
//! Every path that starts with `crate::` or climbs out of its top module with `super::` is an
//! edge from the module of the file (at top-module granularity: `still/window.rs` is `still`)
//! to the top module it names. Comments, strings and character literals are blanked first,
//! so a doc link or a message naming a module is no edge; `use` groups (`crate::{a::X, b}`)
//! give one edge per member. Test code counts too: a test in one module that needs another
//! ties the two together as much as product code does.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .expect("read a source directory")
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|e| e == "rs") {
            out.push(p);
        }
    }
}

/// The module path of a file under `src`: `still/window.rs` → `[still, window]`,
/// `still/mod.rs` → `[still]`, a crate root (`lib.rs`, `main.rs`) → `[]`.
fn module_path(src: &Path, file: &Path) -> Vec<String> {
    let rel = file.strip_prefix(src).expect("file under src");
    let mut parts: Vec<String> = rel
        .iter()
        .map(|c| c.to_string_lossy().into_owned())
        .collect();
    let last = parts.pop().expect("a file name");
    let stem = last.trim_end_matches(".rs");
    if !matches!(stem, "mod" | "lib" | "main") {
        parts.push(stem.to_string());
    }
    parts
}

/// The code of `text` with comments removed and the contents of strings and character
/// literals blanked (lines are kept, so nothing else moves).
pub fn code_only(text: &str) -> String {
    let c: Vec<char> = text.chars().collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    let blank = |ch: char| if ch == '\n' { '\n' } else { ' ' };
    while i < c.len() {
        let next = c.get(i + 1).copied();
        if c[i] == '/' && next == Some('/') {
            while i < c.len() && c[i] != '\n' {
                i += 1;
            }
        } else if c[i] == '/' && next == Some('*') {
            let mut depth = 0;
            while i < c.len() {
                if c[i] == '/' && c.get(i + 1) == Some(&'*') {
                    depth += 1;
                    i += 2;
                } else if c[i] == '*' && c.get(i + 1) == Some(&'/') {
                    depth -= 1;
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
            && (next == Some('"') || next == Some('#'))
            && (i == 0 || !(c[i - 1].is_alphanumeric() || c[i - 1] == '_'))
        {
            // A raw string: r"…", r#"…"#, …
            let mut j = i + 1;
            let mut hashes = 0;
            while c.get(j) == Some(&'#') {
                hashes += 1;
                j += 1;
            }
            if c.get(j) != Some(&'"') {
                out.push(c[i]);
                i += 1;
                continue;
            }
            out.push('"');
            j += 1;
            loop {
                if j >= c.len() {
                    break;
                }
                if c[j] == '"' && (0..hashes).all(|k| c.get(j + 1 + k) == Some(&'#')) {
                    j += 1 + hashes;
                    break;
                }
                out.push(blank(c[j]));
                j += 1;
            }
            out.push('"');
            i = j;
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
            out.push('"');
            i += 1;
        } else if c[i] == '\'' {
            // A character literal ('x', '\n', '\u{7f}') or a lifetime ('a).
            if next == Some('\\') {
                let mut j = i + 2;
                while j < c.len() && c[j] != '\'' {
                    j += 1;
                }
                out.push_str("' '");
                i = j + 1;
            } else if c.get(i + 2) == Some(&'\'') {
                out.push_str("' '");
                i += 3;
            } else {
                out.push('\'');
                i += 1;
            }
        } else {
            out.push(c[i]);
            i += 1;
        }
    }
    out
}

fn is_ident(ch: char) -> bool {
    ch.is_alphanumeric() || ch == '_'
}

/// The identifier starting at `i` (after blanks), and where it ends.
fn ident_at(c: &[char], mut i: usize) -> (String, usize) {
    while i < c.len() && c[i].is_whitespace() {
        i += 1;
    }
    let start = i;
    while i < c.len() && is_ident(c[i]) {
        i += 1;
    }
    (c[start..i].iter().collect(), i)
}

/// The first identifier of each member of the `{ … }` group opening at `c[i]`.
fn group_heads(c: &[char], i: usize) -> Vec<String> {
    let mut heads = Vec::new();
    let mut depth = 0;
    let mut at_member = true;
    let mut j = i;
    while j < c.len() {
        match c[j] {
            '{' => {
                depth += 1;
                at_member = depth == 1;
            }
            '}' => {
                depth -= 1;
                if depth == 0 {
                    break;
                }
            }
            ',' if depth == 1 => at_member = true,
            ch if at_member && depth == 1 && is_ident(ch) => {
                let (id, end) = ident_at(c, j);
                heads.push(id);
                at_member = false;
                j = end;
                continue;
            }
            _ => {}
        }
        j += 1;
    }
    heads
}

/// After `crate::` or a chain of `super::` at `i`: the names the path continues with (one, or
/// the heads of a group).
fn names_after(c: &[char], i: usize) -> Vec<String> {
    let mut j = i;
    while j < c.len() && c[j].is_whitespace() {
        j += 1;
    }
    if c.get(j) == Some(&'{') {
        group_heads(c, j)
    } else {
        let (id, _) = ident_at(c, j);
        if id.is_empty() {
            Vec::new()
        } else {
            vec![id]
        }
    }
}

/// The top modules the code of one file names outside its own top module.
pub fn edges_of(code: &str, file_module: &[String], tops: &BTreeSet<String>) -> BTreeSet<String> {
    let c: Vec<char> = code.chars().collect();
    let mut found = BTreeSet::new();
    // Inline modules (`mod tests { … }`) deepen the path `super::` climbs from.
    let mut inline: Vec<(String, i32)> = Vec::new();
    let mut depth = 0;
    let mut i = 0;
    let word_start = |i: usize| i == 0 || !(is_ident(c[i - 1]) || c[i - 1] == ':');
    while i < c.len() {
        match c[i] {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if inline.last().is_some_and(|(_, d)| *d == depth) {
                    inline.pop();
                }
            }
            _ => {}
        }
        let rest = |s: &str| c[i..].iter().take(s.len()).copied().eq(s.chars());
        if word_start(i) && rest("mod ") {
            let (name, end) = ident_at(&c, i + 4);
            let mut j = end;
            while j < c.len() && c[j].is_whitespace() {
                j += 1;
            }
            if !name.is_empty() && c.get(j) == Some(&'{') {
                inline.push((name, depth));
                depth += 1;
                i = j + 1;
                continue;
            }
        }
        if word_start(i) && rest("crate::") {
            for name in names_after(&c, i + 7) {
                found.insert(name);
            }
            i += 7;
            continue;
        }
        if word_start(i) && rest("super::") {
            let mut k = 0;
            let mut j = i;
            while c[j..].iter().take(7).copied().eq("super::".chars()) {
                k += 1;
                j += 7;
                while j < c.len() && c[j].is_whitespace() {
                    j += 1;
                }
            }
            let mut path: Vec<String> = file_module.to_vec();
            path.extend(inline.iter().map(|(n, _)| n.clone()));
            if k >= path.len() {
                // Climbed to the crate root: the next name is a top module.
                for name in names_after(&c, j) {
                    found.insert(name);
                }
            }
            i = j;
            continue;
        }
        i += 1;
    }
    let own = file_module.first();
    found
        .into_iter()
        .filter(|m| tops.contains(m) && Some(m) != own)
        .collect()
}

/// The module graph of the crate whose sources are under `src`: top module → the top modules
/// it names.
pub fn graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let modules: Vec<(Vec<String>, PathBuf)> = files
        .into_iter()
        .map(|f| (module_path(src, &f), f))
        .collect();
    let tops: BTreeSet<String> = modules
        .iter()
        .filter_map(|(m, _)| m.first().cloned())
        .collect();
    let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (m, f) in &modules {
        let Some(top) = m.first() else { continue };
        let text = std::fs::read_to_string(f).expect("read a source file");
        let edges = edges_of(&code_only(&text), m, &tops);
        g.entry(top.clone()).or_default().extend(edges);
    }
    g
}

/// The cycles of `g` as lines for a failure message: `  a → b → a`.
pub fn describe(cycles: &[Vec<String>]) -> String {
    cycles
        .iter()
        .map(|c| format!("  {}", c.join(" → ")))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every cycle's modules (the strongly connected components with more than one module), each
/// as a closed path through them.
pub fn cycles(g: &BTreeMap<String, BTreeSet<String>>) -> Vec<Vec<String>> {
    let nodes: Vec<&String> = g.keys().collect();
    let reaches = |from: &String, to: &String| {
        let mut seen = BTreeSet::new();
        let mut stack = vec![from];
        while let Some(n) = stack.pop() {
            if n == to {
                return true;
            }
            if seen.insert(n) {
                stack.extend(g.get(n).into_iter().flatten());
            }
        }
        false
    };
    let mut done = BTreeSet::new();
    let mut out = Vec::new();
    for &a in &nodes {
        if done.contains(a) {
            continue;
        }
        let comp: BTreeSet<&String> = nodes
            .iter()
            .copied()
            .filter(|b| reaches(a, b) && reaches(b, a))
            .collect();
        done.extend(comp.iter().copied());
        if comp.len() < 2 {
            continue;
        }
        // A shortest way back to `a` inside the component, by breadth-first search.
        let mut prev: BTreeMap<&String, &String> = BTreeMap::new();
        let mut queue = std::collections::VecDeque::from([a]);
        let mut back = None;
        while let Some(n) = queue.pop_front() {
            for m in g.get(n).into_iter().flatten() {
                if !comp.contains(m) {
                    continue;
                }
                if m == a {
                    back = Some(n);
                    break;
                }
                if !prev.contains_key(m) {
                    prev.insert(m, n);
                    queue.push_back(m);
                }
            }
            if back.is_some() {
                break;
            }
        }
        let mut path = vec![a.clone()];
        let mut n = back.expect("a component has a way back");
        let mut rev = vec![n.clone()];
        while n != a {
            n = prev[n];
            if n != a {
                rev.push(n.clone());
            }
        }
        rev.reverse();
        path.extend(rev);
        path.push(a.clone());
        out.push(path);
    }
    out
}

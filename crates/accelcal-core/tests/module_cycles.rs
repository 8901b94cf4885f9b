//! The core's top modules depend on each other in one direction only: no `use crate::…` or
//! `super::…` path may close a cycle between two of them (`accept` naming `params_doc` and
//! `params_doc` naming `accept`, say). A cycle compiles, but it makes two modules one: neither
//! can be read, tested or moved without the other.
//!
//! The graph is built from the text of `src/**/*.rs` ([`module_graph`], shared with the
//! shells' own check at the workspace root).

// A test of the source text: it reads the core's files, which the core itself may not.
#![allow(clippy::disallowed_methods)]

mod module_graph;

use module_graph::{code_only, cycles, describe, edges_of, graph};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

#[test]
fn the_core_modules_have_no_import_cycle() {
    let g = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    assert!(
        g.len() > 10,
        "the core's modules were not found: {:?}",
        g.keys()
    );
    let found = cycles(&g);
    assert!(
        found.is_empty(),
        "import cycles between the core's modules:\n{}",
        describe(&found)
    );
}

#[test]
fn the_cycle_check_sees_through_groups_and_super_and_not_comments() {
    let set = |xs: &[&str]| {
        xs.iter()
            .map(|s| s.to_string())
            .collect::<BTreeSet<String>>()
    };
    let m = |p: &[&str]| p.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let tops = set(&["a", "b", "c", "d", "e"]);
    let code = code_only(
        "//! See [`crate::e`].\nuse crate::{b::X, c};\nuse super::super::d::Y;\n\
         fn f() { let s = \"crate::e\"; let c = '{'; }\nmod tests { use super::*; }\n",
    );
    let got = edges_of(&code, &m(&["a", "inner"]), &tops);
    assert_eq!(got, set(&["b", "c", "d"]));
    // From a top module's own file, one `super::` is the crate root.
    let got = edges_of(&code_only("use super::b::X;"), &m(&["a"]), &tops);
    assert_eq!(got, set(&["b"]));
    // Inside an inline module, one more `super::` is needed to leave the file's module.
    let code = code_only("mod tests { use super::b; use super::super::c::Z; }");
    assert_eq!(edges_of(&code, &m(&["a"]), &tops), set(&["c"]));
    let g: BTreeMap<String, BTreeSet<String>> = [
        ("a", vec!["b"]),
        ("b", vec!["c"]),
        ("c", vec!["a"]),
        ("d", vec!["a"]),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v.into_iter().map(String::from).collect()))
    .collect();
    assert_eq!(cycles(&g), vec![m(&["a", "b", "c", "a"])]);
}

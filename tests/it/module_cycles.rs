//! The shells' top modules (`src/`) depend on each other in one direction only, as the core's
//! do: no `use crate::…` or `super::…` path may close a cycle between two of them (`config`
//! naming `mqtt`'s table type while `mqtt` reads the configuration, say). A cycle compiles,
//! but it makes the modules one: none of them can be read, tested or moved without the others.
//!
//! The graph is built from the text of `src/**/*.rs` by the same code as the core's check
//! (`crates/accelcal-core/tests/module_graph/`); test code counts too.

#[path = "../../crates/accelcal-core/tests/module_graph/mod.rs"]
mod module_graph;

use module_graph::{cycles, describe, graph};
use std::path::Path;

#[test]
fn the_shell_modules_have_no_import_cycle() {
    let g = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    for m in [
        "config", "io", "publish", "archive", "mqtt", "metrics", "rig", "daemon",
    ] {
        assert!(g.contains_key(m), "module `{m}` not found: {:?}", g.keys());
    }
    let found = cycles(&g);
    assert!(
        found.is_empty(),
        "import cycles between the shells' modules:\n{}",
        describe(&found)
    );
}

/// The pipeline's layers, lowest first (docs/architecture.md "Layers"): a module may name
/// modules of its own layer or lower ones, never a higher one. The way out (`publish`) sits
/// above the device side (`io`) and below every sink that reads it.
const LAYERS: &[&[&str]] = &[
    &["config"],
    &["io"],
    &["publish"],
    &["archive", "metrics"],
    &["mqtt", "rig"],
    &["daemon", "session"],
    &["cmd"],
];

#[test]
fn the_shell_modules_name_no_higher_layer() {
    let g = graph(&Path::new(env!("CARGO_MANIFEST_DIR")).join("src"));
    let layer_of = |m: &str| LAYERS.iter().position(|l| l.contains(&m));
    let mut upward = Vec::new();
    for (m, names) in &g {
        let Some(lm) = layer_of(m) else { continue };
        for n in names {
            if layer_of(n).is_some_and(|ln| ln > lm) {
                upward.push(format!("  {m} → {n}"));
            }
        }
    }
    assert!(
        upward.is_empty(),
        "modules naming a higher layer:\n{}",
        upward.join("\n")
    );
}

/// The check fails on a real cycle: a small crate on disk whose `a` names `b` (through a
/// `use` group, from a file inside `b`'s directory tree of its own) and whose `b` names `a`.
#[test]
fn the_cycle_check_finds_a_cycle_between_files() {
    let dir = tempfile::tempdir().expect("temporary directory");
    let src = dir.path();
    let write = |rel: &str, text: &str| {
        let p = src.join(rel);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).expect("create a module directory");
        }
        std::fs::write(&p, text).expect("write a module file");
    };
    write("lib.rs", "pub mod a;\npub mod b;\npub mod c;\n");
    write("a.rs", "use crate::{b::Thing, c};\n");
    write("b/mod.rs", "mod inner;\n");
    write(
        "b/inner.rs",
        "/// Not [`crate::c`]: a comment.\nuse super::super::a::Other;\n",
    );
    write("c.rs", "const S: &str = \"crate::a\";\n");
    let g = graph(src);
    let found = cycles(&g);
    assert_eq!(found, vec![vec!["a".to_string(), "b".into(), "a".into()]]);
    assert!(describe(&found).contains("a → b → a"));
}

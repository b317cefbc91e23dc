//! The import rule of docs/architecture.md: the library's modules follow the data flow, and a
//! module uses only modules on its own level or below. A `use crate::…` (or a `crate::…` path)
//! that reaches up fails here, naming the file and the module it reached.

use std::path::Path;

/// Each top-level module of `src/` and its level, from the ground up.
const LEVELS: &[(&str, usize)] = &[
    ("allocator", 0),
    ("assets", 0),
    ("provenance", 0),
    ("body", 0),
    ("motion_io", 1),
    ("signals", 2),
    ("layout", 3),
    ("poser", 4),
    ("record", 5),
    ("eval", 6),
    ("live", 7),
    ("app", 8),
    ("bench", 9),
    ("results", 10),
    ("cli", 11),
    ("fuzz_targets", 11),
];

fn level(module: &str) -> Option<usize> {
    LEVELS.iter().find(|(m, _)| *m == module).map(|(_, l)| *l)
}

fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The top-level modules a source file names through `crate::`.
fn crate_paths(text: &str) -> Vec<String> {
    text.match_indices("crate::")
        .map(|(i, _)| {
            text[i + 7..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect()
        })
        .collect()
}

#[test]
fn no_module_imports_one_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut upward = Vec::new();
    for file in &files {
        let rel = file.strip_prefix(&src).unwrap();
        let module = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy()
            .trim_end_matches(".rs")
            .to_owned();
        if matches!(module.as_str(), "lib" | "main") {
            continue;
        }
        let own = level(&module).unwrap_or_else(|| panic!("{}: not in LEVELS", rel.display()));
        let text = std::fs::read_to_string(file).unwrap();
        for used in crate_paths(&text) {
            if let Some(l) = level(&used).filter(|&l| l > own) {
                upward.push(format!(
                    "{} ({module}, level {own}) uses {used} (level {l})",
                    rel.display()
                ));
            }
        }
    }
    upward.sort();
    upward.dedup();
    assert!(
        upward.is_empty(),
        "imports that reach up:\n{}",
        upward.join("\n")
    );
}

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
    ("bounded", 0),
    ("staged", 0),
    ("settings", 0),
    ("motion_io", 1),
    ("signals", 2),
    ("layout", 3),
    ("poser", 4),
    ("record", 5),
    ("eval", 6),
    ("live", 7),
    ("app", 8),
    // the binary's own modules (declared in main.rs, using the library by its name)
    ("bench", 9),
    ("results", 10),
    ("cli", 11),
];

/// The modules of `src/` that are the binary's, not the library's.
const BINARY_MODULES: &[&str] = &["bench", "results", "cli", "main.rs"];

/// The library's source files (those of `src/` outside the binary's modules).
fn library_files() -> Vec<std::path::PathBuf> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.retain(|f| !BINARY_MODULES.iter().any(|m| f.starts_with(src.join(m))));
    files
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

/// The modules a source file names through `prefix` (`crate::`, `crate::poser::`).
fn paths_under(text: &str, prefix: &str) -> Vec<String> {
    text.match_indices(prefix)
        .map(|(i, _)| {
            text[i + prefix.len()..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                .collect()
        })
        .collect()
}

/// Every path through `prefix` in the files under `dir` that names a module of a higher level
/// (`levels`) than the file's own (its first component under `dir`); files named in `top` are
/// the folder's own face and are not checked.
fn upward_imports(dir: &Path, prefix: &str, levels: &[(&str, usize)], top: &[&str]) -> Vec<String> {
    let level = |m: &str| levels.iter().find(|(n, _)| *n == m).map(|(_, l)| *l);
    let mut files = Vec::new();
    rust_files(dir, &mut files);
    let mut upward = Vec::new();
    for file in &files {
        let rel = file.strip_prefix(dir).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        if top.contains(&first.as_ref()) {
            continue;
        }
        let module = first.trim_end_matches(".rs");
        let own = level(module).unwrap_or_else(|| panic!("{}: not in the levels", rel.display()));
        let text = std::fs::read_to_string(file).unwrap();
        for used in paths_under(&text, prefix) {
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
    upward
}

#[test]
fn no_module_imports_one_above_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let upward = upward_imports(&src, "crate::", LEVELS, &["lib.rs", "main.rs"]);
    assert!(
        upward.is_empty(),
        "imports that reach up:\n{}",
        upward.join("\n")
    );
}

/// The poser's rooms and their levels: sampling runs the model, the drivers and training run both.
const POSER_ROOMS: &[(&str, usize)] = &[("model", 0), ("sampling", 1), ("drive", 2), ("train", 2)];

#[test]
fn no_poser_room_imports_one_above_it() {
    let poser = Path::new(env!("CARGO_MANIFEST_DIR")).join("src/poser");
    let upward = upward_imports(&poser, "crate::poser::", POSER_ROOMS, &["mod.rs"]);
    assert!(
        upward.is_empty(),
        "poser rooms reaching up:\n{}",
        upward.join("\n")
    );
}

/// Files of `src/` may have up to this many lines.
const MAX_FILE_LINES: usize = 600;
/// Functions may have up to this many lines.
const MAX_FN_LINES: usize = 120;

/// Each function of a source text: its name and its length in lines, from the `fn` line to the
/// `}` at the same indentation.
fn function_lengths(text: &str) -> Vec<(String, usize)> {
    let lines: Vec<&str> = text.lines().collect();
    let mut out = Vec::new();
    for (i, line) in lines.iter().enumerate() {
        let trimmed = line.trim_start();
        let indent = line.len() - trimmed.len();
        let after = [
            "pub(crate) ",
            "pub(super) ",
            "pub ",
            "unsafe ",
            "const ",
            "async ",
        ]
        .iter()
        .fold(trimmed, |t, p| t.strip_prefix(p).unwrap_or(t));
        let Some(rest) = after.strip_prefix("fn ") else {
            continue;
        };
        if line.trim_end().ends_with(';') {
            continue; // a declaration
        }
        let name: String = rest
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let close = " ".repeat(indent) + "}";
        if let Some(end) = lines[i + 1..].iter().position(|l| *l == close) {
            out.push((name, end + 2));
        }
    }
    out
}

#[test]
fn files_and_functions_stay_short() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut over = Vec::new();
    for file in &files {
        let rel = file
            .strip_prefix(&src)
            .unwrap()
            .to_string_lossy()
            .into_owned();
        let text = std::fs::read_to_string(file).unwrap();
        let lines = text.lines().count();
        if lines > MAX_FILE_LINES {
            over.push(format!("{rel}: {lines} lines (at most {MAX_FILE_LINES})"));
        }
        for (name, n) in function_lengths(&text) {
            if n > MAX_FN_LINES {
                over.push(format!(
                    "{rel}: fn {name}, {n} lines (at most {MAX_FN_LINES})"
                ));
            }
        }
    }
    assert!(over.is_empty(), "too long:\n{}", over.join("\n"));
}

/// Whether a comment's text outside `code spans` (a format's example is code) reads as a
/// measurement: two or more decimal figures, and a unit after a figure or a comparison (one
/// figure "against" or "→" another); the assertions at the end of the test below hold examples.
fn holds_measured_figures(comment: &str) -> bool {
    const UNITS: &[&str] = &["cm", "mm", "ms", "m²", "m", "°", "km/s", "s", "%"];
    let prose = comment.split('`').step_by(2).collect::<Vec<_>>().join(" ");
    let chars: Vec<char> = prose.chars().collect();
    let (mut decimals, mut with_unit) = (0, false);
    let mut i = 0;
    while i < chars.len() {
        let starts = chars[i].is_ascii_digit()
            && (i == 0 || !(chars[i - 1].is_alphanumeric() || chars[i - 1] == '.'));
        if !starts {
            i += 1;
            continue;
        }
        let start = i;
        while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
            i += 1;
        }
        let number: String = chars[start..i].iter().collect();
        decimals += usize::from(number.trim_end_matches('.').contains('.'));
        let rest: String = chars[i..].iter().collect();
        with_unit |= UNITS.iter().any(|u| {
            rest.trim_start()
                .strip_prefix(u)
                .is_some_and(|after| !after.starts_with(|c: char| c.is_ascii_alphabetic()))
        });
    }
    decimals >= 2 && (with_unit || prose.contains('→') || prose.contains("against"))
}

#[test]
fn comments_say_why_not_what_a_run_measured() {
    // measurements go stale with the next training run: they live in the docs a command
    // regenerates (docs/results.md, docs/method.md), and a comment links the section
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    rust_files(&root.join("tests"), &mut files);
    let mut found = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).unwrap();
        for (n, line) in text.lines().enumerate() {
            let Some((_, comment)) = line.split_once("//") else {
                continue;
            };
            if holds_measured_figures(comment) {
                let rel = file.strip_prefix(root).unwrap().display();
                found.push(format!("{rel}:{}: {}", n + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "comments holding measured figures (move them to the docs):\n{}",
        found.join("\n")
    );
    assert!(holds_measured_figures(" skip: 2.58 against 1.69 cm here"));
    assert!(holds_measured_figures(
        " 0.0014 / 0.0040 / 0.011 m² (p10 / median / p90)"
    ));
    assert!(!holds_measured_figures(
        " `lk 0.04 m/s² 0.3°` per sensor, σ 2 frames"
    ));
    assert!(!holds_measured_figures(" 0.7 rad about (1,2,3)/√14"));
}

#[test]
fn the_library_returns_its_own_errors() {
    // the library's errors name the file, field or setting (thiserror); `anyhow`, which erases
    // what went wrong into a message, is for the binary that prints it; nor is a bare `String`
    // an error type
    let mut erased = Vec::new();
    for f in library_files() {
        let text = std::fs::read_to_string(&f).unwrap();
        for (n, line) in text.lines().enumerate() {
            let stringly = line.contains("Result<") && line.contains(", String>")
                || line.contains("type Err = String");
            if line.contains("anyhow") || stringly {
                erased.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(
        erased.is_empty(),
        "erased errors in the library: {erased:#?}"
    );
}

#[test]
fn the_library_has_no_command_line_crate() {
    // the command line is the binary's (`src/cli/`); the library's types name their own words
    // (`settings::Named`) for any front end to use
    let using: Vec<String> = library_files()
        .iter()
        .filter(|f| {
            let text = std::fs::read_to_string(f).unwrap();
            text.contains("clap::") || text.contains("use clap")
        })
        .map(|f| f.display().to_string())
        .collect();
    assert!(using.is_empty(), "clap in the library: {using:?}");
}

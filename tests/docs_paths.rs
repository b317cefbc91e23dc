//! Every file or folder of the project the README and the docs name in backticks exists. A path
//! is a word in backticks that starts with one of the repository's own folders (`docs/…`), with a
//! module of `src/` or a folder in one (`poser/kernels/`, `pickle/`, as the architecture page
//! names them), or that is a source file's name (`staged.rs`); it is looked for from the root,
//! `src/` and each module. Paths into `../shared` are checked where it is beside the checkout.
//! Commands, globs, column names (`Roll/Pitch/Yaw`), a user's own files (`data/…`, `DIP/test.pt`)
//! and made-up names (`NAME.part2.mcap`) are not the project's paths.

use std::path::Path;

/// The words in backticks of `text` that name a path.
fn named_paths(text: &str) -> Vec<String> {
    text.split('`')
        .skip(1)
        .step_by(2)
        .filter(|w| !w.contains([' ', '*', '<', '{', '…', '|', '$']) && !w.starts_with('-'))
        .filter(|w| w.contains('/') || w.ends_with(".rs") || w.ends_with(".sh"))
        .filter(|w| !w.contains("://") && !w.starts_with('/'))
        .map(|w| w.trim_end_matches([',', '.', ':', ')']).to_owned())
        .collect()
}

/// The names of the folders and files of `dir`.
fn names(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .map(|d| {
            d.map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default()
}

#[test]
fn every_path_the_docs_name_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // where a named path may start: the root (less the runs a user keeps in data/), src/ and
    // each of its modules
    let mut bases = vec![root.to_owned(), root.join("src")];
    for m in names(&root.join("src")) {
        if root.join("src").join(&m).is_dir() {
            bases.push(root.join("src").join(m));
        }
    }
    let starts: Vec<String> = bases
        .iter()
        .flat_map(|b| names(b))
        .filter(|n| n != "data" && n != "target")
        .map(|n| n.trim_end_matches(".rs").to_owned())
        .collect();
    let mut docs = vec![root.join("README.md")];
    for e in std::fs::read_dir(root.join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            docs.push(p);
        }
    }
    let shared = root.join("../shared").is_dir();
    let mut missing = Vec::new();
    for doc in &docs {
        let text = std::fs::read_to_string(doc).unwrap();
        for p in named_paths(&text) {
            let first = p.split('/').next().unwrap_or("").trim_end_matches(".rs");
            let ours = starts.iter().any(|s| s == first) || !p.contains('/');
            if !(ours || p.starts_with("../shared")) || (p.starts_with("../shared") && !shared) {
                continue;
            }
            let found = p.starts_with("../shared") && root.join(&p).exists()
                || bases.iter().any(|b| b.join(&p).exists());
            if !found {
                missing.push(format!(
                    "{}: `{p}`",
                    doc.strip_prefix(root).unwrap().display()
                ));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "named but not there:\n{}",
        missing.join("\n")
    );
}

#[test]
fn paths_are_told_from_commands_and_placeholders() {
    let text = "see `docs/method.md`, `staged.rs` and `poser/kernels/`; run `ultrapose live --listen ADDR`, \
                write `NAME.part2.mcap`, `a|b`, `--map`, `rerun+http://x/proxy`, `/VMC/Ext/OK`";
    assert_eq!(
        named_paths(text),
        ["docs/method.md", "staged.rs", "poser/kernels/"]
    );
}

/// The sections of a doc that `text` cites as `docs/NAME.md, "Title"` or `docs/NAME.md
/// ("Title")` (the title may wrap over comment lines): (doc, title) each.
fn cited_sections(text: &str) -> Vec<(String, String)> {
    // a wrapped comment's markers are not part of the title
    let flat: String = text
        .lines()
        .map(|l| {
            l.trim_start()
                .trim_start_matches("///")
                .trim_start_matches("//!")
                .trim_start_matches("//")
                .trim_start_matches('#')
                .trim()
        })
        .collect::<Vec<_>>()
        .join(" ");
    let mut cited = Vec::new();
    for (i, _) in flat.match_indices("docs/") {
        let rest = &flat[i..];
        let Some(end) = rest.find(".md") else {
            continue;
        };
        let doc = &rest[..end + 3];
        if doc.contains([' ', '`']) {
            continue;
        }
        let after = rest[end + 3..].trim_start_matches('`');
        let Some(quoted) = after
            .strip_prefix(", \"")
            .or_else(|| after.strip_prefix(" (\""))
        else {
            continue;
        };
        if let Some(close) = quoted.find('"') {
            cited.push((doc.to_owned(), quoted[..close].to_owned()));
        }
    }
    cited
}

#[test]
fn every_section_the_code_and_docs_cite_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = vec![root.join("README.md")];
    let mut dirs = vec![
        root.join("src"),
        root.join("docs"),
        root.join("benches"),
        root.join("tests"),
        root.join("screenshots"),
    ];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p
                .extension()
                .is_some_and(|x| ["rs", "md", "sh"].contains(&x.to_str().unwrap()))
            {
                files.push(p);
            }
        }
    }
    let mut missing = Vec::new();
    for f in &files {
        if f.ends_with("docs_paths.rs") {
            continue;
        }
        let text = std::fs::read_to_string(f).unwrap();
        for (doc, title) in cited_sections(&text) {
            let headings = std::fs::read_to_string(root.join(&doc)).unwrap_or_default();
            let found = headings
                .lines()
                .filter_map(|l| l.strip_prefix('#'))
                .any(|h| h.trim_start_matches('#').trim().starts_with(title.as_str()));
            if !found {
                let file = f.strip_prefix(root).unwrap().display();
                missing.push(format!("{file}: {doc}, \"{title}\""));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "cited sections that are not there:\n{}",
        missing.join("\n")
    );
}

#[test]
fn citations_are_read_across_wrapped_comment_lines() {
    let text = "/// holds feet that slide (docs/experiments.md, \"The root from\n/// the feet\").\n\
                // see docs/method.md (\"Ablations\") and `docs/results.md`";
    assert_eq!(
        cited_sections(text),
        [
            (
                "docs/experiments.md".to_owned(),
                "The root from the feet".to_owned()
            ),
            ("docs/method.md".to_owned(), "Ablations".to_owned()),
        ]
    );
}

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

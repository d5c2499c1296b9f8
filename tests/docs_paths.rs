//! Every repository path that README.md and docs/*.md name exists: backticked or plain
//! words that start with a tracked top-level folder (`src/`, `tests/`, ...) or are a top-level
//! file (`Makefile`, ...), taken from the repository's root, and the targets of relative
//! Markdown links, taken from the page's own folder. Placeholders (`<dataset>`, `*`, `...`),
//! outputs that exist only after a run (`fits/...`, `target/...`) and paths outside the
//! repository (`../shared/spec/`) are not paths of the repository and are skipped.

use std::path::{Path, PathBuf};

/// The folders whose paths the documents name.
const ROOTS: &[&str] = &["src/", "tests/", "tools/", "docs/", "benches/", "examples/", "volunteer_data/"];
/// The top-level files the documents name.
const FILES: &[&str] = &["Makefile", "Cargo.toml", "Cargo.lock", "rustfmt.toml", "README.md"];

/// One named path: the line (1-based) it is on and where it is, relative to the repository.
#[derive(Debug, PartialEq)]
struct Named {
    line: usize,
    path: PathBuf,
}

/// A word is a repository path when it starts with a root folder or is a top-level file and
/// holds no placeholder.
fn repo_path(word: &str) -> Option<&str> {
    let word = word.split('#').next().unwrap_or("").trim_end_matches(['.', ':', ',', ';', '!']);
    if word.contains(['<', '>', '*', '{', '}', '$', '?', '|']) || word.contains("...") {
        return None;
    }
    (ROOTS.iter().any(|r| word.starts_with(r)) || FILES.contains(&word)).then_some(word)
}

/// The repository paths of one document's `text`, which lives in the folder `dir` (relative
/// to the repository).
fn named_paths(text: &str, dir: &Path) -> Vec<Named> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let is_sep = |c: char| c.is_whitespace() || "`()[]\"',;".contains(c);
        for word in line.split(is_sep) {
            if let Some(p) = repo_path(word) {
                out.push(Named { line: i + 1, path: PathBuf::from(p) });
            }
        }
        // Relative link targets, `](target)`.
        let mut rest = line;
        while let Some(at) = rest.find("](") {
            rest = &rest[at + 2..];
            let target = &rest[..rest.find(')').unwrap_or(rest.len())];
            let target = target.split('#').next().unwrap_or("");
            let external = target.contains("://") || target.starts_with("mailto:");
            if !target.is_empty() && !external && !target.contains(char::is_whitespace) {
                out.push(Named { line: i + 1, path: normalize(&dir.join(target)) });
            }
        }
    }
    out
}

/// `a/b/../c` -> `a/c` (no file system access); a path that leaves the repository keeps its
/// leading `..`.
fn normalize(p: &Path) -> PathBuf {
    let mut parts: Vec<&std::ffi::OsStr> = Vec::new();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir if parts.last().is_some_and(|l| *l != "..") => {
                parts.pop();
            }
            std::path::Component::CurDir => {}
            other => parts.push(other.as_os_str()),
        }
    }
    parts.iter().collect()
}

/// `file:line: path` for every named path of `text` (the document `doc`) missing under `root`.
fn missing(root: &Path, doc: &Path, text: &str) -> Vec<String> {
    let dir = doc.parent().unwrap_or(Path::new(""));
    named_paths(text, dir)
        .into_iter()
        .filter(|n| !n.path.starts_with("..") && !root.join(&n.path).exists())
        .map(|n| format!("{}:{}: {} does not exist", doc.display(), n.line, n.path.display()))
        .collect()
}

#[test]
fn extractor_finds_paths_and_skips_placeholders() {
    let text = "See `src/fit/lm.rs` and src/nothere.rs, [the fit](fit.md), [up](../Makefile).\n\
                Output `fits/<ds>/T01.json`, `src/<m>.rs`, `tests/*.rs`, `target/release/occufit`,\n\
                `cargo test --test ext_accuracy`, [spec](../../shared/spec/model.md), [web](https://x.org/a).\n\
                python3 tools/nothere.py D; `docs/nope.md#anchor` and (Cargo.toml).\n";
    let got: Vec<(usize, String)> = named_paths(text, Path::new("docs")).into_iter().map(|n| (n.line, n.path.display().to_string())).collect();
    let want = [
        (1, "src/fit/lm.rs"),
        (1, "src/nothere.rs"),
        (1, "docs/fit.md"),
        (1, "Makefile"),
        (3, "../shared/spec/model.md"),
        (4, "tools/nothere.py"),
        (4, "docs/nope.md"),
        (4, "Cargo.toml"),
    ];
    let want: Vec<(usize, String)> = want.iter().map(|(l, p)| (*l, p.to_string())).collect();
    assert_eq!(got, want);

    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let bad = missing(root, Path::new("docs/x.md"), text);
    assert_eq!(
        bad,
        ["docs/x.md:1: src/nothere.rs does not exist", "docs/x.md:4: tools/nothere.py does not exist", "docs/x.md:4: docs/nope.md does not exist",]
    );
}

#[test]
fn every_path_the_readme_and_docs_name_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut docs = vec![PathBuf::from("README.md")];
    let mut pages: Vec<PathBuf> = std::fs::read_dir(root.join("docs"))
        .expect("docs/")
        .map(|e| e.expect("docs/ entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .map(|p| Path::new("docs").join(p.file_name().expect("name")))
        .collect();
    pages.sort();
    assert!(pages.len() >= 10, "docs/ has {} pages", pages.len());
    docs.extend(pages);
    let mut bad = Vec::new();
    let mut count = 0;
    for doc in &docs {
        let text = std::fs::read_to_string(root.join(doc)).expect("read document");
        count += named_paths(&text, doc.parent().unwrap_or(Path::new(""))).len();
        bad.extend(missing(root, doc, &text));
    }
    assert!(count > 100, "only {count} paths found: is the extractor broken?");
    assert!(bad.is_empty(), "paths that do not exist:\n{}", bad.join("\n"));
}

//! Issue 28, item 3: every relative path README.md and docs/*.md name exists.
//!
//! Checked: the targets of Markdown links that are not URLs or anchors (relative to the
//! file), and the back-ticked names that look like paths (a `/` and a file ending, or a
//! trailing `/`), which may be written relative to the repository, to a crate's folder or
//! to a crate's `src/` (`engine/box_qp.rs` means `crates/stagewise/src/engine/box_qp.rs`).

use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Folders the tools create (`stagewise reproduce --out results/`), not paths of the
/// repository.
const CREATED: &[&str] = &["results/"];

const ENDINGS: &[&str] = &[
    ".rs", ".py", ".md", ".toml", ".json", ".csv", ".txt", ".sh", ".yml", ".tex", ".svg", ".png",
    ".html",
];

/// The folders a back-ticked path may be relative to.
fn bases(root: &Path) -> Vec<PathBuf> {
    let mut b = vec![root.to_path_buf(), root.join("docs"), root.join("crates")];
    for e in std::fs::read_dir(root.join("crates")).unwrap() {
        let c = e.unwrap().path();
        b.push(c.join("src"));
        b.push(c.clone());
    }
    b
}

/// Link targets and path-like code spans of one Markdown text.
fn paths(text: &str) -> (Vec<String>, Vec<String>) {
    let (mut links, mut spans) = (Vec::new(), Vec::new());
    for (i, _) in text.match_indices("](") {
        let rest = &text[i + 2..];
        if let Some(end) = rest.find(')') {
            let t = rest[..end].split('#').next().unwrap_or("").trim();
            if !t.is_empty() && !t.contains("://") && !t.starts_with("mailto:") {
                links.push(t.to_string());
            }
        }
    }
    let mut in_fence = false;
    for line in text.lines() {
        if line.trim_start().starts_with("```") {
            in_fence = !in_fence;
            continue;
        }
        if in_fence {
            continue;
        }
        for (k, span) in line.split('`').enumerate() {
            let looks = k % 2 == 1
                && span.contains('/')
                && !span.contains(' ')
                && !span.contains("://")
                && !span.contains('*')
                && !span.starts_with('-')
                && (ENDINGS.iter().any(|e| span.ends_with(e)) || span.ends_with('/'));
            if looks && !CREATED.contains(&span) {
                spans.push(span.trim_end_matches(':').to_string());
            }
        }
    }
    (links, spans)
}

#[test]
fn the_path_finder_sees_links_and_code_spans() {
    let (l, s) =
        paths("see [x](docs/a.md#b), [y](https://e.org/a.md) and `engine/box_qp.rs`, `a b/c.rs`");
    assert_eq!(l, ["docs/a.md"]);
    assert_eq!(s, ["engine/box_qp.rs"]);
}

#[test]
fn every_relative_path_in_the_readme_and_docs_exists() {
    let root = repo();
    let mut files = vec![root.join("README.md")];
    for e in std::fs::read_dir(root.join("docs")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "md") {
            files.push(p);
        }
    }
    let bases = bases(&root);
    let mut missing = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let (links, spans) = paths(&text);
        let dir = f.parent().unwrap();
        for l in links {
            if !dir.join(&l).exists() {
                missing.push(format!("{}: link {l}", f.display()));
            }
        }
        for s in spans {
            // a path named as removed (".cargo/config.toml ... is removed") is history
            if s.starts_with(".cargo/") {
                continue;
            }
            if !bases.iter().any(|b| b.join(&s).exists()) {
                missing.push(format!("{}: `{s}`", f.display()));
            }
        }
    }
    assert!(
        missing.is_empty(),
        "paths that do not exist:\n{}",
        missing.join("\n")
    );
}

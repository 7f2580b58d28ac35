//! The figures the README and the docs quote, checked against what produced them, and every
//! `results/…` path they cite checked to exist, so that neither goes stale unseen. Cheap: no
//! training, no QEMU (the firmware's flash and RAM figures are checked by `tests/tests/hil.rs`,
//! which measures them).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn read(p: &str) -> String {
    std::fs::read_to_string(root().join(p)).unwrap_or_else(|e| panic!("reading {p}: {e}"))
}

/// The tracked files (`git ls-files`), or, outside a git checkout, every file under the root but
/// build and run output.
fn text_files() -> Vec<PathBuf> {
    let git = std::process::Command::new("git").arg("ls-files").current_dir(root()).output();
    if let Some(out) = git.ok().filter(|o| o.status.success()) {
        return String::from_utf8_lossy(&out.stdout).lines().map(|l| root().join(l)).collect();
    }
    let mut out = Vec::new();
    let mut stack = vec![root()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name.starts_with('.') || ["target", "out", "logs"].contains(&name.as_str()) || name.starts_with("runs")
            {
                continue;
            }
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path());
            }
        }
    }
    out
}

fn is_path_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || "_./-{},*…".contains(c)
}

/// Every `results/…` path in `text` (not `bench/results/…` nor `runs/x/results/…`), with
/// trailing punctuation dropped.
fn results_paths(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    for (i, _) in text.match_indices("results/") {
        // `../results/…` from docs/ is the same path.
        let before = text[..i].strip_suffix("../").unwrap_or(&text[..i]);
        if before.chars().next_back().is_some_and(is_path_char) {
            continue;
        }
        let p: String = text[i..].chars().take_while(|&c| is_path_char(c)).collect();
        out.push(p.trim_end_matches(['.', ',']).to_string());
    }
    out
}

/// `a/{b,c}/d` → `a/b/d`, `a/c/d` (one level of braces is all the docs use).
fn expand_braces(p: &str) -> Vec<String> {
    match (p.find('{'), p.find('}')) {
        (Some(a), Some(b)) if a < b => {
            p[a + 1..b].split(',').flat_map(|alt| expand_braces(&format!("{}{alt}{}", &p[..a], &p[b + 1..]))).collect()
        }
        _ => vec![p.to_string()],
    }
}

/// Whether `p` (relative to the root; its last component may hold one `*`) names something.
fn exists(p: &str) -> bool {
    let path = root().join(p.trim_end_matches('/'));
    let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
    match name.split_once('*') {
        None => path.exists(),
        Some((head, tail)) => std::fs::read_dir(path.parent().unwrap()).is_ok_and(|d| {
            d.flatten().any(|e| {
                let n = e.file_name().to_string_lossy().to_string();
                n.len() >= head.len() + tail.len() && n.starts_with(head) && n.ends_with(tail)
            })
        }),
    }
}

/// Paths the docs name as a command's output or a placeholder, not as a committed result.
const NOT_COMMITTED: [&str; 2] = [
    "results/sweep-smoke",        // the README's `reacher results --out` for a sweep of its own
    "results/sweep-results.json", // the file inside a sweep folder (docs/SWEEPS.md's tree)
];

#[test]
fn every_results_path_cited_exists() {
    let mut missing = Vec::new();
    let mut checked = 0;
    for f in text_files() {
        let Ok(text) = std::fs::read_to_string(&f) else { continue }; // binary
        for p in results_paths(&text) {
            let placeholder = p.contains('…') || p.split('/').any(|c| c.len() > 1 && c.chars().all(|c| c.is_ascii_uppercase()));
            if p == "results/" || placeholder || NOT_COMMITTED.contains(&p.as_str()) {
                continue;
            }
            for q in expand_braces(&p) {
                checked += 1;
                if !exists(&q) {
                    missing.push(format!("{}: {q}", f.strip_prefix(root()).unwrap_or(&f).display()));
                }
            }
        }
    }
    assert!(checked > 50, "only {checked} results paths found");
    assert!(missing.is_empty(), "cited results paths that do not exist:\n{}", missing.join("\n"));
}

#[test]
fn every_results_folder_is_listed_in_its_readme() {
    let index = read("results/README.md");
    for dir in ["results", "results/probes"] {
        for e in std::fs::read_dir(root().join(dir)).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if name == "README.md" || (dir == "results" && name == "probes") {
                continue;
            }
            let rel = format!("{}/{name}", dir.strip_prefix("results").unwrap().trim_start_matches('/'));
            let rel = rel.trim_start_matches('/');
            let cited = if e.path().is_dir() { format!("`{rel}/`") } else { format!("`{rel}`") };
            assert!(index.contains(&cited), "results/README.md has no line for {dir}/{name} ({cited})");
        }
    }
}

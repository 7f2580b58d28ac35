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
            if name.starts_with('.')
                || ["target", "out", "logs"].contains(&name.as_str())
                || name.starts_with("runs")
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
        (Some(a), Some(b)) if a < b => p[a + 1..b]
            .split(',')
            .flat_map(|alt| expand_braces(&format!("{}{alt}{}", &p[..a], &p[b + 1..])))
            .collect(),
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
    "results/sweep-smoke", // the README's `reacher results --out` for a sweep of its own
    "results/sweep-results.json", // the file inside a sweep folder (docs/SWEEPS.md's tree)
];

#[test]
fn every_results_path_cited_exists() {
    let mut missing = Vec::new();
    let mut checked = 0;
    for f in text_files() {
        let Ok(text) = std::fs::read_to_string(&f) else { continue }; // binary
        for p in results_paths(&text) {
            let placeholder = p.contains('…')
                || p.split('/').any(|c| c.len() > 1 && c.chars().all(|c| c.is_ascii_uppercase()));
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

fn prose(p: &str) -> String {
    read(p).split_whitespace().collect::<Vec<_>>().join(" ")
}

/// One `reacher-transfer.json` row: (seed, target, gpi, best source, dqn, random).
type Row = (u64, u64, f64, f64, f64, f64);

fn rows(p: &str) -> Vec<Row> {
    let v: serde_json::Value = serde_json::from_str(&read(p)).unwrap();
    v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{p}: {k}"));
            (
                r["seed"].as_u64().unwrap(),
                r["target"].as_u64().unwrap(),
                f("gpi"),
                f("best_source"),
                f("dqn"),
                f("random"),
            )
        })
        .collect()
}

/// Normalized GPI per seed (the mean over its targets of (gpi − random)/(dqn − random), with the
/// DQN and random returns of `by`, the table itself unless named), then their mean and sample
/// standard deviation: as `sf-train reacher results` computes them.
fn summary(table: &[Row], by: &[Row]) -> (Vec<f64>, f64, f64) {
    let mut seeds: Vec<u64> = table.iter().map(|r| r.0).collect();
    seeds.dedup();
    let per: Vec<f64> = seeds
        .iter()
        .map(|&s| {
            let v: Vec<f64> = table
                .iter()
                .filter(|r| r.0 == s)
                .map(|r| {
                    let b = by.iter().find(|b| b.0 == s && b.1 == r.1).expect("baseline entry");
                    (r.2 - b.5) / (b.4 - b.5)
                })
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect();
    let n = per.len() as f64;
    let mean = per.iter().sum::<f64>() / n;
    let sd = (per.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    (per, mean, sd)
}

fn pm(mean: f64, sd: f64) -> String {
    format!("{mean:.3} ± {sd:.3}")
}

/// The range over `targets` of the per-target mean normalized GPI.
fn range(table: &[Row], targets: std::ops::RangeInclusive<u64>) -> String {
    let means: Vec<f64> = targets
        .map(|k| {
            let v: Vec<f64> = table.iter().filter(|r| r.1 == k).map(|r| (r.2 - r.5) / (r.4 - r.5)).collect();
            v.iter().sum::<f64>() / v.len() as f64
        })
        .collect();
    let lo = means.iter().copied().fold(f64::MAX, f64::min);
    let hi = means.iter().copied().fold(f64::MIN, f64::max);
    format!("{lo:.3}–{hi:.3}")
}

#[test]
fn the_headline_is_the_committed_table_of_the_shipped_code() {
    let fast = rows("results/fast-5seeds/reacher-transfer.json");
    let candle = rows("results/plain-5seeds/reacher-transfer.json");
    let (per, mean, sd) = summary(&fast, &fast);
    // The file's own summary says the same.
    let v: serde_json::Value =
        serde_json::from_str(&read("results/fast-5seeds/reacher-transfer.json")).unwrap();
    assert!(
        (v["mean"].as_f64().unwrap() - mean).abs() < 1e-12 && (v["std"].as_f64().unwrap() - sd).abs() < 1e-12
    );
    let seeds = per.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(", ");
    let (_, cmean, csd) = summary(&fast, &candle);
    let beats = fast.iter().filter(|r| r.2 > r.3).count();
    let readme = prose("README.md");
    for want in [
        format!("**{}** normalized return over {} seeds", pm(mean, sd), per.len()),
        format!("({} against the earlier candle-trained DQN baselines)", pm(cmean, csd)),
        format!("GPI beats the best single source in {beats} of {} seed × task entries", fast.len()),
        format!("| **all 8** | **{}** (seeds {seeds}) |", pm(mean, sd)),
        format!("next to a training target | {} |", range(&fast, 4..=7)),
        format!("between two training targets | {} |", range(&fast, 8..=11)),
        format!("the same five seeds give {}", pm(cmean, csd)),
    ] {
        assert!(readme.contains(&want), "README lacks {want:?}");
    }
    let experiments = prose("docs/EXPERIMENTS.md");
    for want in [
        format!("**Mean normalized zero-shot GPI return: {}** (seeds 0–4: {seeds};", pm(mean, sd)),
        format!("the same five seeds give **{}**", pm(cmean, csd)),
    ] {
        assert!(experiments.contains(&want), "docs/EXPERIMENTS.md lacks {want:?}");
    }
}

#[test]
fn the_readmes_other_transfer_figures_are_their_tables() {
    let readme = prose("README.md");
    let own = |p: &str| {
        let t = rows(p);
        let (_, m, s) = summary(&t, &t);
        pm(m, s)
    };
    let plain = rows("results/plain-5seeds/reacher-transfer.json");
    let by_plain = |p: &str| {
        let (_, m, s) = summary(&rows(p), &plain);
        pm(m, s)
    };
    let candle3 = own("results/probes/candle-3seeds/reacher-transfer.json");
    for want in [
        format!(
            "{} for the shipped config (both candle-trained)",
            own("results/plain-5seeds/reacher-transfer.json")
        ),
        format!(
            "dueling heads score best, {} over 5 seeds",
            own("results/dueling-5seeds/reacher-transfer.json")
        ),
        format!(
            "scores {} against {} shared",
            own("results/per-policy-dueling/reacher-transfer.json"),
            own("results/dueling/reacher-transfer.json")
        ),
        format!("0.849 ± 0.023 over 5 seeds and {candle3} over seeds 0–2"),
        format!("**{}** normalized", by_plain("results/usfa/reacher-transfer.json")),
        format!("gives {}", by_plain("results/usfa-clean/reacher-transfer.json")),
    ] {
        assert!(readme.contains(&want), "README lacks {want:?}");
    }
}

/// The demo's summary, as the README shows it, quotes the M4F's flash and RAM that the firmware
/// table gives (which `tests/tests/hil.rs` checks against the build).
#[test]
fn the_demo_summary_quotes_the_firmware_table() {
    let readme = read("README.md");
    let demo = readme
        .lines()
        .find(|l| l.trim_start().starts_with("mps2-an386 flash / RAM"))
        .expect("the demo summary's flash / RAM line");
    let figures: Vec<u64> = demo.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    let row = readme
        .lines()
        .skip_while(|l| !l.starts_with("| board | firmware flash (no model) |"))
        .find(|l| l.starts_with("| MPS2-AN386, Cortex-M4F"))
        .expect("the firmware table's M4F row");
    let cells: Vec<u64> = row
        .split('|')
        .skip(2)
        .take(2)
        .map(|c| c.trim().trim_end_matches(" B").replace(' ', "").parse().unwrap())
        .collect();
    assert_eq!(figures, cells, "demo summary {demo:?} against the table's {row:?}");
}

/// The export section's GPI bound is its formula on the figures beside it: 2/(1−γ)·(φ_max·
/// min_j‖w − w_j‖ + ε), φ_max = √12, the nearest training target √2 away on every test task
/// (a one-hot against another), and ε the table's own.
#[test]
fn the_export_bound_is_its_formula_on_the_quoted_epsilon() {
    let readme = prose("README.md");
    let eps: f64 = readme
        .split("| ε = max \\|Q_f32 − Q_int8\\| (folded and unfolded paths) | ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .expect("the export table's ε row")
        .parse()
        .unwrap();
    let config = read("configs/reacher.toml");
    let gamma: f64 = config
        .lines()
        .find_map(|l| {
            l.split_once('=').filter(|(k, _)| k.trim() == "gamma").map(|(_, v)| v.trim().to_string())
        })
        .expect("gamma in configs/reacher.toml")
        .split('#')
        .next()
        .unwrap()
        .trim()
        .parse()
        .unwrap();
    let bound = 2.0 / (1.0 - gamma) * (12f64.sqrt() * 2f64.sqrt() + eps);
    let want = format!("φ_max = √12 | {bound:.2} per test task |");
    assert!(readme.contains(&want), "README lacks {want:?} (ε = {eps}, γ = {gamma})");
}

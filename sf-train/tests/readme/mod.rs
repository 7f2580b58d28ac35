//! The README's commands, parsed: its `##` sections, their `sh` blocks, and each command line in
//! the notation the README uses. Shared by `tests/readme.rs` (which runs commands) and the
//! binary's unit tests (which parse every command with clap and compare shown defaults).
//!
//! Notation: `[…]` is optional, and a literal `--flag VALUE` inside it is that flag's default;
//! `a|b` offers alternatives; an all-capitals word (`N`, `K`, `NAME`, `runs/NAME`) and anything
//! with `…` is a placeholder. A command "as written" is the line with its optional groups left
//! out; it must then hold no placeholder.
#![allow(dead_code)]

/// One `## ` section of the README (its `###` subsections included).
pub struct Section {
    /// The heading text after `## `.
    pub title: String,
    /// Its prose and code, as written.
    pub text: String,
    /// Its `sh` blocks, each as command lines (continuations joined, comments removed).
    pub blocks: Vec<Vec<String>>,
}

/// The README of the workspace.
pub fn readme() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../README.md");
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {path}: {e}"))
}

/// Splits `readme` into its `## ` sections.
pub fn sections(readme: &str) -> Vec<Section> {
    let mut out: Vec<Section> = Vec::new();
    let mut block: Option<Vec<String>> = None;
    let mut in_other_fence = false;
    for line in readme.lines() {
        if let Some(b) = block.as_mut() {
            if line.trim_start().starts_with("```") {
                let lines = std::mem::take(b);
                block = None;
                if let Some(s) = out.last_mut() {
                    s.blocks.push(commands(&lines.join("\n")));
                }
            } else {
                b.push(line.to_string());
            }
        } else if in_other_fence {
            in_other_fence = !line.trim_start().starts_with("```");
        } else if let Some(title) = line.strip_prefix("## ") {
            out.push(Section { title: title.trim().to_string(), text: String::new(), blocks: Vec::new() });
        } else if line.trim_start() == "```sh" {
            block = Some(Vec::new());
        } else if line.trim_start().starts_with("```") {
            in_other_fence = true;
        }
        if let Some(s) = out.last_mut() {
            s.text.push_str(line);
            s.text.push('\n');
        }
    }
    out
}

/// The command lines of an `sh` block: `\` continuations joined, `#` comments and blank lines
/// dropped.
pub fn commands(block: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut current = String::new();
    for line in block.lines() {
        let line = match line.find(" #") {
            Some(i) => &line[..i],
            None if line.trim_start().starts_with('#') => "",
            None => line,
        };
        let line = line.trim_end();
        if let Some(head) = line.strip_suffix('\\') {
            current.push_str(head);
            current.push(' ');
            continue;
        }
        current.push_str(line);
        let cmd = current.split_whitespace().collect::<Vec<_>>().join(" ");
        if !cmd.is_empty() {
            out.push(cmd);
        }
        current.clear();
    }
    out
}

/// The arguments after the program, for an `sf-train` command (`sf-train …` or
/// `cargo run --release -p sf-train -- …`); `None` for any other command.
pub fn sf_train_args(cmd: &str) -> Option<&str> {
    cmd.strip_prefix("sf-train ").or_else(|| cmd.strip_prefix("cargo run --release -p sf-train -- "))
}

/// Whether `word` is a placeholder: all capitals (`N`, `NAME`), a path with such a component
/// (`runs/NAME`), or anything with `…` or an alternative `|`.
pub fn is_placeholder(word: &str) -> bool {
    let caps = |w: &str| {
        !w.is_empty()
            && w.chars().any(|c| c.is_ascii_uppercase())
            && w.chars().all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
    };
    word.contains('…') || word.contains('|') || word.split('/').any(caps)
}

/// The words of `cmd` with every `[…]` group removed (and a `…` that repeats a group).
pub fn as_written(cmd: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut depth = 0usize;
    let mut word = String::new();
    for c in cmd.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth = depth.saturating_sub(1),
            _ if depth > 0 => {}
            ' ' => {
                if !word.is_empty() && word != "…" {
                    out.push(std::mem::take(&mut word));
                }
                word.clear();
            }
            _ => word.push(c),
        }
    }
    if !word.is_empty() && word != "…" {
        out.push(word);
    }
    out
}

/// The `[…]` groups of `cmd`, each as its words.
pub fn optional_groups(cmd: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut depth = 0usize;
    let mut group = String::new();
    for c in cmd.chars() {
        match c {
            '[' => {
                depth += 1;
                if depth == 1 {
                    group.clear();
                    continue;
                }
            }
            ']' => {
                depth = depth.saturating_sub(1);
                if depth == 0 {
                    out.push(group.split_whitespace().map(str::to_string).collect());
                    continue;
                }
            }
            _ => {}
        }
        if depth > 0 {
            group.push(c);
        }
    }
    out
}

/// `--flag VALUE` pairs shown inside `[…]` groups with a literal value: the README's defaults.
pub fn shown_defaults(cmd: &str) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for g in optional_groups(cmd) {
        for pair in g.windows(2) {
            let (flag, value) = (&pair[0], &pair[1]);
            if flag.starts_with("--") && !value.starts_with("--") && value != "|" && !is_placeholder(value) {
                out.push((flag.clone(), value.clone()));
            }
        }
    }
    out
}

/// A placeholder replaced by a value of its kind, for parsing: counts 1, indices 0, a task w
/// of 12 weights, any name `x`; of alternatives `a|b` the first.
pub fn example_value(word: &str) -> String {
    if word.contains("w1,…,w12") {
        return "0,0,0,0,0,0,0,0,1,0,0,0".into();
    }
    let word = word.split('|').next().unwrap_or(word);
    match word {
        "N" => "1".into(),
        "K" | "S" => "0".into(),
        _ => word.split('/').map(|p| if is_placeholder(p) { "x" } else { p }).collect::<Vec<_>>().join("/"),
    }
}

/// Every word of `cmd`, optional groups included (first alternative of `[a | b]`), with
/// placeholders replaced by [`example_value`]: a command line clap must accept.
pub fn concrete(cmd: &str) -> Vec<String> {
    let mut out = as_written(cmd);
    for g in optional_groups(cmd) {
        let first: Vec<&String> = g.iter().take_while(|w| *w != "|").collect();
        out.extend(first.into_iter().cloned());
    }
    out.into_iter().filter(|w| w != "…").map(|w| example_value(&w)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_notation_parses_as_documented() {
        let c = "sf-train reacher eval --run runs/NAME [--w w1,…,w12]… [--episodes 20] [--report | --json]";
        assert_eq!(as_written(c), ["sf-train", "reacher", "eval", "--run", "runs/NAME"]);
        assert_eq!(shown_defaults(c), [("--episodes".to_string(), "20".to_string())]);
        let k = concrete(c);
        assert!(k.contains(&"runs/x".to_string()) && k.contains(&"--report".to_string()), "{k:?}");
        assert!(!k.contains(&"--json".to_string()));
        assert!(is_placeholder("N") && is_placeholder("td|sfql") && !is_placeholder("examples/seed.json"));
        assert_eq!(commands("a \\\n  b # note\n# only a comment\n\nc"), ["a b", "c"]);
    }
}

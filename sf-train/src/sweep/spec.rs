//! A sweep spec, checked and expanded into jobs; the manifest of a sweep folder; a job's state.
//!
//! Every error names the spec field (`vary.lr`, `seeds`, `configs[1]`, `slurm.time`) and the
//! value at fault once, and is raised before anything is written.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::slurm::SlurmSpec;
use crate::deep::checkpoint::{read_meta, resolve};
use crate::deep::config::TrainConfig;
use crate::reacher::config::TRAIN_TARGETS;

/// The spec file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    /// Name of the sweep (Slurm job name); default: the spec's file stem.
    name: Option<String>,
    /// Base configs (TOML, as `reacher train --config` takes).
    configs: Vec<PathBuf>,
    /// Seeds; each config runs once per seed.
    seeds: Vec<u64>,
    /// The sweep folder.
    out: PathBuf,
    /// Keys set to the same value in every job.
    #[serde(default)]
    set: toml::Table,
    /// Keys to vary: each an array of values; the jobs take every combination.
    #[serde(default)]
    vary: toml::Table,
    /// Resources and placement of each array task (`--backend slurm`).
    slurm: Option<SlurmSpec>,
}

/// One base config with one combination of the varied values.
#[derive(Debug, Clone)]
pub struct Variant {
    /// `{base stem}-{key}={value}-…`: the name of its folder and its config file.
    pub name: String,
    /// The base config it starts from.
    pub base: PathBuf,
    /// The varied keys and this variant's values, in key order.
    pub values: Vec<(String, toml::Value)>,
    /// The config, checked (its `seed` is the base's; each job sets its own).
    pub config: TrainConfig,
    /// The config as TOML, as written to `configs/{name}.toml`.
    pub toml: String,
}

/// One `sf-train reacher train` process.
#[derive(Debug, Clone)]
pub struct Job {
    /// Position in the sweep: the Slurm array index.
    pub index: usize,
    /// Index into [`Sweep::variants`].
    pub variant: usize,
    /// The variant's name.
    pub variant_name: String,
    /// Seed (`reacher train --seed`).
    pub seed: u64,
    /// The variant's config file in the sweep folder.
    pub config_path: PathBuf,
    /// The run directory.
    pub run: PathBuf,
    /// The config it trains with (the variant's, with `seed`).
    pub config: TrainConfig,
}

impl Job {
    /// `VARIANT sSEED`, how progress lines and the summary name the job.
    pub fn label(&self) -> String {
        format!("{} s{}", self.variant_name, self.seed)
    }

    /// Environment steps of the whole run.
    pub fn total_steps(&self) -> usize {
        TRAIN_TARGETS.len() * self.config.steps_per_task
    }

    /// Where the job stands, from its run directory alone. A run trained with another config
    /// is an error naming both, never resumed.
    pub fn state(&self) -> anyhow::Result<JobState> {
        if !self.run.join("latest").exists() {
            return Ok(JobState::New);
        }
        let meta = read_meta(&resolve(&self.run)?)?;
        // Compared as JSON values, the form meta.json stores them in.
        let want = serde_json::from_str::<serde_json::Value>(&serde_json::to_string(&self.config)?)?;
        anyhow::ensure!(
            meta.kind == "sfdqn" && serde_json::to_value(&meta.config)? == want,
            "{} holds a run of another config than job {} ({}) trains with; move it away or give \
             the sweep another `out`",
            self.run.display(),
            self.index,
            self.label()
        );
        Ok(if meta.step >= meta.total_steps() {
            JobState::Finished { step: meta.step }
        } else {
            JobState::Interrupted { step: meta.step, total: meta.total_steps() }
        })
    }
}

/// Where a job stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobState {
    /// No checkpoint yet: trains from the start.
    New,
    /// A checkpoint short of the end: resumes from it.
    Interrupted {
        /// The checkpoint's step.
        step: usize,
        /// Steps of the whole run.
        total: usize,
    },
    /// Done: skipped.
    Finished {
        /// Steps trained.
        step: usize,
    },
}

/// A spec, expanded.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The sweep's name.
    pub name: String,
    /// The spec file.
    pub spec: PathBuf,
    /// The sweep folder, absolute.
    pub out: PathBuf,
    /// Seeds, in the spec's order.
    pub seeds: Vec<u64>,
    /// Every base config × combination of varied values.
    pub variants: Vec<Variant>,
    /// Every variant × seed, variant-major.
    pub jobs: Vec<Job>,
    /// The `[slurm]` table, if any.
    pub slurm: Option<SlurmSpec>,
}

/// The manifest `sweep.json`: what `reacher results` reads to merge a sweep.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// The sweep's name.
    pub name: String,
    /// The spec it was expanded from.
    pub spec: PathBuf,
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Every job.
    pub jobs: Vec<ManifestJob>,
}

/// One job in the manifest; paths relative to the sweep folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestJob {
    /// Array index.
    pub index: usize,
    /// Variant name.
    pub variant: String,
    /// The variant's varied keys and values, as TOML text (`lr = 0.001`).
    pub values: Vec<String>,
    /// Seed.
    pub seed: u64,
    /// Config file.
    pub config: PathBuf,
    /// Run directory.
    pub run: PathBuf,
}

/// The manifest's file name in a sweep folder.
pub const MANIFEST: &str = "sweep.json";

/// Reads `dir/sweep.json`.
pub fn read_manifest(dir: &Path) -> anyhow::Result<Manifest> {
    let p = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&p).map_err(|e| anyhow::anyhow!("reading {}: {e}", p.display()))?;
    serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("parsing {}: {e}", p.display()))
}

/// `spec`'s error: the spec file, then what is wrong.
fn bad(spec: &Path, msg: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("{}: {msg}", spec.display())
}

/// A TOML value as one short word of a folder name: `0.001`, `dueling`, `64,64`.
fn value_word(v: &toml::Value) -> String {
    let raw = match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Array(a) => a.iter().map(value_word).collect::<Vec<_>>().join(","),
        other => other.to_string(),
    };
    raw.chars().map(|c| if c.is_ascii_alphanumeric() || ".,_+-".contains(c) { c } else { '_' }).collect()
}

/// `vary`'s leaves as (dotted key, values): `reacher.substeps = [1, 2]` and
/// `"reacher.substeps" = [1, 2]` both give `reacher.substeps`.
fn flatten(prefix: &str, t: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match v {
            toml::Value::Table(sub) => flatten(&key, sub, out),
            other => out.push((key, other.clone())),
        }
    }
}

/// Sets the dotted `key` of `table` to `value`, creating tables on the way.
fn set_key(table: &mut toml::Table, key: &str, value: toml::Value) -> Result<(), String> {
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().unwrap_or(key);
    let mut t = table;
    for p in parts {
        let entry = t.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = match entry {
            toml::Value::Table(sub) => sub,
            _ => return Err(format!("`{p}` is not a table in the base config")),
        };
    }
    t.insert(last.to_string(), value);
    Ok(())
}

/// `base` with `assign` applied, parsed and checked as a training config.
fn build(base: &toml::Table, assign: &[(String, toml::Value)]) -> Result<(TrainConfig, String), String> {
    let mut t = base.clone();
    for (k, v) in assign {
        set_key(&mut t, k, v.clone())?;
    }
    let text = toml::to_string(&t).map_err(|e| e.to_string())?;
    // The parser's bare message: its line and column would point into this generated text.
    let cfg: TrainConfig = toml::from_str(&text).map_err(|e| e.message().trim().to_string())?;
    cfg.validate()?;
    Ok((cfg, text))
}

/// Checks a name used in folder names and the Slurm job name.
fn check_name(spec: &Path, name: &str) -> anyhow::Result<()> {
    if name.is_empty()
        || !name.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c))
        || name.starts_with('.')
    {
        return Err(bad(spec, format!("name = {name:?}: use letters, digits, '.', '_' and '-'")));
    }
    Ok(())
}

impl Sweep {
    /// Reads, checks and expands `spec`. `resolve(path, field)` finds a base config (as
    /// `--config` does); `out` replaces the spec's `out` when given. A relative `out` is
    /// taken from the current directory.
    pub fn load(
        spec: &Path,
        out: Option<&Path>,
        resolve: impl Fn(&Path, &str) -> anyhow::Result<PathBuf>,
    ) -> anyhow::Result<Sweep> {
        let text = std::fs::read_to_string(spec)
            .map_err(|e| anyhow::anyhow!("--spec {}: cannot read it: {e}", spec.display()))?;
        Self::from_toml(spec, &text, out, resolve)
    }

    /// [`Sweep::load`] on the spec's text; `spec` names it in errors.
    pub fn from_toml(
        spec: &Path,
        text: &str,
        out: Option<&Path>,
        resolve: impl Fn(&Path, &str) -> anyhow::Result<PathBuf>,
    ) -> anyhow::Result<Sweep> {
        let f: SpecFile = toml::from_str(text).map_err(|e| bad(spec, e.to_string().trim()))?;
        let name = match &f.name {
            Some(n) => n.clone(),
            None => spec.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        };
        check_name(spec, &name)?;
        if f.configs.is_empty() {
            return Err(bad(spec, "configs is empty: name at least one base config"));
        }
        if f.seeds.is_empty() {
            return Err(bad(spec, "seeds is empty: give at least one seed, e.g. seeds = [0]"));
        }
        let mut seen = BTreeSet::new();
        for s in &f.seeds {
            if !seen.insert(*s) {
                return Err(bad(spec, format!("seeds: {s} appears twice")));
            }
        }
        if let Some(s) = &f.slurm {
            s.check().map_err(|m| bad(spec, m))?;
        }

        // The varied keys, each with its values; then the fixed ones.
        let mut vary_leaves = Vec::new();
        flatten("", &f.vary, &mut vary_leaves);
        let mut vary: Vec<(String, Vec<toml::Value>)> = Vec::new();
        for (k, v) in vary_leaves {
            let values = match v {
                toml::Value::Array(a) => a,
                other => {
                    return Err(bad(
                        spec,
                        format!("vary.{k} = {other}: give an array of values, e.g. {k} = [{other}]"),
                    ))
                }
            };
            if values.is_empty() {
                return Err(bad(spec, format!("vary.{k} is empty: give at least one value")));
            }
            vary.push((k, values));
        }
        let mut set = Vec::new();
        flatten("", &f.set, &mut set);
        for (field, k) in set.iter().map(|(k, _)| ("set", k)).chain(vary.iter().map(|(k, _)| ("vary", k))) {
            if k == "seed" {
                return Err(bad(spec, format!("{field}.seed: the seeds come from `seeds`")));
            }
        }
        if let Some((k, _)) = set.iter().find(|(k, _)| vary.iter().any(|(v, _)| v == k)) {
            return Err(bad(spec, format!("{k} is both in `set` and in `vary`")));
        }

        let out = out.map(Path::to_path_buf).unwrap_or(f.out);
        let out = if out.is_absolute() { out } else { std::env::current_dir()?.join(out) };

        let mut variants = Vec::new();
        let mut stems = BTreeSet::new();
        for (i, cfg_path) in f.configs.iter().enumerate() {
            let field = format!("configs[{i}]");
            let path = resolve(cfg_path, &format!("{}: {field}", spec.display()))?;
            // The base as a complete table (defaults written out), so that a dotted key such as
            // `reacher.substeps` lands in a whole `[reacher]` table.
            let base_cfg = TrainConfig::from_file(&path).map_err(|e| match e {
                crate::deep::config::ConfigError::Io { source, .. } => {
                    bad(spec, format!("{field} = {:?}: cannot read it: {source}", cfg_path.display()))
                }
                other => bad(spec, format!("{field}: {}", other.to_string().trim())),
            })?;
            let base = match toml::Value::try_from(&base_cfg) {
                Ok(toml::Value::Table(t)) => t,
                _ => return Err(bad(spec, format!("{field}: cannot write {} back as TOML", path.display()))),
            };
            let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            if !stems.insert(stem.clone()) {
                return Err(bad(
                    spec,
                    format!("{field}: another base config is also named {stem}; rename one"),
                ));
            }
            // Each key and value alone first, so that an error names the one at fault.
            let in_base = |what: &str, e: String| {
                bad(spec, format!("{what}: {e} (base config {})", cfg_path.display()))
            };
            for (k, v) in &set {
                build(&base, &[(k.clone(), v.clone())]).map_err(|e| in_base(&format!("set.{k} = {v}"), e))?;
            }
            for (k, values) in &vary {
                for v in values {
                    build(&base, &[(k.clone(), v.clone())])
                        .map_err(|e| in_base(&format!("vary.{k} = {v}"), e))?;
                }
            }
            // Every combination, the first key slowest.
            let combos =
                vary.iter().fold(vec![Vec::new()], |acc: Vec<Vec<(String, toml::Value)>>, (k, vs)| {
                    acc.iter()
                        .flat_map(|c| {
                            vs.iter().map(move |v| {
                                let mut c = c.clone();
                                c.push((k.clone(), v.clone()));
                                c
                            })
                        })
                        .collect()
                });
            for values in combos {
                let mut name = stem.clone();
                for (k, v) in &values {
                    name.push_str(&format!("-{k}={}", value_word(v)));
                }
                let assign: Vec<_> = set.iter().cloned().chain(values.iter().cloned()).collect();
                let (config, toml) = build(&base, &assign).map_err(|e| {
                    let vals: Vec<String> = values.iter().map(|(k, v)| format!("{k} = {v}")).collect();
                    in_base(&format!("vary combination {}", vals.join(", ")), e)
                })?;
                if variants.iter().any(|v: &Variant| v.name == name) {
                    return Err(bad(
                        spec,
                        format!(
                            "two variants are both named {name} (values that differ only in punctuation)"
                        ),
                    ));
                }
                variants.push(Variant { name, base: path.clone(), values, config, toml });
            }
        }

        let mut jobs = Vec::new();
        for (vi, v) in variants.iter().enumerate() {
            for &seed in &f.seeds {
                jobs.push(Job {
                    index: jobs.len(),
                    variant: vi,
                    variant_name: v.name.clone(),
                    seed,
                    config_path: out.join("configs").join(format!("{}.toml", v.name)),
                    run: out.join(&v.name).join(format!("sfdqn-s{seed}")),
                    config: TrainConfig { seed, ..v.config.clone() },
                });
            }
        }
        Ok(Sweep { name, spec: spec.to_path_buf(), out, seeds: f.seeds, variants, jobs, slurm: f.slurm })
    }

    /// The manifest of this sweep.
    pub fn manifest(&self) -> Manifest {
        let rel =
            |p: &Path| p.strip_prefix(&self.out).map(Path::to_path_buf).unwrap_or_else(|_| p.to_path_buf());
        Manifest {
            name: self.name.clone(),
            spec: self.spec.clone(),
            seeds: self.seeds.clone(),
            jobs: self
                .jobs
                .iter()
                .map(|j| ManifestJob {
                    index: j.index,
                    variant: j.variant_name.clone(),
                    values: self.variants[j.variant]
                        .values
                        .iter()
                        .map(|(k, v)| format!("{k} = {v}"))
                        .collect(),
                    seed: j.seed,
                    config: rel(&j.config_path),
                    run: rel(&j.run),
                })
                .collect(),
        }
    }

    /// Writes the manifest and each variant's config into the sweep folder. A config file
    /// that is already there must hold the same text: a sweep folder never has a job's config
    /// replaced under its run.
    pub fn materialize(&self) -> anyhow::Result<()> {
        let configs = self.out.join("configs");
        // Every file checked before any is written.
        let mut to_write = Vec::new();
        for v in &self.variants {
            let p = configs.join(format!("{}.toml", v.name));
            match std::fs::read_to_string(&p) {
                Ok(old) if old == v.toml => {}
                Ok(_) => anyhow::bail!(
                    "{} exists with another config than the spec now gives variant {}; give the sweep \
                     another `out`, or move the folder away",
                    p.display(),
                    v.name
                ),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => to_write.push((p, v)),
                Err(e) => anyhow::bail!("reading {}: {e}", p.display()),
            }
        }
        std::fs::create_dir_all(&configs)
            .map_err(|e| anyhow::anyhow!("creating {}: {e}", configs.display()))?;
        for (p, v) in to_write {
            write_atomic(&p, v.toml.as_bytes())?;
        }
        write_atomic(&self.out.join(MANIFEST), serde_json::to_string_pretty(&self.manifest())?.as_bytes())
    }
}

/// Writes `bytes` to `path` through a temporary file and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes).map_err(|e| anyhow::anyhow!("writing {}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, path).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMOKE: &str = include_str!("../../../configs/smoke.toml");

    /// A folder of base configs for one test (tests run in parallel in one process).
    fn dir(test: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sf-sweep-spec-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("smoke.toml"), SMOKE).unwrap();
        std::fs::write(d.join("other.toml"), SMOKE.replace("hidden = [32, 32]", "hidden = [16, 16]"))
            .unwrap();
        d
    }

    fn load(spec: &str) -> anyhow::Result<Sweep> {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let d = dir(&format!("load{}", NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)));
        let text = spec.replace("DIR", &d.display().to_string());
        let s = Sweep::from_toml(Path::new("sweeps/t.toml"), &text, None, |p, _| Ok(p.to_path_buf()));
        // The sweep holds what it read; nothing was written under `out`.
        std::fs::remove_dir_all(&d).unwrap();
        s
    }

    fn err(spec: &str) -> String {
        format!("{:#}", load(spec).unwrap_err())
    }

    #[test]
    fn a_spec_expands_into_every_config_combination_and_seed() {
        let s = load(
            r#"configs = ["DIR/smoke.toml", "DIR/other.toml"]
               seeds = [3, 1]
               out = "DIR/out"
               set = { steps_per_task = 100, warmup = 50 }
               [vary]
               lr = [1e-3, 3e-4]
               head = ["plain", "dueling"]
               reacher.substeps = [1, 2]"#,
        )
        .unwrap();
        assert_eq!(s.name, "t");
        // 2 bases × 2 heads × 2 lr × 2 substeps, keys in sorted order, the first slowest.
        assert_eq!(s.variants.len(), 16);
        assert_eq!(s.jobs.len(), 32);
        assert_eq!(s.variants[0].name, "smoke-head=plain-lr=0.001-reacher.substeps=1");
        assert_eq!(s.variants[1].name, "smoke-head=plain-lr=0.001-reacher.substeps=2");
        assert_eq!(s.variants[15].name, "other-head=dueling-lr=0.0003-reacher.substeps=2");
        let v = &s.variants[15];
        assert_eq!(v.config.lr, 3e-4);
        assert_eq!(v.config.head, crate::deep::config::Head::Dueling);
        assert_eq!(v.config.reacher.substeps, 2);
        assert_eq!(v.config.hidden, vec![16, 16]);
        assert_eq!((v.config.steps_per_task, v.config.warmup), (100, 50));
        // Jobs: variant-major, seeds in the spec's order, each with its own run directory.
        let j = &s.jobs[3];
        assert_eq!((j.index, j.variant, j.seed), (3, 1, 1));
        assert_eq!(j.config.seed, 1);
        assert!(j.run.ends_with("out/smoke-head=plain-lr=0.001-reacher.substeps=2/sfdqn-s1"), "{j:?}");
        assert!(j.config_path.ends_with("out/configs/smoke-head=plain-lr=0.001-reacher.substeps=2.toml"));
        assert_eq!(j.total_steps(), 400);
        // The written config parses back to the same thing.
        assert_eq!(TrainConfig::from_toml(&v.toml).unwrap(), v.config);
        let m = s.manifest();
        assert_eq!(m.jobs[3].run, Path::new("smoke-head=plain-lr=0.001-reacher.substeps=2/sfdqn-s1"));
        assert_eq!(m.jobs[3].values, ["head = \"plain\"", "lr = 0.001", "reacher.substeps = 2"]);
    }

    #[test]
    fn without_vary_each_base_config_is_one_variant() {
        let s = load("configs = [\"DIR/smoke.toml\"]\nseeds = [0]\nout = \"o\"\nname = \"x\"").unwrap();
        assert_eq!((s.name.as_str(), s.variants.len(), s.jobs.len()), ("x", 1, 1));
        assert_eq!(s.variants[0].name, "smoke");
        assert!(s.out.is_absolute());
    }

    #[test]
    fn bad_specs_name_the_field_and_value() {
        let base = "configs = [\"DIR/smoke.toml\"]\nout = \"o\"\n";
        let e = err(&format!("{base}seeds = []"));
        assert!(e.contains("sweeps/t.toml: seeds is empty"), "{e}");
        let e = err(&format!("{base}seeds = [1, 1]"));
        assert!(e.contains("seeds: 1 appears twice"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nlearning_rate = [1e-3]"));
        assert!(e.contains("vary.learning_rate = 0.001: unknown field `learning_rate`"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nlr = [1e-3, -1.0]"));
        assert!(e.contains("vary.lr = -1.0: lr = -1 must be positive"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nlr = 1e-3"));
        assert!(e.contains("vary.lr = 0.001: give an array of values"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nlr = []"));
        assert!(e.contains("vary.lr is empty"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nseed = [1, 2]"));
        assert!(e.contains("vary.seed: the seeds come from `seeds`"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nreacher.no_such = [1]"));
        assert!(e.contains("vary.reacher.no_such = 1: unknown field `no_such`"), "{e}");
        let e = err(&format!("{base}seeds = [0]\n[vary]\nbatch = [64]\nreplay = [32]"));
        assert!(
            e.contains("vary combination batch = 64, replay = 32: batch = 64 exceeds replay = 32"),
            "{e}"
        );
        let e = err("configs = []\nout = \"o\"\nseeds = [0]");
        assert!(e.contains("configs is empty"), "{e}");
        let e = err("configs = [\"DIR/nope.toml\"]\nout = \"o\"\nseeds = [0]");
        assert!(e.contains("configs[0] = ") && e.contains("nope.toml\": cannot read it"), "{e}");
        let e = err(&format!("{base}seeds = [0]\nseedz = [1]"));
        assert!(e.contains("unknown field `seedz`"), "{e}");
        let e = err(&format!("{base}seeds = [0]\nname = \"a b\""));
        assert!(e.contains("name = \"a b\""), "{e}");
        let e = err(&format!("{base}seeds = [0]\nset = {{ lr = 1e-3 }}\n[vary]\nlr = [1e-3]"));
        assert!(e.contains("lr is both in `set` and in `vary`"), "{e}");
    }

    #[test]
    fn materialize_never_replaces_a_different_config() {
        let d = dir("materialize");
        let spec = |lr: &str| {
            format!(
                "configs = [\"{0}/smoke.toml\"]\nseeds = [0]\nout = \"{0}/mat\"\nset = {{ lr = {lr} }}",
                d.display()
            )
        };
        let _ = std::fs::remove_dir_all(d.join("mat"));
        let p = Path::new("t.toml");
        let s = Sweep::from_toml(p, &spec("1e-3"), None, |p, _| Ok(p.to_path_buf())).unwrap();
        s.materialize().unwrap();
        s.materialize().unwrap(); // the same spec again: fine
        assert_eq!(read_manifest(&s.out).unwrap(), s.manifest());
        assert_eq!(s.jobs[0].state().unwrap(), JobState::New);
        let s2 = Sweep::from_toml(p, &spec("2e-3"), None, |p, _| Ok(p.to_path_buf())).unwrap();
        let e = s2.materialize().unwrap_err().to_string();
        assert!(e.contains("exists with another config"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}

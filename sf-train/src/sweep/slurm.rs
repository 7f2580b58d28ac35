//! The Slurm side of a sweep: the `sbatch --array` script (one array index per job), and the
//! parsers of what `sbatch`, `squeue`, `sacct` and `scontrol` print about it.
//!
//! The script is self-contained and readable: a `case` on `$SLURM_ARRAY_TASK_ID` maps each
//! index to its job's `sf-train reacher train` command, with `--resume` when the run directory
//! already holds a checkpoint. Only jobs that have not finished get an index in `--array`, so
//! resubmitting skips finished jobs and resumes interrupted ones.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::spec::{Job, Sweep};

/// The spec's `[slurm]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlurmSpec {
    /// `--cpus-per-task` of each array task (training runs on one thread; more only helps
    /// candle's matmuls on wide networks).
    pub cpus_per_task: u32,
    /// `--time`: `MM`, `MM:SS`, `HH:MM:SS`, `D-HH`, `D-HH:MM` or `D-HH:MM:SS`.
    pub time: String,
    /// `--mem`: a size with an optional K, M, G or T suffix (`2G`).
    pub mem: String,
    /// `--output`, with sbatch's `%A` (array job id), `%a` (index), `%x` (job name); relative to
    /// the sweep folder. Default `logs/%x-%A_%a.log`.
    pub output: Option<String>,
    /// `--partition`; omitted: the cluster's default.
    pub partition: Option<String>,
    /// `--account`; omitted: the user's default.
    pub account: Option<String>,
    /// The `sf-train` the nodes run; default: the one submitting (it must then be on a path
    /// every node sees).
    pub binary: Option<PathBuf>,
}

/// The default `output` pattern.
pub const DEFAULT_OUTPUT: &str = "logs/%x-%A_%a.log";

/// A Slurm time limit, as `sbatch --time` takes it.
fn valid_time(t: &str) -> bool {
    let nums = |s: &str, n: usize| {
        let parts: Vec<&str> = s.split(':').collect();
        parts.len() <= n
            && parts.iter().all(|p| !p.is_empty() && p.len() <= 4 && p.bytes().all(|b| b.is_ascii_digit()))
    };
    match t.split_once('-') {
        Some((days, rest)) => nums(days, 1) && nums(rest, 3),
        None => nums(t, 3),
    }
}

/// A memory size, as `sbatch --mem` takes it.
fn valid_mem(m: &str) -> bool {
    let digits = m.trim_end_matches(['K', 'M', 'G', 'T', 'k', 'm', 'g', 't']);
    !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) && m.len() - digits.len() <= 1
}

/// No whitespace or quote that could end a `#SBATCH` line's value.
fn one_word(s: &str) -> bool {
    !s.is_empty() && !s.chars().any(|c| c.is_whitespace() || c == '\'' || c == '"' || c.is_control())
}

impl SlurmSpec {
    /// Checks every value, naming the field.
    pub fn check(&self) -> Result<(), String> {
        if self.cpus_per_task == 0 {
            return Err("slurm.cpus_per_task must be at least 1".into());
        }
        if !valid_time(&self.time) {
            return Err(format!(
                "slurm.time = {:?}: give MM, MM:SS, HH:MM:SS, D-HH, D-HH:MM or D-HH:MM:SS",
                self.time
            ));
        }
        if !valid_mem(&self.mem) {
            return Err(format!("slurm.mem = {:?}: give a size such as 500M or 2G", self.mem));
        }
        for (field, v) in
            [("partition", &self.partition), ("account", &self.account), ("output", &self.output)]
        {
            if let Some(v) = v {
                if !one_word(v) {
                    return Err(format!("slurm.{field} = {v:?}: one word, without spaces or quotes"));
                }
            }
        }
        Ok(())
    }

    /// The `--output` pattern, absolute.
    pub fn output_pattern(&self, out: &Path) -> PathBuf {
        out.join(self.output.as_deref().unwrap_or(DEFAULT_OUTPUT))
    }
}

/// Indices as sbatch's `--array` list: `0-3`, `1,3-5`.
pub fn array_ranges(indices: &[usize]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < indices.len() {
        let start = indices[i];
        let mut end = start;
        while i + 1 < indices.len() && indices[i + 1] == end + 1 {
            i += 1;
            end = indices[i];
        }
        parts.push(if start == end { format!("{start}") } else { format!("{start}-{end}") });
        i += 1;
    }
    parts.join(",")
}

/// `s` in single quotes for bash.
pub fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// The Slurm job name of a sweep.
pub fn job_name(sweep: &Sweep) -> String {
    format!("sf-sweep-{}", sweep.name)
}

/// The array script for `pending` (the jobs to run), at most `limit` at a time when given.
pub fn sbatch_script(
    sweep: &Sweep,
    slurm: &SlurmSpec,
    pending: &[&Job],
    limit: Option<usize>,
    binary: &Path,
) -> String {
    let indices: Vec<usize> = pending.iter().map(|j| j.index).collect();
    let mut array = array_ranges(&indices);
    if let Some(n) = limit {
        array.push_str(&format!("%{n}"));
    }
    let mut s = String::new();
    s.push_str("#!/bin/bash\n");
    s.push_str(&format!(
        "# sf-train sweep {:?}: {} of its {} jobs, one array index each (the job's index in\n\
         # sweep.json). Written by `sf-train sweep --backend slurm`; submit it again with the same\n\
         # command: finished jobs are left out and interrupted ones resume from their checkpoint.\n",
        sweep.name,
        pending.len(),
        sweep.jobs.len()
    ));
    s.push_str(&format!("#SBATCH --job-name={}\n", job_name(sweep)));
    s.push_str(&format!("#SBATCH --array={array}\n"));
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", slurm.cpus_per_task));
    s.push_str(&format!("#SBATCH --time={}\n", slurm.time));
    s.push_str(&format!("#SBATCH --mem={}\n", slurm.mem));
    s.push_str(&format!("#SBATCH --output={}\n", slurm.output_pattern(&sweep.out).display()));
    if let Some(p) = &slurm.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(a) = &slurm.account {
        s.push_str(&format!("#SBATCH --account={a}\n"));
    }
    s.push_str("set -euo pipefail\n");
    s.push_str(&format!("SF_TRAIN={}\n", sh_quote(&binary.display().to_string())));
    s.push_str(
        "\n# config, run directory, seed\n\
         train() {\n\
         \x20   echo \"job $SLURM_ARRAY_TASK_ID on $(hostname): $2\"\n\
         \x20   if [ -f \"$2/latest\" ]; then\n\
         \x20       exec \"$SF_TRAIN\" reacher train --config \"$1\" --out \"$2\" --seed \"$3\" --resume\n\
         \x20   fi\n\
         \x20   exec \"$SF_TRAIN\" reacher train --config \"$1\" --out \"$2\" --seed \"$3\"\n\
         }\n\n\
         case \"$SLURM_ARRAY_TASK_ID\" in\n",
    );
    for j in &sweep.jobs {
        s.push_str(&format!(
            "    {}) train {} {} {} ;;\n",
            j.index,
            sh_quote(&j.config_path.display().to_string()),
            sh_quote(&j.run.display().to_string()),
            j.seed
        ));
    }
    s.push_str("    *) echo \"no job $SLURM_ARRAY_TASK_ID in this sweep\" >&2; exit 2 ;;\nesac\n");
    s
}

/// The job id `sbatch --parsable` prints (`1234` or `1234;cluster`).
pub fn parse_sbatch(stdout: &str) -> Option<u64> {
    stdout.trim().lines().last()?.split(';').next()?.trim().parse().ok()
}

/// What Slurm says about one array task.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TaskState {
    /// The array index.
    pub index: usize,
    /// `PENDING`, `RUNNING`, `COMPLETED`, `FAILED`, `TIMEOUT`, `OUT_OF_MEMORY`, …
    pub state: String,
    /// `exit:signal`, when known.
    pub exit_code: Option<String>,
    /// The task's log, when Slurm says.
    pub stdout: Option<PathBuf>,
    /// squeue's reason (`Resources`, `Priority`, …), when pending.
    pub reason: Option<String>,
}

/// `squeue -h -r -j ID -o '%K|%T|%r'`: one line per array task still queued or running. A
/// pending range that squeue has not split (`3-5` even with `-r`) gives one state per index.
pub fn parse_squeue(stdout: &str) -> Vec<TaskState> {
    let mut out = Vec::new();
    for line in stdout.lines() {
        let f: Vec<&str> = line.trim().split('|').collect();
        let [idx, state, reason] = f[..] else { continue };
        let reason = (!reason.is_empty() && reason != "None").then(|| reason.to_string());
        for index in expand_indices(idx) {
            out.push(TaskState {
                index,
                state: state.to_string(),
                exit_code: None,
                stdout: None,
                reason: reason.clone(),
            });
        }
    }
    out
}

/// `3`, `3-5`, `[3-5%2]`, `1,4` as indices.
fn expand_indices(s: &str) -> Vec<usize> {
    let s = s.trim().trim_start_matches('[').trim_end_matches(']');
    let s = s.split('%').next().unwrap_or(s);
    let mut out = Vec::new();
    for part in s.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                    out.extend(a..=b);
                }
            }
            None => out.extend(part.parse::<usize>().ok()),
        }
    }
    out
}

/// `sacct -j ID -n -P -X -o JobID,State,ExitCode`: lines `ID_INDEX|STATE|EXIT:SIGNAL`. Lines
/// for other jobs (or the array's own summary line `ID_[…]`) are skipped.
pub fn parse_sacct(stdout: &str, job: u64) -> Vec<TaskState> {
    let prefix = format!("{job}_");
    let mut out = Vec::new();
    for line in stdout.lines() {
        let f: Vec<&str> = line.trim().split('|').collect();
        let [id, state, exit] = f[..] else { continue };
        let Some(index) = id.strip_prefix(&prefix).and_then(|i| i.parse::<usize>().ok()) else { continue };
        // `CANCELLED by 0` → `CANCELLED`.
        let state = state.split_whitespace().next().unwrap_or(state).to_string();
        out.push(TaskState { index, state, exit_code: Some(exit.to_string()), stdout: None, reason: None });
    }
    out
}

/// `scontrol show job -o ID`: one line per array task, `Key=Value` words. Used when sacct
/// has no accounting storage to read (a cluster without slurmdbd) and for the log paths.
pub fn parse_scontrol(stdout: &str) -> Vec<TaskState> {
    let mut out = Vec::new();
    for line in stdout.lines() {
        let get = |key: &str| {
            line.split_whitespace().find_map(|w| w.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
        };
        let (Some(index), Some(state)) = (get("ArrayTaskId"), get("JobState")) else { continue };
        for index in expand_indices(index) {
            out.push(TaskState {
                index,
                state: state.to_string(),
                exit_code: get("ExitCode").map(str::to_string),
                stdout: get("StdOut").map(PathBuf::from),
                reason: get("Reason").filter(|r| *r != "None").map(str::to_string),
            });
        }
    }
    out
}

/// The log of array task `index`: the output pattern with `%A`, `%a`, `%x`, `%j` (when
/// `task_job` is known) and `%%` replaced. `None` if another `%` code is left.
pub fn log_path(
    pattern: &Path,
    name: &str,
    job: u64,
    index: usize,
    task_job: Option<u64>,
) -> Option<PathBuf> {
    let p = pattern.display().to_string();
    let mut s = String::new();
    let mut chars = p.chars();
    while let Some(c) = chars.next() {
        if c != '%' {
            s.push(c);
            continue;
        }
        match chars.next() {
            Some('A') => s.push_str(&job.to_string()),
            Some('a') => s.push_str(&index.to_string()),
            Some('x') => s.push_str(name),
            Some('j') => s.push_str(&task_job?.to_string()),
            Some('%') => s.push('%'),
            _ => return None,
        }
    }
    Some(PathBuf::from(s))
}

/// Whether a state is final.
pub fn is_final(state: &str) -> bool {
    !matches!(
        state,
        "PENDING"
            | "RUNNING"
            | "CONFIGURING"
            | "COMPLETING"
            | "REQUEUED"
            | "RESIZING"
            | "SUSPENDED"
            | "STAGE_OUT"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The test sweep, its base config in a folder of the test's own (tests run in parallel).
    fn sweep(test: &str) -> Sweep {
        let d = std::env::temp_dir().join(format!("sf-sweep-slurm-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("smoke.toml"), include_str!("../../../configs/smoke.toml")).unwrap();
        let spec = format!(
            "name = \"smoke\"\nconfigs = [\"{0}/smoke.toml\"]\nseeds = [0, 1]\nout = \"/shared/it's/sw\"\n\
             [vary]\nlr = [1e-3, 3e-4]\n\
             [slurm]\ncpus_per_task = 1\ntime = \"00:05:00\"\nmem = \"1G\"\npartition = \"debug\"\naccount = \"proj\"\n",
            d.display()
        );
        let s = Sweep::from_toml(Path::new("s.toml"), &spec, None, |p, _| Ok(p.to_path_buf())).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
        s
    }

    #[test]
    fn the_script_has_one_array_index_per_pending_job() {
        let s = sweep("pending");
        let slurm = s.slurm.clone().unwrap();
        let pending: Vec<&Job> = s.jobs.iter().filter(|j| j.index != 1).collect();
        let script = sbatch_script(&s, &slurm, &pending, Some(2), Path::new("/opt/sf-train"));
        let lines: Vec<&str> = script.lines().collect();
        for want in [
            "#SBATCH --job-name=sf-sweep-smoke",
            "#SBATCH --array=0,2-3%2",
            "#SBATCH --cpus-per-task=1",
            "#SBATCH --time=00:05:00",
            "#SBATCH --mem=1G",
            "#SBATCH --output=/shared/it's/sw/logs/%x-%A_%a.log",
            "#SBATCH --partition=debug",
            "#SBATCH --account=proj",
            "SF_TRAIN='/opt/sf-train'",
            r"    0) train '/shared/it'\''s/sw/configs/smoke-lr=0.001.toml' '/shared/it'\''s/sw/smoke-lr=0.001/sfdqn-s0' 0 ;;",
            r"    3) train '/shared/it'\''s/sw/configs/smoke-lr=0.0003.toml' '/shared/it'\''s/sw/smoke-lr=0.0003/sfdqn-s1' 1 ;;",
        ] {
            assert!(lines.contains(&want), "no line {want:?} in\n{script}");
        }
        // #SBATCH lines must come before the first command, or sbatch ignores them.
        let first_cmd = lines.iter().position(|l| l.starts_with("set -euo")).unwrap();
        assert!(lines.iter().rposition(|l| l.starts_with("#SBATCH")).unwrap() < first_cmd);
        // Without partition and account, neither line.
        let bare = SlurmSpec { partition: None, account: None, ..slurm };
        let script = sbatch_script(&s, &bare, &pending, None, Path::new("/b"));
        assert!(!script.contains("--partition") && !script.contains("--account"));
        assert!(script.contains("#SBATCH --array=0,2-3\n"));
    }

    #[test]
    fn the_script_runs_under_bash() {
        // Syntax only: `bash -n`.
        let s = sweep("bash");
        let slurm = s.slurm.clone().unwrap();
        let all: Vec<&Job> = s.jobs.iter().collect();
        let script = sbatch_script(&s, &slurm, &all, None, Path::new("/b"));
        let mut child =
            std::process::Command::new("bash").arg("-n").stdin(std::process::Stdio::piped()).spawn().unwrap();
        std::io::Write::write_all(child.stdin.as_mut().unwrap(), script.as_bytes()).unwrap();
        drop(child.stdin.take());
        assert!(child.wait().unwrap().success(), "{script}");
    }

    #[test]
    fn array_lists_collapse_runs() {
        assert_eq!(array_ranges(&[0, 1, 2, 3]), "0-3");
        assert_eq!(array_ranges(&[1, 3, 4, 5, 9]), "1,3-5,9");
        assert_eq!(array_ranges(&[7]), "7");
        assert_eq!(expand_indices("[3-5%2]"), vec![3, 4, 5]);
        assert_eq!(expand_indices("1,4"), vec![1, 4]);
    }

    #[test]
    fn slurm_values_are_checked() {
        let ok = SlurmSpec {
            cpus_per_task: 1,
            time: "10".into(),
            mem: "2G".into(),
            output: None,
            partition: None,
            account: None,
            binary: None,
        };
        for t in ["10", "10:00", "01:00:00", "1-0", "1-01:00", "2-00:00:00"] {
            assert!(SlurmSpec { time: t.into(), ..ok.clone() }.check().is_ok(), "{t}");
        }
        for (s, want) in [
            (SlurmSpec { time: "1h".into(), ..ok.clone() }, "slurm.time = \"1h\""),
            (SlurmSpec { time: "1:2:3:4".into(), ..ok.clone() }, "slurm.time"),
            (SlurmSpec { mem: "lots".into(), ..ok.clone() }, "slurm.mem = \"lots\""),
            (SlurmSpec { mem: "2GB".into(), ..ok.clone() }, "slurm.mem"),
            (SlurmSpec { cpus_per_task: 0, ..ok.clone() }, "slurm.cpus_per_task"),
            (SlurmSpec { partition: Some("a b".into()), ..ok.clone() }, "slurm.partition = \"a b\""),
        ] {
            let e = s.check().unwrap_err();
            assert!(e.contains(want), "{e}");
        }
    }

    #[test]
    fn slurm_outputs_parse() {
        assert_eq!(parse_sbatch("1234\n"), Some(1234));
        assert_eq!(parse_sbatch("1234;cluster\n"), Some(1234));
        assert_eq!(parse_sbatch("sbatch: error"), None);
        let q = parse_squeue("0|RUNNING|None\n[2-3%2]|PENDING|JobArrayTaskLimit\n");
        assert_eq!(q.len(), 3);
        assert_eq!((q[0].index, q[0].state.as_str(), q[0].reason.as_deref()), (0, "RUNNING", None));
        assert_eq!((q[2].index, q[2].reason.as_deref()), (3, Some("JobArrayTaskLimit")));
        let a = parse_sacct(
            "17_[4]|PENDING|0:0\n17_0|COMPLETED|0:0\n17_1|FAILED|1:0\n17_2|CANCELLED by 0|0:15\n",
            17,
        );
        assert_eq!(a.len(), 3);
        assert_eq!((a[1].index, a[1].state.as_str(), a[1].exit_code.as_deref()), (1, "FAILED", Some("1:0")));
        assert_eq!(a[2].state, "CANCELLED");
        // As Slurm 22.05 prints it (trimmed).
        let c = parse_scontrol(
            "JobId=3 ArrayJobId=1 ArrayTaskId=1 JobName=j.sh JobState=FAILED Reason=NonZeroExitCode \
             ExitCode=4:0 StdOut=/tmp/out-1_1.log\n\
             JobId=2 ArrayJobId=1 ArrayTaskId=0 JobName=j.sh JobState=COMPLETED Reason=None ExitCode=0:0 StdOut=/tmp/out-1_0.log\n",
        );
        assert_eq!(c.len(), 2);
        assert_eq!(
            c[0],
            TaskState {
                index: 1,
                state: "FAILED".into(),
                exit_code: Some("4:0".into()),
                stdout: Some("/tmp/out-1_1.log".into()),
                reason: Some("NonZeroExitCode".into()),
            }
        );
        assert!(is_final("FAILED") && is_final("COMPLETED") && !is_final("PENDING"));
    }

    #[test]
    fn log_paths_follow_the_output_pattern() {
        let p = Path::new("/s/logs/%x-%A_%a.log");
        assert_eq!(
            log_path(p, "sf-sweep-a", 12, 3, None),
            Some(PathBuf::from("/s/logs/sf-sweep-a-12_3.log"))
        );
        assert_eq!(log_path(Path::new("/s/%j.log"), "n", 12, 3, Some(15)), Some(PathBuf::from("/s/15.log")));
        assert_eq!(log_path(Path::new("/s/%j.log"), "n", 12, 3, None), None);
        assert_eq!(log_path(Path::new("/s/%N.log"), "n", 12, 3, None), None);
    }
}

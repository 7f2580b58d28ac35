//! `sf-train sweep`: runs a sweep spec's jobs here (`--backend local`) or as a Slurm job array
//! (`--backend slurm`), then merges the finished ones as `reacher results` does.

use std::collections::{BTreeMap, VecDeque};
use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use sf_train::sweep::slurm::{self, SlurmSpec, TaskState};
use sf_train::sweep::spec::{Job, JobState, Sweep};

/// Where the jobs run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// Child processes on this machine, `--jobs` at a time.
    Local,
    /// One `sbatch --array` submission, followed with squeue and sacct.
    Slurm,
}

#[derive(clap::Args)]
pub struct SweepCli {
    /// The sweep spec (TOML; see docs/SWEEPS.md).
    #[arg(long, value_name = "FILE")]
    pub spec: PathBuf,
    /// Where the jobs run.
    #[arg(long, value_enum)]
    pub backend: Backend,
    /// Jobs at a time: local, default the number of cores; slurm, the array's task limit
    /// (`--array=…%N`), default none.
    #[arg(long, value_parser = super::positive, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print what would run (slurm: the array script) and write nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// The sweep folder, in place of the spec's `out`.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Evaluation episodes per test target when the finished sweep is merged into OUT/results.
    #[arg(long, default_value_t = 30, value_parser = super::positive)]
    pub episodes: usize,
    /// Seconds between two squeue polls (slurm).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u64).range(1..))]
    pub poll: u64,
}

/// How a job ended, for the summary.
#[derive(Debug, Clone)]
struct Outcome {
    /// `trained`, `resumed`, `skipped` or `FAILED`.
    status: &'static str,
    /// Steps reached / of the run.
    steps: Option<(usize, usize)>,
    /// Wall time of this submission's process (s).
    secs: Option<f64>,
    /// Its log.
    log: Option<PathBuf>,
    /// For a failure: what Slurm or the exit status says.
    detail: Option<String>,
}

pub fn sweep(a: &SweepCli) -> anyhow::Result<ExitCode> {
    let spec = super::resolve_input(&a.spec, "--spec")?;
    let sweep = Sweep::load(&spec, a.out.as_deref(), super::resolve_input)?;
    let states: Vec<JobState> = sweep.jobs.iter().map(Job::state).collect::<anyhow::Result<_>>()?;
    let count = |f: fn(&JobState) -> bool| states.iter().filter(|s| f(s)).count();
    let plan = format!(
        "sweep {}: {} jobs ({} × {}) in {}: {} new, {} interrupted (resumed), {} finished (skipped)",
        sweep.name,
        sweep.jobs.len(),
        plural(sweep.variants.len(), "variant"),
        plural(sweep.seeds.len(), "seed"),
        sweep.out.display(),
        count(|s| *s == JobState::New),
        count(|s| matches!(s, JobState::Interrupted { .. })),
        count(|s| matches!(s, JobState::Finished { .. })),
    );
    // A dry run's script goes to stdout alone, so that `> sweep.sbatch` keeps it runnable.
    if a.dry_run && a.backend == Backend::Slurm {
        eprintln!("{plan}");
    } else {
        println!("{plan}");
    }
    let pending: Vec<&Job> = sweep
        .jobs
        .iter()
        .zip(&states)
        .filter(|(_, s)| !matches!(s, JobState::Finished { .. }))
        .map(|(j, _)| j)
        .collect();
    let exe = std::env::current_exe().context("finding the sf-train binary")?;
    let started = Instant::now();
    let outcomes = match a.backend {
        Backend::Local => {
            let jobs =
                a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
            if a.dry_run {
                for j in &pending {
                    let resume = matches!(states[j.index], JobState::Interrupted { .. });
                    println!("job {}: {}", j.index, train_command(&exe, j, resume).join(" "));
                }
                println!("dry run: {} jobs, {jobs} at a time; nothing written", pending.len());
                return Ok(ExitCode::SUCCESS);
            }
            sweep.materialize()?;
            run_local(&sweep, &states, &exe, jobs)?
        }
        Backend::Slurm => {
            let s = sweep.slurm.as_ref().with_context(|| {
                format!(
                    "--backend slurm: {} has no [slurm] table (cpus_per_task, time, mem; see docs/SWEEPS.md)",
                    spec.display()
                )
            })?;
            let binary =
                s.binary.clone().unwrap_or_else(|| std::fs::canonicalize(&exe).unwrap_or(exe.clone()));
            let script = slurm::sbatch_script(&sweep, s, &pending, a.jobs, &binary);
            if a.dry_run {
                print!("{script}");
                if pending.is_empty() {
                    println!("# every job has finished: nothing would be submitted");
                }
                return Ok(ExitCode::SUCCESS);
            }
            sweep.materialize()?;
            run_slurm(&sweep, s, &states, &pending, &script, a.poll)?
        }
    };
    let failed = summary(&sweep, &outcomes, started.elapsed().as_secs_f64());
    if !failed.is_empty() {
        anyhow::bail!(
            "{} of {} jobs failed: {}; submit the sweep again to resume them",
            failed.len(),
            sweep.jobs.len(),
            failed.join(", ")
        );
    }
    let results = sweep.out.join("results");
    println!(
        "\nmerging the sweep: sf-train reacher results --runs {} --out {}",
        sweep.out.display(),
        results.display()
    );
    super::deep::sweep_results(&sweep.out, a.episodes, None, &results)
}

/// `1 seed`, `2 seeds`.
fn plural(n: usize, what: &str) -> String {
    format!("{n} {what}{}", if n == 1 { "" } else { "s" })
}

/// The `reacher train` command of a job.
fn train_command(exe: &Path, j: &Job, resume: bool) -> Vec<String> {
    let mut c = vec![
        exe.display().to_string(),
        "reacher".into(),
        "train".into(),
        "--config".into(),
        j.config_path.display().to_string(),
        "--out".into(),
        j.run.display().to_string(),
        "--seed".into(),
        j.seed.to_string(),
    ];
    if resume {
        c.push("--resume".into());
    }
    c
}

/// A plain progress line of `reacher train` (`step 300/6000 (5 %, 3 s): task 0 loss …`) as
/// (step, total, the message after the colon).
fn parse_progress(line: &str) -> Option<(usize, usize, String)> {
    let rest = line.strip_prefix("step ")?;
    let (counts, rest) = rest.split_once(' ')?;
    let (step, total) = counts.split_once('/')?;
    let msg = rest.split_once("): ").map(|(_, m)| m.to_string()).unwrap_or_default();
    Some((step.parse().ok()?, total.parse().ok()?, msg))
}

/// The last `n` lines of a file.
fn tail(path: &Path, n: usize) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[lines.len().saturating_sub(n)..].to_vec()
}

/// The newest progress line in a log.
fn last_progress(path: &Path) -> Option<(usize, usize, String)> {
    tail(path, 20).iter().rev().find_map(|l| parse_progress(l))
}

enum Event {
    Started(usize),
    Progress(usize, usize, usize, String),
    Done(usize, Result<(), String>, f64),
}

/// One job's progress, shown as a bar on a terminal and as plain lines elsewhere.
struct Display {
    multi: Option<MultiProgress>,
    bars: BTreeMap<usize, ProgressBar>,
    width: usize,
}

impl Display {
    fn new(width: usize) -> Display {
        let multi = std::io::stdout()
            .is_terminal()
            .then(|| MultiProgress::with_draw_target(ProgressDrawTarget::stdout()));
        Display { multi, bars: BTreeMap::new(), width }
    }

    fn line(&self, text: &str) {
        match &self.multi {
            Some(m) => {
                let _ = m.println(text);
            }
            None => println!("{text}"),
        }
    }

    fn progress(&mut self, job: &Job, step: usize, total: usize, msg: &str) {
        let name = format!("job {:>2} {:<w$}", job.index, job.label(), w = self.width);
        match &self.multi {
            Some(m) => {
                let bar = self.bars.entry(job.index).or_insert_with(|| {
                    let b = m.add(ProgressBar::new(total as u64));
                    b.set_style(
                        ProgressStyle::with_template("{prefix} {bar:24} {pos}/{len} {msg}")
                            .unwrap_or_else(|_| ProgressStyle::default_bar()),
                    );
                    b.set_prefix(name.clone());
                    b
                });
                bar.set_length(total as u64);
                bar.set_position(step as u64);
                bar.set_message(msg.to_string());
            }
            None => {
                let pct = 100.0 * step as f64 / total.max(1) as f64;
                println!("{name} step {step}/{total} ({pct:.0} %) {msg}");
            }
        }
    }

    fn note(&mut self, job: &Job, text: &str) {
        if let Some(b) = self.bars.remove(&job.index) {
            b.finish_and_clear();
        }
        self.line(&format!("job {:>2} {:<w$} {text}", job.index, job.label(), w = self.width));
    }
}

/// Runs the unfinished jobs as child processes, `parallel` at a time.
fn run_local(
    sweep: &Sweep,
    states: &[JobState],
    exe: &Path,
    parallel: usize,
) -> anyhow::Result<Vec<Outcome>> {
    let logs = sweep.out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let log_of = |j: &Job| logs.join(format!("{}-s{}.log", j.variant_name, j.seed));
    let mut outcomes: Vec<Outcome> = sweep
        .jobs
        .iter()
        .zip(states)
        .map(|(j, s)| Outcome {
            status: match s {
                JobState::Finished { .. } => "skipped",
                JobState::Interrupted { .. } => "resumed",
                JobState::New => "trained",
            },
            steps: match s {
                JobState::Finished { step } => Some((*step, j.total_steps())),
                _ => None,
            },
            secs: None,
            log: matches!(s, JobState::Finished { .. }).then(|| log_of(j)).filter(|p| p.exists()),
            detail: None,
        })
        .collect();
    let queue: VecDeque<usize> = sweep
        .jobs
        .iter()
        .filter(|j| !matches!(states[j.index], JobState::Finished { .. }))
        .map(|j| j.index)
        .collect();
    if queue.is_empty() {
        return Ok(outcomes);
    }
    let width = sweep.jobs.iter().map(|j| j.label().len()).max().unwrap_or(0);
    let mut display = Display::new(width);
    let (tx, rx) = mpsc::channel::<Event>();
    let queue = Arc::new(Mutex::new(queue));
    let workers = parallel.min(queue.lock().map(|q| q.len()).unwrap_or(1)).max(1);
    std::thread::scope(|scope| -> anyhow::Result<()> {
        for _ in 0..workers {
            let (tx, queue) = (tx.clone(), Arc::clone(&queue));
            let log_of = &log_of;
            // The lock is released as soon as the next index is taken.
            let next = move || queue.lock().ok().and_then(|mut q| q.pop_front());
            scope.spawn(move || {
                while let Some(i) = next() {
                    let j = &sweep.jobs[i];
                    let resume = matches!(states[i], JobState::Interrupted { .. });
                    let started = Instant::now();
                    let _ = tx.send(Event::Started(i));
                    let r = run_child(exe, j, resume, &log_of(j), |step, total, msg| {
                        let _ = tx.send(Event::Progress(i, step, total, msg));
                    });
                    let _ = tx.send(Event::Done(i, r, started.elapsed().as_secs_f64()));
                }
            });
        }
        drop(tx);
        for ev in rx {
            match ev {
                Event::Started(i) => {
                    let j = &sweep.jobs[i];
                    let how = match states[i] {
                        JobState::Interrupted { step, total } => format!("resuming at step {step}/{total}"),
                        _ => "starting".into(),
                    };
                    display.note(j, &format!("{how} (log {})", log_of(j).display()));
                }
                Event::Progress(i, step, total, msg) => display.progress(&sweep.jobs[i], step, total, &msg),
                Event::Done(i, r, secs) => {
                    let j = &sweep.jobs[i];
                    let o = &mut outcomes[i];
                    o.secs = Some(secs);
                    o.log = Some(log_of(j));
                    // Success is a finished run on disk, whatever the exit status said.
                    match (r, j.state()) {
                        (Ok(()), Ok(JobState::Finished { step })) => {
                            o.steps = Some((step, j.total_steps()));
                            display.note(j, &format!("finished in {secs:.0} s"));
                        }
                        (r, st) => {
                            o.status = "FAILED";
                            o.steps = match st {
                                Ok(JobState::Interrupted { step, total }) => Some((step, total)),
                                _ => None,
                            };
                            o.detail = Some(match r {
                                Err(e) => e,
                                Ok(()) => "exited 0 but its run has not finished".into(),
                            });
                            display.note(j, &format!("FAILED after {secs:.0} s"));
                        }
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(outcomes)
}

/// Runs one job, appending its output to `log` and passing each progress line to `progress`.
fn run_child(
    exe: &Path,
    j: &Job,
    resume: bool,
    log: &Path,
    mut progress: impl FnMut(usize, usize, String),
) -> Result<(), String> {
    let cmd = train_command(exe, j, resume);
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .map_err(|e| format!("opening {}: {e}", log.display()))?;
    let _ = writeln!(file, "== sf-train sweep, job {}: {}", j.index, cmd.join(" "));
    let stdout = file.try_clone().map_err(|e| e.to_string())?;
    let mut child = Command::new(&cmd[0])
        .args(&cmd[1..])
        .stdin(Stdio::null())
        .stdout(stdout)
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| format!("starting {}: {e}", cmd[0]))?;
    if let Some(err) = child.stderr.take() {
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            let _ = writeln!(file, "{line}");
            if let Some((step, total, msg)) = parse_progress(&line) {
                progress(step, total, msg);
            }
        }
    }
    let status = child.wait().map_err(|e| e.to_string())?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("reacher train {status}"))
    }
}

/// Runs a Slurm command, returning its stdout, or its stderr as the error.
fn slurm_cmd(program: &str, args: &[&str]) -> Result<String, String> {
    let out = Command::new(program).args(args).stdin(Stdio::null()).output().map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            format!("{program} is not on PATH: --backend slurm runs where the Slurm client commands are")
        } else {
            format!("running {program}: {e}")
        }
    })?;
    if out.status.success() {
        Ok(String::from_utf8_lossy(&out.stdout).into_owned())
    } else {
        Err(format!("{program} {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim()))
    }
}

/// Writes and submits the array script, follows it to the end, and reads each task's outcome.
fn run_slurm(
    sweep: &Sweep,
    s: &SlurmSpec,
    states: &[JobState],
    pending: &[&Job],
    script: &str,
    poll: u64,
) -> anyhow::Result<Vec<Outcome>> {
    let mut outcomes: Vec<Outcome> = sweep
        .jobs
        .iter()
        .zip(states)
        .map(|(j, st)| Outcome {
            status: match st {
                JobState::Finished { .. } => "skipped",
                JobState::Interrupted { .. } => "resumed",
                JobState::New => "trained",
            },
            steps: match st {
                JobState::Finished { step } => Some((*step, j.total_steps())),
                _ => None,
            },
            secs: None,
            log: None,
            detail: None,
        })
        .collect();
    if pending.is_empty() {
        println!("every job has finished: nothing to submit");
        return Ok(outcomes);
    }
    let path = sweep.out.join("sweep.sbatch");
    let name = slurm::job_name(sweep);
    // The same script still queued or running would train the same runs twice.
    let p = path.display().to_string();
    if let Ok(q) = slurm_cmd("squeue", &["-h", "--me", "-n", &name, "-o", "%A|%o"]) {
        if let Some(line) = q.lines().find(|l| l.split('|').nth(1) == Some(p.as_str())) {
            anyhow::bail!(
                "sweep {} is still queued or running as Slurm job {}; wait for it, or `scancel` it first",
                sweep.name,
                line.split('|').next().unwrap_or("?")
            );
        }
    }
    let pattern = s.output_pattern(&sweep.out);
    if let Some(dir) = pattern.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    sf_train::sweep::spec::write_atomic(&path, script.as_bytes())?;
    let out = slurm_cmd("sbatch", &["--parsable", &p]).map_err(anyhow::Error::msg)?;
    let id = slurm::parse_sbatch(&out).with_context(|| format!("sbatch printed no job id: {out:?}"))?;
    println!(
        "submitted {} as Slurm job {id}: array {}",
        path.display(),
        slurm::array_ranges(&pending.iter().map(|j| j.index).collect::<Vec<_>>())
    );

    // Follow: a line whenever a task's state or progress changes.
    let width = sweep.jobs.iter().map(|j| j.label().len()).max().unwrap_or(0);
    let mut display = Display::new(width);
    let mut shown: BTreeMap<usize, String> = BTreeMap::new();
    let mut shown_step: BTreeMap<usize, usize> = BTreeMap::new();
    // When the follower first and last saw each task running: its time, to within a poll.
    let mut first_seen: BTreeMap<usize, Instant> = BTreeMap::new();
    let mut last_seen: BTreeMap<usize, Instant> = BTreeMap::new();
    let mut failures = 0;
    loop {
        let q = match slurm_cmd("squeue", &["-h", "-r", "-j", &id.to_string(), "-o", "%K|%T|%r"]) {
            Ok(q) => {
                failures = 0;
                slurm::parse_squeue(&q)
            }
            // Once the array has left the controller's memory, squeue calls the id invalid.
            Err(e) if e.contains("Invalid job id") => Vec::new(),
            Err(e) => {
                failures += 1;
                anyhow::ensure!(failures < 5, "following job {id}: {e}");
                std::thread::sleep(Duration::from_secs(poll));
                continue;
            }
        };
        for t in &q {
            let Some(j) = sweep.jobs.get(t.index) else { continue };
            let state = match &t.reason {
                Some(r) if t.state == "PENDING" => format!("PENDING ({r})"),
                _ => t.state.clone(),
            };
            if t.state == "RUNNING" {
                first_seen.entry(t.index).or_insert_with(Instant::now);
                last_seen.insert(t.index, Instant::now());
            }
            if shown.get(&t.index) != Some(&state) {
                display.note(j, &state);
                shown.insert(t.index, state);
            }
            if t.state == "RUNNING" {
                let log = slurm::log_path(&pattern, &name, id, t.index, None);
                if let Some((step, total, msg)) = log.as_deref().and_then(last_progress) {
                    if shown_step.get(&t.index) != Some(&step) {
                        display.progress(j, step, total, &msg);
                        shown_step.insert(t.index, step);
                    }
                }
            }
        }
        if q.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_secs(poll));
    }

    // Each task's end: sacct where accounting is kept, else scontrol (while the controller
    // still remembers the job, MinJobAge), else only the run directory.
    let id_s = id.to_string();
    let mut ends: Vec<TaskState> =
        slurm_cmd("sacct", &["-j", &id_s, "-n", "-P", "-X", "-o", "JobID,State,ExitCode"])
            .map(|o| slurm::parse_sacct(&o, id))
            .unwrap_or_default();
    let control = slurm_cmd("scontrol", &["show", "job", "-o", &id_s])
        .map(|o| slurm::parse_scontrol(&o))
        .unwrap_or_default();
    if ends.is_empty() {
        ends = control.clone();
    }
    for j in pending {
        let end = ends.iter().find(|t| t.index == j.index);
        let log = control
            .iter()
            .find(|t| t.index == j.index)
            .and_then(|t| t.stdout.clone())
            .or_else(|| slurm::log_path(&pattern, &name, id, j.index, None));
        let o = &mut outcomes[j.index];
        o.log = log;
        o.secs = first_seen
            .get(&j.index)
            .zip(last_seen.get(&j.index))
            .map(|(a, b)| b.duration_since(*a).as_secs_f64() + poll as f64 / 2.0);
        match j.state() {
            Ok(JobState::Finished { step }) => {
                o.steps = Some((step, j.total_steps()));
                display.note(j, "finished");
            }
            st => {
                o.status = "FAILED";
                if let Ok(JobState::Interrupted { step, total }) = st {
                    o.steps = Some((step, total));
                }
                o.detail = Some(match end {
                    Some(t) => format!(
                        "array task {} {}{}",
                        j.index,
                        t.state,
                        t.exit_code.as_deref().map(|c| format!(", exit code {c}")).unwrap_or_default()
                    ),
                    None => format!(
                        "array task {}: its run has not finished (Slurm no longer reports it)",
                        j.index
                    ),
                });
                display.note(j, "FAILED");
            }
        }
    }
    Ok(outcomes)
}

/// Prints the summary table and each failure's log tail; returns the failed jobs' labels.
fn summary(sweep: &Sweep, outcomes: &[Outcome], secs: f64) -> Vec<String> {
    let n = |s: &str| outcomes.iter().filter(|o| o.status == s).count();
    println!(
        "\nsummary: sweep {}, {} jobs in {secs:.0} s: {} trained, {} resumed, {} skipped (finished before), {} failed",
        sweep.name,
        sweep.jobs.len(),
        n("trained"),
        n("resumed"),
        n("skipped"),
        n("FAILED")
    );
    let width = sweep.jobs.iter().map(|j| j.variant_name.len()).max().unwrap_or(7).max(7);
    println!(
        "  {:>3}  {:<width$}  {:>4}  {:<7}  {:>13}  {:>6}  log",
        "job", "variant", "seed", "status", "steps", "time"
    );
    for (j, o) in sweep.jobs.iter().zip(outcomes) {
        let steps = o.steps.map(|(s, t)| format!("{s}/{t}")).unwrap_or_else(|| "–".into());
        let time = o.secs.map(|s| format!("{s:.0} s")).unwrap_or_else(|| "–".into());
        let log = o.log.as_ref().map(|p| p.display().to_string()).unwrap_or_default();
        println!(
            "  {:>3}  {:<width$}  {:>4}  {:<7}  {:>13}  {:>6}  {log}",
            j.index, j.variant_name, j.seed, o.status, steps, time
        );
    }
    let mut failed = Vec::new();
    for (j, o) in sweep.jobs.iter().zip(outcomes).filter(|(_, o)| o.status == "FAILED") {
        println!("\njob {} ({}) failed: {}", j.index, j.label(), o.detail.as_deref().unwrap_or("?"));
        if let Some(log) = &o.log {
            println!("  last lines of {}:", log.display());
            for l in tail(log, 15) {
                println!("  | {l}");
            }
        }
        failed.push(format!("job {} ({})", j.index, j.label()));
    }
    failed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_lines_of_reacher_train_parse() {
        assert_eq!(
            parse_progress("step 300/6000 (5 %, 3 s): task 0 loss – ε 0.10 eval –"),
            Some((300, 6000, "task 0 loss – ε 0.10 eval –".into()))
        );
        assert_eq!(parse_progress("trained 6000 steps"), None);
        assert_eq!(parse_progress("error: x"), None);
    }
}

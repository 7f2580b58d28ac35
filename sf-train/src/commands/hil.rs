//! `sf-train hil`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use sf_train::hil::{build_firmware, run, Board, HilOptions, HilReport};
use sf_train::quant::golden::Golden;

pub struct HilArgs {
    pub board: Board,
    pub blob: PathBuf,
    pub elf: Option<PathBuf>,
    pub golden: Option<PathBuf>,
    pub episodes: usize,
    pub steps: usize,
    pub seed: u64,
    pub ws: Vec<String>,
    pub timeout_ms: u64,
    pub json: bool,
}

pub fn hil(a: &HilArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(a.episodes > 0, "--episodes must be at least 1");
    // Arguments first: a bad --w fails before anything is built or started.
    let tasks = if a.ws.is_empty() {
        sf_train::quant::test_tasks()
    } else {
        a.ws.iter().map(|s| super::deep::parse_w(s)).collect::<anyhow::Result<_>>()?
    };
    let blob = std::fs::read(&a.blob).with_context(|| format!("reading the blob {}", a.blob.display()))?;
    let elf = match &a.elf {
        Some(e) => e.clone(),
        None => {
            if !a.json {
                eprintln!("building firmware-example for {} with {} ...", a.board.name(), a.blob.display());
            }
            build_firmware(a.board, &a.blob, &[], None)?
        }
    };
    let golden: Option<Golden> = match &a.golden {
        Some(p) => Some(
            serde_json::from_str(
                &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            )
            .with_context(|| format!("parsing {}", p.display()))?,
        ),
        None => None,
    };
    let cfg = sf_train::reacher::config::ReacherConfig::default();
    let steps = a.steps.min(cfg.episode_steps);
    let report = run(&HilOptions {
        board: a.board,
        elf,
        blob,
        reacher: cfg,
        tasks,
        episodes: a.episodes,
        seed: a.seed,
        max_steps: steps,
        golden,
        faults: Vec::new(),
        timeout: Duration::from_millis(a.timeout_ms),
    })?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_report(&report);
    }
    Ok(if report.bit_exact && report.timeouts == 0 && report.errors == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

pub fn print_report(r: &HilReport) {
    println!("HIL on {} ({} decisions, {:.1} s):", r.board.name(), r.decisions, r.wall_seconds);
    println!("  {:>10} {:>12} {:>12}", "target", "device", "host int8");
    for t in &r.tasks {
        let k = t.w.iter().position(|&x| x != 0.0).unwrap_or(0);
        println!("  {:>10} {:>12.4} {:>12.4}", k, t.r#return, t.host_return);
    }
    println!(
        "  bit-exact with host sf-infer: {} ({} mismatching decisions; golden {} checked, {} mismatches)",
        if r.bit_exact { "yes" } else { "NO" },
        r.mismatches,
        r.golden_checked,
        r.golden_mismatches
    );
    println!(
        "  ticks/decision folded min {} median {} max {}; unfolded median {}; SetTask (fold) median {}",
        r.ticks.min, r.ticks.median, r.ticks.max, r.ticks_unfolded.median, r.fold_ticks.median
    );
    println!(
        "  flash {} B, RAM {} B (static {} + stack peak {}), timeouts {}, errors {}",
        r.flash_bytes, r.ram_bytes, r.static_ram_bytes, r.stack_peak_bytes, r.timeouts, r.errors
    );
}

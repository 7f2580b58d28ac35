//! `sf-train hil`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use sf_train::hil::{features_for_blob, firmware_for_blob, run, Board, HilOptions, HilReport, Spread};
use sf_train::quant::golden::Golden;

/// `sf-train hil`.
#[derive(clap::Args)]
pub struct HilCli {
    /// The emulated board.
    #[arg(long, value_enum, default_value = "mps2-an386")]
    pub board: Board,
    /// The blob to run (and to check against on the host): its slot image is put in the model
    /// partition before boot, as a flasher would (QEMU's loader). A relative path not in the
    /// current directory is looked up in the workspace.
    #[arg(long, default_value = "models/reacher.sfb")]
    pub blob: PathBuf,
    /// The slot to put it in.
    #[arg(long, value_enum, default_value = "a")]
    pub slot: sf_train::hil::image::Slot,
    /// A firmware ELF without a model (the default build of firmware-example, with its feature
    /// `universal` for a universal blob); by default it is built now.
    #[arg(long)]
    pub elf: Option<PathBuf>,
    /// Golden vectors to replay on the device (folded and unfolded).
    #[arg(long)]
    pub golden: Option<PathBuf>,
    /// Episodes per task.
    #[arg(long, default_value_t = 1, value_parser = super::positive)]
    pub episodes: usize,
    /// Steps per episode, 1..=100 (one episode).
    #[arg(long, default_value_t = 100)]
    pub steps: usize,
    /// Seed of the episode starts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A task w (12 comma-separated values); repeat for several. Default: the 8 test tasks.
    #[arg(long = "w")]
    pub ws: Vec<String>,
    /// Timeout per answer (ms).
    #[arg(long, default_value_t = 5000, value_parser = clap::value_parser!(u64).range(1..))]
    pub timeout_ms: u64,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

pub fn hil(a: &HilCli) -> anyhow::Result<ExitCode> {
    // Arguments first: a bad --w or --steps fails before anything is built or started.
    let cfg = sf_train::reacher::config::ReacherConfig::default();
    let n = cfg.episode_steps;
    anyhow::ensure!(
        (1..=n).contains(&a.steps),
        "--steps {}: an episode has {n} control steps; give 1..={n}",
        a.steps
    );
    let tasks = if a.ws.is_empty() {
        sf_train::quant::test_tasks()
    } else {
        a.ws.iter().map(|s| super::deep::parse_w(s)).collect::<anyhow::Result<_>>()?
    };
    // The blob, the ELF and the golden vectors are read and checked before the firmware is
    // built or QEMU started, each error naming its flag and path.
    let blob_path = super::resolve_input(&a.blob, "--blob")?;
    let blob = std::fs::read(&blob_path).with_context(|| format!("--blob {}", blob_path.display()))?;
    check_blob(&blob, a.board, a.slot).with_context(|| format!("--blob {}", blob_path.display()))?;
    if let Some(elf) = &a.elf {
        sf_train::hil::elf::check_for_board(elf, "--elf", a.board)?;
    }
    let golden: Option<Golden> = match &a.golden {
        Some(p) => Some(
            serde_json::from_str(
                &std::fs::read_to_string(p).with_context(|| format!("--golden {}", p.display()))?,
            )
            .with_context(|| format!("--golden {}: parsing", p.display()))?,
        ),
        None => None,
    };
    sf_train::setup::require(a.board, a.elf.is_none())?;
    let elf = match &a.elf {
        Some(e) => e.clone(),
        None => {
            if !a.json {
                let features = features_for_blob(&blob);
                let with = if features.is_empty() {
                    String::new()
                } else {
                    format!(", features {}", features.join(","))
                };
                eprintln!("building firmware-example for {} (no model inside{with}) ...", a.board.name());
            }
            firmware_for_blob(a.board, &blob)?
        }
    };
    let steps = a.steps;
    let report = run(&HilOptions {
        board: a.board,
        elf,
        blob,
        slot: Some((a.slot, 1)),
        reacher: cfg,
        tasks,
        episodes: a.episodes,
        seed: a.seed,
        max_steps: steps,
        golden,
        faults: Vec::new(),
        timeout: Duration::from_millis(a.timeout_ms),
        update: None,
    })?;
    if a.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_report(&report);
    }
    Ok(super::exit_for(report.bit_exact && report.timeouts == 0 && report.errors == 0))
}

/// What `hil` needs of the blob, checked before anything is built: a reacher MLP that the
/// board's firmware takes in `slot` (the checks of `sf-train image`).
fn check_blob(blob: &[u8], board: Board, slot: sf_train::hil::image::Slot) -> anyhow::Result<()> {
    use sf_train::reacher::config::{ACTIONS, FEATURES};
    sf_train::hil::image::slot_segment(board, blob, slot, 1)?;
    let model = sf_infer::Model::from_bytes(blob).map_err(|e| anyhow::anyhow!("not a valid blob ({e})"))?;
    anyhow::ensure!(model.obs_frac_bits().is_some(), "a tabular blob; hil runs the reacher's MLP blobs");
    anyhow::ensure!(
        sf_train::hil::is_reacher_model(&model),
        "not a reacher model ({} features and {} actions, the reacher has {FEATURES} and {ACTIONS}, or the continuous box)",
        model.features(),
        model.actions()
    );
    Ok(())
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
    // Unfolded decisions are timed only by the golden replay.
    let unfolded = (r.golden_checked > 0).then_some(&r.ticks_unfolded);
    println!("{}", ticks_line(&r.ticks, unfolded, &r.fold_ticks));
    println!(
        "  flash {} B, RAM {} B (static {} + stack peak {}), timeouts {}, errors {}",
        r.flash_bytes, r.ram_bytes, r.static_ram_bytes, r.stack_peak_bytes, r.timeouts, r.errors
    );
}

/// The line of decision costs; `unfolded` is `None` when none was timed (no `--golden`).
fn ticks_line(folded: &Spread, unfolded: Option<&Spread>, fold: &Spread) -> String {
    let unfolded = match unfolded {
        Some(u) => format!("unfolded median {}", u.median),
        None => "unfolded not measured (needs --golden)".to_string(),
    };
    format!(
        "  ticks/decision folded min {} median {} max {}; {unfolded}; SetTask (fold) median {}",
        folded.min, folded.median, folded.max, fold.median
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unmeasured_unfolded_ticks_are_said_so_not_printed_as_zero() {
        let s = Spread { min: 10, median: 20, max: 30 };
        let line = ticks_line(&s, None, &s);
        assert!(line.contains("unfolded not measured (needs --golden)"), "{line}");
        assert!(!line.contains("unfolded median 0"), "{line}");
        assert!(ticks_line(&s, Some(&s), &s).contains("unfolded median 20"));
    }
}

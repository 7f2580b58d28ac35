//! The `sf-train hil` report and its parts.

use serde::Serialize;

use super::board::Board;
use super::faults::Fault;
use super::instructions;

/// Minimum, median and maximum.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Spread {
    /// Minimum.
    pub min: u32,
    /// Median.
    pub median: u32,
    /// Maximum.
    pub max: u32,
}

impl Spread {
    pub(super) fn of(v: &[u32]) -> Spread {
        let mut s = v.to_vec();
        s.sort_unstable();
        match (s.first(), s.last()) {
            (Some(&min), Some(&max)) => Spread { min, median: s[s.len() / 2], max },
            _ => Spread::default(),
        }
    }
}

/// One task's result.
#[derive(Debug, Clone, Serialize)]
pub struct TaskResult {
    /// The task.
    pub w: Vec<f64>,
    /// Mean return with the device's actions.
    pub r#return: f64,
    /// Mean return of host `sf-infer` (int8, folded) on the same episodes.
    pub host_return: f64,
}

/// The `sf-train hil` report.
#[derive(Debug, Clone, Serialize)]
pub struct HilReport {
    /// The board.
    pub board: Board,
    /// Per task.
    pub tasks: Vec<TaskResult>,
    /// Every device decision equalled the host's (action, policy, q), the golden vectors
    /// matched, and every return equalled the host return.
    pub bit_exact: bool,
    /// Decisions made in the episodes.
    pub decisions: usize,
    /// Decisions whose (action, policy, q) differed from the host.
    pub mismatches: usize,
    /// SysTick ticks per folded decision.
    pub ticks: Spread,
    /// SysTick ticks per unfolded decision (golden replay).
    pub ticks_unfolded: Spread,
    /// SysTick ticks per `SetTask` (the fold).
    pub fold_ticks: Spread,
    /// The three medians above in instructions (ticks × the board's instructions per tick).
    pub instructions: instructions::Instructions,
    /// MACs per folded and unfolded decision, beside `instructions`.
    pub macs: instructions::Macs,
    /// Golden decisions checked (folded + unfolded) and how many differed.
    pub golden_checked: usize,
    /// Golden mismatches.
    pub golden_mismatches: usize,
    /// Flash: text + rodata + data + vector table.
    pub flash_bytes: u64,
    /// RAM: static (data + bss) plus the stack peak.
    pub ram_bytes: u64,
    /// Static RAM alone.
    pub static_ram_bytes: u64,
    /// Deepest stack use, from stack painting.
    pub stack_peak_bytes: u32,
    /// Answers that did not arrive in time.
    pub timeouts: usize,
    /// Error frames received (expected only in answer to injected faults).
    pub errors: usize,
    /// Error codes received, by name, in order.
    pub error_codes: Vec<String>,
    /// Faults injected.
    pub faults_injected: Vec<Fault>,
    /// Wall time of the run (s).
    pub wall_seconds: f64,
    /// The first device-driven episode of each task, for pictures.
    #[serde(skip)]
    pub trajectories: Vec<crate::reacher::rollout::Rollout>,
    /// The update between tasks, if one was asked for.
    pub update: Option<super::update::UpdateReport>,
}

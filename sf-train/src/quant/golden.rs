//! Golden vectors: fixed tasks and observations with the decisions `sf-infer` computes for them
//! on the host. Stored next to the blob (`models/reacher.golden.json`); a test recomputes them
//! on the host, and the HIL harness replays them against the firmware on each Cortex-M target,
//! so any target whose integers differ fails.

use serde::{Deserialize, Serialize};
use sf_infer::{Input, Model};

use super::choice::Choice;
use super::report::{HostFolded, HostScratch};

/// One decision, unfolded and folded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GoldenDecision {
    /// Index into [`Golden::tasks`].
    pub task: usize,
    /// Index into [`Golden::observations`].
    pub obs: usize,
    /// From the unfolded task: `Model::gpi` (action, policy, q), or `decide_continuous`.
    pub unfolded: Choice,
    /// From the folded task: `Model::gpi_folded`, or `decide_continuous_folded`.
    pub folded: Choice,
}

/// A golden-vector file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Golden {
    /// CRC-32 stored at the end of the blob these belong to.
    pub blob_crc: u32,
    /// Raw int16 task weights (the blob's `w_frac_bits`).
    pub tasks: Vec<Vec<i16>>,
    /// Raw int16 observations (the blob's `obs_frac_bits`).
    pub observations: Vec<Vec<i16>>,
    /// Every task × observation.
    pub decisions: Vec<GoldenDecision>,
}

/// The stored CRC of a blob (its last four bytes).
pub fn blob_crc(blob: &[u8]) -> u32 {
    let n = blob.len();
    if n < 4 {
        return 0;
    }
    u32::from_le_bytes([blob[n - 4], blob[n - 3], blob[n - 2], blob[n - 1]])
}

/// Computes the decisions for every task × observation.
pub fn generate(blob: &[u8], tasks: Vec<Vec<i16>>, observations: Vec<Vec<i16>>) -> anyhow::Result<Golden> {
    let model = Model::from_bytes(blob).map_err(|e| anyhow::anyhow!("blob: {e}"))?;
    let mut scratch = HostScratch::new();
    let mut folded = Box::new(HostFolded::new());
    let mut decisions = Vec::with_capacity(tasks.len() * observations.len());
    for (ti, w) in tasks.iter().enumerate() {
        let task = model.task(w).map_err(|e| anyhow::anyhow!("task {ti}: {e}"))?;
        model.fold_task(&task, &mut *folded).map_err(|e| anyhow::anyhow!("task {ti}: {e}"))?;
        for (oi, obs) in observations.iter().enumerate() {
            let input = Input::Observation(obs);
            let unfolded = Choice::host(&model, input, &task, &mut scratch)
                .map_err(|e| anyhow::anyhow!("obs {oi}: {e}"))?;
            let folded = Choice::host_folded(&model, input, &*folded, &mut scratch)
                .map_err(|e| anyhow::anyhow!("obs {oi}: {e}"))?;
            decisions.push(GoldenDecision { task: ti, obs: oi, unfolded, folded });
        }
    }
    Ok(Golden { blob_crc: blob_crc(blob), tasks, observations, decisions })
}

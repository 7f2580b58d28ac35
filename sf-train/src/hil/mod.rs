//! Hardware-in-the-loop: the rapier2d reacher on the host drives the firmware in QEMU over its
//! UART, in lockstep (observe → send → wait for the action → apply → step), and every decision
//! is checked against `sf-infer` run on the host for the same blob and input.
//!
//! - [`board`]: the emulated boards and their QEMU command lines;
//! - [`build`]: building `firmware-example` for one;
//! - [`link`]: the UART of a running QEMU; `session`: requests and their answers over it;
//! - [`faults`]: what the host injects into the link;
//! - [`image`]: the model partition's flash images (HEX, bin, UF2);
//! - [`update`]: replacing the model over the link (`sf-train update`, and between tasks here);
//! - [`report`]: what a run measured; [`elf`], [`instructions`]: sizes and costs behind it;
//! - [`run`] (here): the lockstep loop itself.

pub mod board;
pub mod build;
pub mod elf;
pub mod faults;
pub mod image;
pub mod instructions;
pub mod link;
pub mod report;
pub mod session;
pub mod update;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use sf_infer::wire::{DeviceMsg, HostMsg};
use sf_infer::{Input, Model};

pub use board::{repo_root, Board};
pub use build::{build_firmware, features_for_blob, firmware_for_blob};
pub use faults::Fault;
pub use report::{HilReport, Spread, TaskResult};

use crate::deep::eval::eval_seed;
use crate::env::Env;
use crate::quant::choice::Choice;
use crate::quant::golden::Golden;
use crate::quant::report::{HostFolded, HostScratch};
use crate::quant::{obs_fixed, w_fixed};
use crate::reacher::config::{ReacherConfig, ACTIONS, FEATURES};
use crate::reacher::env::Reacher;
use crate::reacher::rollout::{Constants, Rollout, StepRecord};
use link::{Incoming, Link};
use session::Session;

/// What to run.
#[derive(Debug, Clone)]
pub struct HilOptions {
    /// The board.
    pub board: Board,
    /// The firmware ELF: the model-less partition build, or one with `blob` embedded.
    pub elf: PathBuf,
    /// The blob the device runs (and the host checks against).
    pub blob: Vec<u8>,
    /// Put `blob` in this slot with this sequence number before boot, as a flasher would
    /// (its slot image through QEMU's loader); `None` for an ELF with the blob embedded.
    pub slot: Option<(image::Slot, u32)>,
    /// The reacher.
    pub reacher: ReacherConfig,
    /// Tasks (real w).
    pub tasks: Vec<Vec<f64>>,
    /// Episodes per task.
    pub episodes: usize,
    /// Seed of the episode starts (as `reacher eval`).
    pub seed: u64,
    /// Steps per episode (at most the env's limit).
    pub max_steps: usize,
    /// Golden vectors to replay on the device, folded and unfolded.
    pub golden: Option<Golden>,
    /// Faults to inject in the first episode of the first task, one every 5 steps from step 5.
    pub faults: Vec<Fault>,
    /// How long to wait for each answer.
    pub timeout: Duration,
    /// After the episodes of task `.0`, update the device to blob `.1` over the link (with the
    /// interruption `.2`); the tasks after it are checked against the model the device then
    /// serves: the new one if it committed, the old one if not.
    pub update: Option<(usize, Vec<u8>, update::Interrupt)>,
}
/// Runs the HIL loop.
pub fn run(o: &HilOptions) -> anyhow::Result<HilReport> {
    let started = Instant::now();
    let mut model = Model::from_bytes(&o.blob).map_err(|e| anyhow::anyhow!("blob: {e}"))?;
    let mut frac = model.obs_frac_bits().context("HIL needs an MLP blob")?;
    let mut serving: &[u8] = &o.blob;
    anyhow::ensure!(is_reacher_model(&model), "blob is not a reacher model");
    let sizes = elf::sizes(&o.elf)?;
    let slot_file = match o.slot {
        Some((slot, seq)) => Some(SlotFile::write(o.board, &o.blob, slot, seq)?),
        None => None,
    };
    let loads: Vec<_> = slot_file.iter().map(|f| (f.path.clone(), f.addr)).collect();
    let link = Link::spawn(&o.board.qemu_args_loading(&o.elf, &loads))?;
    let mut s = Session { link, timeout: o.timeout, timeouts: 0, errors: Vec::new() };
    let ready = s.expect("Ready");
    drop(slot_file);
    match ready? {
        DeviceMsg::Ready { blob_crc, protocol, .. } => {
            anyhow::ensure!(protocol == sf_infer::wire::PROTOCOL_VERSION, Incoming::protocol_error(protocol));
            let crc = crate::quant::golden::blob_crc(&o.blob);
            anyhow::ensure!(blob_crc == crc, "device runs blob {blob_crc:08x}, host has {crc:08x}");
        }
        other => anyhow::bail!("expected Ready at boot, got {other:?}"),
    }
    let mut scratch = HostScratch::new();
    let mut folded = Box::new(HostFolded::new());
    let (mut ticks, mut fold_ticks, mut unfolded_ticks) = (Vec::new(), Vec::new(), Vec::new());
    let (mut decisions, mut mismatches, mut seq) = (0usize, 0usize, 0u32);
    let mut faults = o.faults.iter().copied();
    let mut injected = Vec::new();
    let mut tasks = Vec::new();
    let mut returns_equal = true;
    let mut trajectories = Vec::new();
    let mut update_report = None;
    let mut env = Reacher::new(o.reacher.clone()).map_err(anyhow::Error::msg)?;
    let mut phi = [0.0; FEATURES];
    for (ti, w) in o.tasks.iter().enumerate() {
        let wq = w_fixed(w, model.w_frac_bits())?;
        let task = model.task(&wq).map_err(anyhow::Error::msg)?;
        model.fold_task(&task, &mut *folded).map_err(anyhow::Error::msg)?;
        fold_ticks.push(s.set_task(&wq)?);
        let (mut dev_sum, mut host_sum) = (0.0, 0.0);
        for ep in 0..o.episodes {
            let start = eval_seed(o.seed, ep);
            // Device-driven episode, with each decision checked against the host.
            let mut obs = env.reset(start);
            let (initial_state, initial_tip) = (env.state(), env.tip());
            let mut steps = Vec::new();
            let mut ret = 0.0;
            for t in 0..o.max_steps {
                let x = obs_fixed(&obs, frac)?;
                seq += 1;
                if ti == 0 && ep == 0 && t >= 5 && t % 5 == 0 {
                    if let Some(f) = faults.next() {
                        s.inject(f, seq, &x, model_inputs(&model))?;
                        injected.push(f);
                    }
                }
                let host = Choice::host_folded(&model, Input::Observation(&x), &*folded, &mut scratch)
                    .map_err(anyhow::Error::msg)?;
                let (choice, tk) = s.observe(seq, &x)?;
                decisions += 1;
                ticks.push(tk);
                mismatches += usize::from(choice != host);
                let (next, done, torque) = apply(&mut env, choice, &mut phi)?;
                ret += phi.iter().zip(w).map(|(p, w)| p * w).sum::<f64>();
                if ep == 0 {
                    let (state, tip) = (env.state(), env.tip());
                    let action = match choice {
                        Choice::Discrete(a, ..) => Some(usize::from(a)),
                        Choice::Continuous(..) => None,
                    };
                    steps.push(StepRecord { t: t + 1, state, action, torque, tip, phi });
                }
                if done {
                    break;
                }
                obs = next;
            }
            if ep == 0 {
                let constants = Constants::of(&o.reacher);
                trajectories.push(Rollout { constants, initial_state, initial_tip, steps });
            }
            // The same episode driven by host sf-infer alone.
            let mut obs = env.reset(start);
            let mut host_ret = 0.0;
            for _ in 0..o.max_steps {
                let x = obs_fixed(&obs, frac)?;
                let d = Choice::host_folded(&model, Input::Observation(&x), &*folded, &mut scratch)
                    .map_err(anyhow::Error::msg)?;
                let (next, done, _) = apply(&mut env, d, &mut phi)?;
                host_ret += phi.iter().zip(w).map(|(p, w)| p * w).sum::<f64>();
                if done {
                    break;
                }
                obs = next;
            }
            returns_equal &= ret.to_bits() == host_ret.to_bits();
            dev_sum += ret;
            host_sum += host_ret;
        }
        let n = o.episodes.max(1) as f64;
        tasks.push(TaskResult { w: w.clone(), r#return: dev_sum / n, host_return: host_sum / n });
        if let Some((after, blob, interrupt)) = &o.update {
            if *after == ti {
                let r = update::send_update(&mut s.link, blob, 0, o.timeout, *interrupt)?;
                if r.slot_seq.is_some() {
                    model = Model::from_bytes(blob).map_err(|e| anyhow::anyhow!("update blob: {e}"))?;
                    frac = model.obs_frac_bits().context("HIL needs an MLP blob")?;
                    serving = blob;
                    anyhow::ensure!(
                        r.blob_crc == Some(crate::quant::golden::blob_crc(blob)),
                        "the device committed another blob"
                    );
                }
                update_report = Some(r);
            }
        }
    }

    // Golden vectors on the device: folded, then unfolded (which also times the unfolded path).
    let (mut golden_checked, mut golden_mismatches) = (0, 0);
    if let Some(g) = &o.golden {
        anyhow::ensure!(
            g.blob_crc == crate::quant::golden::blob_crc(serving),
            "golden vectors are for another blob"
        );
        for folded_mode in [true, false] {
            s.set_mode(folded_mode)?;
            for (ti, w) in g.tasks.iter().enumerate() {
                s.set_task(w)?;
                for d in g.decisions.iter().filter(|d| d.task == ti) {
                    seq += 1;
                    let (choice, tk) = s.observe(seq, &g.observations[d.obs])?;
                    let want = if folded_mode { d.folded } else { d.unfolded };
                    golden_checked += 1;
                    golden_mismatches += usize::from(choice != want);
                    if !folded_mode {
                        unfolded_ticks.push(tk);
                    }
                }
            }
        }
        s.set_mode(true)?;
    }

    s.link.send(&HostMsg::GetStats)?;
    let stack_peak_bytes = match s.expect("Stats")? {
        DeviceMsg::Stats { stack_peak_bytes, .. } => stack_peak_bytes,
        other => anyhow::bail!("expected Stats, got {other:?}"),
    };
    let (ticks, ticks_unfolded, fold_ticks) =
        (Spread::of(&ticks), Spread::of(&unfolded_ticks), Spread::of(&fold_ticks));
    Ok(HilReport {
        board: o.board,
        bit_exact: mismatches == 0 && golden_mismatches == 0 && returns_equal,
        tasks,
        decisions,
        mismatches,
        ticks,
        ticks_unfolded,
        fold_ticks,
        instructions: instructions::Instructions::of(o.board, &ticks, &ticks_unfolded, &fold_ticks),
        macs: instructions::Macs::of(&model),
        golden_checked,
        golden_mismatches,
        flash_bytes: sizes.flash,
        ram_bytes: sizes.static_ram + u64::from(stack_peak_bytes),
        static_ram_bytes: sizes.static_ram,
        stack_peak_bytes,
        timeouts: s.timeouts,
        errors: s.errors.len(),
        error_codes: s.errors.clone(),
        faults_injected: injected,
        wall_seconds: started.elapsed().as_secs_f64(),
        trajectories,
        update: update_report,
    })
}

/// A reacher model: its d features, and either the 9 discrete actions or the continuous box.
pub fn is_reacher_model(model: &Model<'_>) -> bool {
    model.features() == FEATURES
        && (model.kind() == sf_infer::ModelKind::Continuous || model.actions() == ACTIONS)
}

/// Takes the device's (or host's) choice in the reacher: `(observation, done, torque)`. An
/// action outside the model's action space is an error naming it, never a clamp.
fn apply(
    env: &mut Reacher,
    choice: Choice,
    phi: &mut [f64; FEATURES],
) -> anyhow::Result<(crate::reacher::env::Observation, bool, [f64; 2])> {
    match choice {
        Choice::Discrete(action, ..) => {
            let a = usize::from(action);
            anyhow::ensure!(a < ACTIONS, "device chose action {action}, not below {ACTIONS}");
            let torque = env.torque(a);
            let (obs, done) = env.step(a, phi);
            Ok((obs, done, torque))
        }
        Choice::Continuous(..) => {
            let a = choice.box_action().unwrap_or_default();
            let torque = env.torque_continuous(a).map_err(|e| anyhow::anyhow!("device chose {e}"))?;
            let (obs, done) = env.step_continuous(a, phi).map_err(|e| anyhow::anyhow!("device chose {e}"))?;
            Ok((obs, done, torque))
        }
    }
}

fn model_inputs(model: &Model<'_>) -> usize {
    match model {
        Model::Mlp(m) => m.inputs(),
        Model::Universal(m) => m.inputs(),
        Model::Continuous(m) => m.mlp().inputs(),
        Model::Tabular(_) => 0,
    }
}

/// A slot image in a temporary file for QEMU's loader, removed when dropped.
pub struct SlotFile {
    /// The file (raw bytes of header and blob).
    pub path: PathBuf,
    /// The slot's address.
    pub addr: u64,
}

impl SlotFile {
    /// Writes the slot image of `blob` for `board` to a fresh temporary file.
    pub fn write(board: Board, blob: &[u8], slot: image::Slot, seq: u32) -> anyhow::Result<SlotFile> {
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let seg = image::slot_segment(board, blob, slot, seq)?;
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("sf-slot-{}-{n}.bin", std::process::id()));
        std::fs::write(&path, &seg.bytes).with_context(|| format!("writing {}", path.display()))?;
        Ok(SlotFile { path, addr: seg.addr })
    }
}

impl Drop for SlotFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

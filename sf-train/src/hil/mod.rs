//! Hardware-in-the-loop: the rapier2d reacher on the host drives the firmware in QEMU over its
//! UART, in lockstep (observe → send → wait for the action → apply → step), and every decision
//! is checked against `sf-infer` run on the host for the same blob and input.

pub mod elf;
pub mod instructions;
pub mod link;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;
use sf_infer::wire::{DeviceMsg, HostMsg};
use sf_infer::{Input, Model};

use crate::deep::eval::eval_seed;
use crate::env::Env;
use crate::quant::golden::Golden;
use crate::quant::report::{HostFolded, HostScratch};
use crate::quant::{obs_fixed, w_fixed};
use crate::reacher::config::{ReacherConfig, ACTIONS, FEATURES};
use crate::reacher::env::Reacher;
use crate::reacher::rollout::{Constants, Rollout, StepRecord};
use link::{Incoming, Link};

/// An emulated board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Board {
    /// Cortex-M4F, MPS2 AN386.
    #[value(name = "mps2-an386")]
    Mps2An386,
    /// Cortex-M3, TI Stellaris LM3S6965 evaluation board.
    #[value(name = "lm3s6965evb")]
    Lm3s6965evb,
    /// Cortex-M0, BBC micro:bit (nRF51, 16 KiB RAM).
    #[value(name = "microbit")]
    Microbit,
}

impl Board {
    /// Every board.
    pub const ALL: [Board; 3] = [Board::Mps2An386, Board::Lm3s6965evb, Board::Microbit];

    /// QEMU `-machine` and the name used in paths.
    pub fn name(self) -> &'static str {
        match self {
            Board::Mps2An386 => "mps2-an386",
            Board::Lm3s6965evb => "lm3s6965evb",
            Board::Microbit => "microbit",
        }
    }

    /// The Rust target.
    pub fn target(self) -> &'static str {
        match self {
            Board::Mps2An386 => "thumbv7em-none-eabihf",
            Board::Lm3s6965evb => "thumbv7m-none-eabi",
            Board::Microbit => "thumbv6m-none-eabi",
        }
    }

    /// The QEMU command line (after `qemu-system-arm`) that runs `elf` with the UART on stdio.
    pub fn qemu_args(self, elf: &Path) -> Vec<String> {
        [
            "-machine",
            self.name(),
            "-display",
            "none",
            "-monitor",
            "none",
            "-serial",
            "stdio",
            "-icount",
            "shift=0",
            "-semihosting-config",
            "enable=on,target=native",
            "-kernel",
        ]
        .iter()
        .map(|s| s.to_string())
        .chain([elf.display().to_string()])
        .collect()
    }
}

/// The repository root (where `firmware-example/` is), from this crate's location.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Builds `firmware-example` for `board` with `blob` embedded into `target_dir` (default: the
/// firmware's own `target/`); returns the ELF path.
///
/// The firmware's own `.cargo/config.toml` applies because cargo runs inside its directory.
pub fn build_firmware(
    board: Board,
    blob: &Path,
    features: &[&str],
    target_dir: Option<&Path>,
) -> anyhow::Result<PathBuf> {
    let dir = repo_root().join("firmware-example");
    let blob = std::fs::canonicalize(blob).with_context(|| format!("blob {}", blob.display()))?;
    let mut feats = vec![format!("board-{}", board.name())];
    feats.extend(features.iter().map(|f| f.to_string()));
    let target = match target_dir {
        Some(t) => t.to_path_buf(),
        None => dir.join("target"),
    };
    let status = std::process::Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(&dir)
        .env("SF_BLOB", &blob)
        .env("CARGO_TARGET_DIR", &target)
        .args([
            "build",
            "--release",
            "--quiet",
            "--target",
            board.target(),
            "--no-default-features",
            "--features",
        ])
        .arg(feats.join(","))
        .status()
        .context("running cargo build for firmware-example")?;
    anyhow::ensure!(status.success(), "building firmware-example for {} failed", board.name());
    Ok(target.join(board.target()).join("release").join("firmware-example"))
}

/// A fault the host injects before a chosen decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Fault {
    /// A valid `Observe` frame with one CRC byte flipped.
    BadCrc,
    /// The first half of a valid frame, then the delimiter.
    Truncated,
    /// 1 KiB of pseudo-random bytes.
    Garbage,
    /// A frame longer than the device's frame buffer.
    Oversized,
    /// A well-framed message with an unknown tag.
    UnknownTag,
    /// An `Observe` with one value too many.
    WrongInputLength,
    /// 200 ms with nothing on the line.
    Silence,
}

impl Fault {
    /// Every fault, in injection order.
    pub const ALL: [Fault; 7] = [
        Fault::BadCrc,
        Fault::Truncated,
        Fault::Garbage,
        Fault::Oversized,
        Fault::UnknownTag,
        Fault::WrongInputLength,
        Fault::Silence,
    ];
}

/// What to run.
#[derive(Debug, Clone)]
pub struct HilOptions {
    /// The board.
    pub board: Board,
    /// The firmware ELF (built with the same blob).
    pub elf: PathBuf,
    /// The blob embedded in it.
    pub blob: Vec<u8>,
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
}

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
    fn of(v: &[u32]) -> Spread {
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
}

struct Session {
    link: Link,
    timeout: Duration,
    timeouts: usize,
    errors: Vec<String>,
}

impl Session {
    /// The next message that is not an `Error`; errors are counted.
    fn expect(&mut self, what: &str) -> anyhow::Result<DeviceMsg> {
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.link.recv(left)? {
                None => {
                    self.timeouts += 1;
                    anyhow::bail!("timed out after {:?} waiting for {what}", self.timeout);
                }
                Some(Incoming::Msg(DeviceMsg::Error { seq, code })) => {
                    self.errors.push(format!("{}@{seq}", sf_infer::Error::code_name(code)));
                }
                Some(Incoming::Msg(m)) => return Ok(m),
                Some(Incoming::BadFrame(e)) => anyhow::bail!("the device sent an unreadable frame ({e})"),
            }
        }
    }

    /// Ping until Pong, absorbing the device's answers to whatever came before.
    fn resync(&mut self) -> anyhow::Result<()> {
        self.link.send(&HostMsg::Ping)?;
        loop {
            if self.expect("Pong")? == DeviceMsg::Pong {
                return Ok(());
            }
        }
    }

    fn set_task(&mut self, w: &[i16]) -> anyhow::Result<u32> {
        let w = heapless::Vec::from_slice(w).map_err(|_| anyhow::anyhow!("w longer than the wire allows"))?;
        self.link.send(&HostMsg::SetTask { w })?;
        match self.expect("TaskSet")? {
            DeviceMsg::TaskSet { ticks } => Ok(ticks),
            other => anyhow::bail!("expected TaskSet, got {other:?}"),
        }
    }

    fn observe(&mut self, seq: u32, obs: &[i16]) -> anyhow::Result<(u8, u8, i64, u32)> {
        let obs = heapless::Vec::from_slice(obs).map_err(|_| anyhow::anyhow!("observation too long"))?;
        self.link.send(&HostMsg::Observe { seq, obs })?;
        match self.expect("Action")? {
            DeviceMsg::Action { seq: s, action, policy, q, ticks } if s == seq => {
                Ok((action, policy, q, ticks))
            }
            other => anyhow::bail!("expected Action for seq {seq}, got {other:?}"),
        }
    }

    fn set_mode(&mut self, folded: bool) -> anyhow::Result<()> {
        self.link.send(&HostMsg::SetMode { folded })?;
        match self.expect("Pong")? {
            DeviceMsg::Pong => Ok(()),
            other => anyhow::bail!("expected Pong after SetMode, got {other:?}"),
        }
    }

    fn inject(&mut self, fault: Fault, seq: u32, obs: &[i16], inputs: usize) -> anyhow::Result<()> {
        use sf_infer::wire::{encode, MAX_FRAME};
        let mut buf = [0u8; MAX_FRAME];
        let valid = |buf: &mut [u8; MAX_FRAME]| -> anyhow::Result<Vec<u8>> {
            let obs = heapless::Vec::from_slice(obs).map_err(|_| anyhow::anyhow!("obs"))?;
            Ok(encode(&HostMsg::Observe { seq, obs }, buf).map_err(anyhow::Error::msg)?.to_vec())
        };
        match fault {
            Fault::BadCrc => {
                let mut f = valid(&mut buf)?;
                let n = f.len();
                f[n - 2] = if f[n - 2] == 0x55 { 0x56 } else { 0x55 };
                self.link.send_raw(&f)?;
            }
            Fault::Truncated => {
                let f = valid(&mut buf)?;
                let mut t = f[..f.len() / 2].to_vec();
                t.push(0);
                self.link.send_raw(&t)?;
            }
            Fault::Garbage => {
                let mut x = 0x2545_F491_4F6C_DD1Du64 ^ u64::from(seq);
                let g: Vec<u8> = (0..1024)
                    .map(|_| {
                        x ^= x << 13;
                        x ^= x >> 7;
                        x ^= x << 17;
                        (x >> 24) as u8
                    })
                    .collect();
                self.link.send_raw(&g)?;
                self.link.send_raw(&[0])?;
            }
            Fault::Oversized => {
                let mut f = vec![0x11u8; 3 * MAX_FRAME];
                f.push(0);
                self.link.send_raw(&f)?;
            }
            Fault::UnknownTag => {
                let mut body = vec![0xEEu8, 0x01];
                body.extend_from_slice(&sf_infer::blob::CRC32.checksum(&body).to_le_bytes());
                let mut enc = vec![0u8; body.len() + 4];
                let n = cobs::encode(&body, &mut enc);
                enc.truncate(n);
                enc.push(0);
                self.link.send_raw(&enc)?;
            }
            Fault::WrongInputLength => {
                let mut long = obs.to_vec();
                long.resize(inputs + 1, 0);
                let obs = heapless::Vec::from_slice(&long).map_err(|_| anyhow::anyhow!("obs"))?;
                self.link.send(&HostMsg::Observe { seq, obs })?;
            }
            Fault::Silence => std::thread::sleep(Duration::from_millis(200)),
        }
        self.resync()
    }
}

/// Runs the HIL loop.
pub fn run(o: &HilOptions) -> anyhow::Result<HilReport> {
    let started = Instant::now();
    let model = Model::from_bytes(&o.blob).map_err(|e| anyhow::anyhow!("blob: {e}"))?;
    let frac = model.obs_frac_bits().context("HIL needs an MLP blob")?;
    anyhow::ensure!(
        model.features() == FEATURES && model.actions() == ACTIONS,
        "blob is not a reacher model"
    );
    let sizes = elf::sizes(&o.elf)?;
    let link = Link::spawn(&o.board.qemu_args(&o.elf))?;
    let mut s = Session { link, timeout: o.timeout, timeouts: 0, errors: Vec::new() };
    match s.expect("Ready")? {
        DeviceMsg::Ready { blob_crc, .. } => {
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
                let host = model
                    .gpi_folded(Input::Observation(&x), &*folded, &mut scratch)
                    .map_err(anyhow::Error::msg)?;
                let (action, policy, q, tk) = s.observe(seq, &x)?;
                decisions += 1;
                ticks.push(tk);
                if (action, policy, q) != (host.action, host.policy, host.q) {
                    mismatches += 1;
                }
                anyhow::ensure!(
                    usize::from(action) < ACTIONS,
                    "device chose action {action}, not below {ACTIONS}"
                );
                let torque = env.torque(usize::from(action));
                let (next, done) = env.step(usize::from(action), &mut phi);
                ret += phi.iter().zip(w).map(|(p, w)| p * w).sum::<f64>();
                if ep == 0 {
                    let (state, tip) = (env.state(), env.tip());
                    steps.push(StepRecord { t: t + 1, state, action: usize::from(action), torque, tip, phi });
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
                let d = model
                    .gpi_folded(Input::Observation(&x), &*folded, &mut scratch)
                    .map_err(anyhow::Error::msg)?;
                let (next, done) = env.step(usize::from(d.action), &mut phi);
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
    }

    // Golden vectors on the device: folded, then unfolded (which also times the unfolded path).
    let (mut golden_checked, mut golden_mismatches) = (0, 0);
    if let Some(g) = &o.golden {
        anyhow::ensure!(
            g.blob_crc == crate::quant::golden::blob_crc(&o.blob),
            "golden vectors are for another blob"
        );
        for folded_mode in [true, false] {
            s.set_mode(folded_mode)?;
            for (ti, w) in g.tasks.iter().enumerate() {
                s.set_task(w)?;
                for d in g.decisions.iter().filter(|d| d.task == ti) {
                    seq += 1;
                    let (a, p, q, tk) = s.observe(seq, &g.observations[d.obs])?;
                    let want = if folded_mode { d.folded } else { d.unfolded };
                    golden_checked += 1;
                    golden_mismatches += usize::from((a, p, q) != want);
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
    })
}

fn model_inputs(model: &Model<'_>) -> usize {
    match model {
        Model::Mlp(m) => m.inputs(),
        Model::Tabular(_) => 0,
    }
}

//! Post-training quantization of the SF network into an `sf-infer` MLP blob, its report, and
//! the golden vectors that pin the integer results across targets.
//!
//! - [`calib`]: observation sets from seeded rollouts (calibration and held-out).
//! - [`ptq`]: the int8 scheme (TFLite-style, see `docs/BLOB_FORMAT.md`) and the blob.
//! - [`report`]: ε, action agreement, int8 vs f32 returns and the transfer bound.
//! - [`report_continuous`]: the same for a continuous network: ε_quant over the box, the
//!   integer greedy step's certificate, returns and the bound with ε_argmax.
//! - [`golden`]: fixed inputs and the decisions `sf-infer` gives for them.
//! - [`choice`]: a decision of either action space, host's or device's.

pub mod calib;
pub mod choice;
pub mod golden;
pub mod ptq;
pub mod report;
pub mod report_continuous;

use sf_infer::quantize::to_fixed_i16;

use crate::reacher::config::OBS_DIM;

/// The int16 observation the device receives: each value rounded to `frac_bits` fractional
/// bits, saturating outside the int16 range (documented in `docs/PROTOCOL.md`).
pub fn obs_fixed(obs: &[f64; OBS_DIM], frac_bits: u8) -> anyhow::Result<[i16; OBS_DIM]> {
    let mut out = [0i16; OBS_DIM];
    for (o, &x) in out.iter_mut().zip(obs) {
        *o = to_fixed_i16(x, frac_bits).map_err(|e| anyhow::anyhow!("observation {x}: {e}"))?;
    }
    Ok(out)
}

/// A task's w as int16 with `frac_bits` fractional bits; values that do not fit are an error
/// (a silently saturated w would be a different task).
pub fn w_fixed(w: &[f64], frac_bits: u8) -> anyhow::Result<Vec<i16>> {
    let limit = f64::from(i16::MAX) / f64::from(1u32 << frac_bits);
    w.iter()
        .enumerate()
        .map(|(k, &x)| {
            anyhow::ensure!(
                x.is_finite() && x.abs() <= limit,
                "w[{k}] = {x}: outside ±{limit:.3}, the range of the blob's Q.{frac_bits} task weights"
            );
            Ok(to_fixed_i16(x, frac_bits)?)
        })
        .collect()
}

use std::borrow::Cow;
use std::path::Path;

use rand::SeedableRng;

use crate::deep::checkpoint::Meta;
use crate::deep::method::one_hot;
use crate::deep::policy::SfPolicy;
use crate::deep::results::load_policy;
use crate::reacher::config::TEST_TARGETS;
use crate::reacher::env::Observation;

/// What `sf-train export` does, as options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportOptions {
    /// Calibration states.
    pub calib: usize,
    /// Seed of the calibration (and report) rollouts.
    pub seed: u64,
    /// Quantizer options.
    pub ptq: ptq::PtqOptions,
}

impl Default for ExportOptions {
    /// 4096 calibration states (41 episodes), seed 0.
    fn default() -> Self {
        ExportOptions { calib: 4096, seed: 0, ptq: ptq::PtqOptions::default() }
    }
}

/// A checkpoint, quantized.
pub struct Exported {
    /// The f32 network.
    pub policy: SfPolicy,
    /// Its checkpoint metadata.
    pub meta: Meta,
    /// The quantized network and blob.
    pub quantized: ptq::Quantized,
    /// The calibration states the activation ranges came from (rollouts on the training
    /// tasks); the report measures `eps_calib` on them, never on the states it certifies.
    pub calibration: Vec<Observation>,
}

/// The f32 policy whose GPI decides task `w`: for a universal network (USFA) its view at
/// `C = {w} ∪ sources` (block 0 is z = w, block j + 1 source j), the order the universal blob's
/// candidates follow; an SF network as it is.
pub fn gpi_view<'p>(
    policy: &'p SfPolicy,
    w: &[f64],
    sources: &[Vec<f64>],
) -> anyhow::Result<Cow<'p, SfPolicy>> {
    if policy.shape.is_universal() {
        Ok(Cow::Owned(policy.with_candidates(&crate::deep::usfa::candidates(w, sources))?))
    } else {
        Ok(Cow::Borrowed(policy))
    }
}

/// The task vectors a universal network is calibrated at: the training tasks, then `draws`
/// task vectors from the checkpoint's own D_z (seeded from the calibration seed), never a test
/// task chosen by hand.
pub fn calibration_tasks(meta: &Meta, draws: usize, seed: u64) -> Vec<Vec<f64>> {
    let dz = meta.config.usfa.clone().unwrap_or_default();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(calib::calibration_seed(seed) ^ 0xD2);
    let mut zs = meta.tasks.clone();
    zs.extend((0..draws).map(|_| dz.sample(&meta.tasks, &mut rng)));
    zs
}

/// D_z draws added to the training tasks when calibrating a universal network.
pub const CALIBRATION_DZ_DRAWS: usize = 4;

/// Loads an SF-DQN or USFA checkpoint (a checkpoint directory or a run directory) and quantizes
/// it with activation ranges from `opts.calib` states of rollouts on its **training** tasks: an
/// MLP blob for SF-DQN, a universal blob (the training tasks as its fixed candidates) for USFA.
pub fn export_checkpoint(checkpoint: &Path, opts: &ExportOptions) -> anyhow::Result<Exported> {
    let (policy, meta) = load_policy(checkpoint)?;
    anyhow::ensure!(
        meta.kind == "sfdqn" || meta.kind == "usfa",
        "{} is a {} checkpoint; export needs SF-DQN or USFA",
        checkpoint.display(),
        meta.kind
    );
    let states = calibration_states(&policy, &meta, opts.calib, opts.seed)?;
    let quantized = if policy.shape.is_universal() {
        let zs = calibration_tasks(&meta, CALIBRATION_DZ_DRAWS, opts.seed);
        ptq::quantize_universal(&policy, &states, &zs, &meta.tasks, &opts.ptq)?
    } else {
        ptq::quantize(&policy, &states, &opts.ptq)?
    };
    Ok(Exported { policy, meta, quantized, calibration: states })
}

/// Calibration states of a checkpoint's network: `n` states of ε-greedy GPI rollouts on its
/// training tasks, with the training ε, from the calibration seed stream of `seed` (what
/// `sf-train reacher export` and `sf_gpi.export` quantize with).
pub fn calibration_states(
    policy: &SfPolicy,
    meta: &Meta,
    n: usize,
    seed: u64,
) -> anyhow::Result<Vec<Observation>> {
    let cfg = &meta.config;
    calib::rollout_states(
        policy,
        &meta.tasks,
        &cfg.reacher,
        &meta.tasks,
        n,
        cfg.epsilon_train,
        calib::calibration_seed(seed),
    )
}

/// Whether a blob with `frac_bits` fractional bits of w can hold the reacher's tasks (the test
/// tasks, one-hot with weight 1, which the report, the golden vectors and `hil` send): the
/// first task weight that does not fit, as an error, else `Ok`. Cheap: call it before export.
pub fn check_w_frac_bits(frac_bits: u8) -> anyhow::Result<()> {
    anyhow::ensure!(frac_bits <= 15, "{frac_bits} is not in 0..=15");
    for (i, w) in test_tasks().iter().enumerate() {
        w_fixed(w, frac_bits).map_err(|e| anyhow::anyhow!("test task {i}: {e}"))?;
    }
    Ok(())
}

/// The 8 test tasks (one-hot on targets 4..12).
pub fn test_tasks() -> Vec<Vec<f64>> {
    TEST_TARGETS.iter().map(|&k| one_hot(k)).collect()
}

/// Held-out states for the report and the golden vectors: rollouts of f32 GPI on the test
/// tasks with the test ε, from a seed stream disjoint from calibration.
pub fn held_out_states(e: &Exported, n: usize, seed: u64) -> anyhow::Result<Vec<Observation>> {
    let cfg = &e.meta.config;
    calib::rollout_states(
        &e.policy,
        &e.meta.tasks,
        &cfg.reacher,
        &test_tasks(),
        n,
        cfg.epsilon_test,
        calib::held_out_seed(seed),
    )
}

/// Golden vectors for an exported blob: the 8 test tasks plus two mixed ones (a positive
/// combination, and one with a negative weight), on `n` held-out observations.
pub fn golden_vectors(e: &Exported, n: usize, seed: u64) -> anyhow::Result<golden::Golden> {
    let q = &e.quantized;
    let mut tasks = test_tasks();
    let mut mixed = vec![0.0; crate::reacher::config::FEATURES];
    mixed[4] = 0.5;
    mixed[8] = 0.5;
    tasks.push(mixed);
    let mut signed = vec![0.0; crate::reacher::config::FEATURES];
    signed[6] = 1.0;
    signed[0] = -0.5;
    tasks.push(signed);
    let tasks = tasks.iter().map(|w| w_fixed(w, q.scheme.w_frac_bits)).collect::<anyhow::Result<_>>()?;
    // Spread the observations over the whole held-out stream rather than one episode.
    let states = held_out_states(e, 20 * n, seed)?;
    let observations = states
        .iter()
        .step_by(20)
        .take(n)
        .map(|o| Ok(obs_fixed(o, q.scheme.obs_frac_bits)?.to_vec()))
        .collect::<anyhow::Result<_>>()?;
    golden::generate(&q.blob, tasks, observations)
}

/// The quantization report of an export on the 8 test tasks, from `held_out` states of
/// [`held_out_states`] and `episodes` greedy episodes per task, both seeded by `seed`.
pub fn export_report(
    e: &Exported,
    held_out: usize,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<report::QuantReport> {
    run_report(e, held_out, episodes, seed, report::report)
}

/// [`export_report`] for a continuous export (blob kind 4): [`report_continuous::report`] on
/// the same held-out states and episodes.
pub fn export_report_continuous(
    e: &Exported,
    held_out: usize,
    episodes: usize,
    seed: u64,
) -> anyhow::Result<report_continuous::ContinuousReport> {
    run_report(e, held_out, episodes, seed, report_continuous::report)
}

/// The arguments every report takes: the export's network, sources, reacher and γ, its blob,
/// its calibration states and `held_out` fresh ones, the test tasks.
type ReportFn<R> = fn(
    &SfPolicy,
    &[Vec<f64>],
    &crate::reacher::config::ReacherConfig,
    f64,
    &[u8],
    report::States<'_>,
    &[Vec<f64>],
    usize,
    u64,
) -> anyhow::Result<R>;

fn run_report<R>(
    e: &Exported,
    held_out: usize,
    episodes: usize,
    seed: u64,
    f: ReportFn<R>,
) -> anyhow::Result<R> {
    let held = held_out_states(e, held_out, seed)?;
    let cfg = &e.meta.config;
    f(
        &e.policy,
        &e.meta.tasks,
        &cfg.reacher,
        cfg.gamma,
        &e.quantized.blob,
        report::States { calibration: &e.calibration, held_out: &held },
        &test_tasks(),
        episodes,
        seed,
    )
}

//! What the fuzz targets share: a valid model built from fuzz bytes, and the checks that every
//! call on a valid model must pass.
//!
//! A valid model is one [`Model::from_bytes`] accepted. On it, with arguments that fit it, every
//! call must succeed; with arguments that do not, every call must fail with its documented
//! error. Panics, wrong errors and inconsistent answers all abort the fuzzer.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing, clippy::panic)]

use arbitrary::{Result, Unstructured};
use sf_infer::capacity::{
    MAX_ACTIONS, MAX_FEATURES, MAX_HIDDEN_LAYERS, MAX_INPUTS, MAX_POLICIES, MAX_WIDE_HEAD_INPUTS, MAX_WIDTH,
};
use sf_infer::fixed::{BIAS_LIMIT, MAX_FRAC_BITS, MULTIPLIER_MIN, SHIFT_MAX, SHIFT_MIN};
use sf_infer::fold::EXP_MIN;
use sf_infer::mlp::{HeadBits, InputQuant, TrunkLayout};
use sf_infer::writer::{
    write_continuous, write_mlp, write_tabular, DenseSpec, HiddenSpec, MlpSpec, TabularSpec,
};
use sf_infer::{Decision, Error, FoldedTask, Input, Model, Scratch};

/// The shipped models, for targets that fuzz the inputs of a real network.
pub const REACHER: &[u8] = include_bytes!("../../models/reacher.sfb");
/// The shipped tabular seed example.
pub const SEED_EXAMPLE: &[u8] = include_bytes!("../../models/seed-example.sfb");

/// A folded-task buffer that fits every model this build accepts.
pub type AnyFold = FoldedTask<{ MAX_POLICIES * MAX_ACTIONS * MAX_WIDTH }, { MAX_POLICIES * MAX_ACTIONS }>;

/// Parameters of a generated model, so one fuzz input stays cheap (about a millisecond):
/// every dim can still reach its capacity, just not all at once.
const MAX_PARAMS: usize = 1 << 16;

/// MACs above which the per-(policy, action) ψ checks are skipped (they rerun the trunk).
const PSI_CHECK_BUDGET: usize = 1 << 20;

fn dim(u: &mut Unstructured<'_>, max: usize) -> Result<usize> {
    u.int_in_range(1..=max)
}

/// A value in `lo..=hi`, one time in two at an end of the range or at 0 (if in range): the
/// corners where saturations and exponent clamps live.
pub fn pick<T>(u: &mut Unstructured<'_>, lo: T, hi: T) -> Result<T>
where
    T: arbitrary::unstructured::Int + PartialOrd + Default,
{
    Ok(match u.int_in_range(0u8..=5)? {
        0 => lo,
        1 => hi,
        2 if lo <= T::default() && T::default() <= hi => T::default(),
        _ => u.int_in_range(lo..=hi)?,
    })
}

fn dense(u: &mut Unstructured<'_>, rows: usize, cols: usize, bits: HeadBits) -> Result<DenseSpec> {
    let mut d = DenseSpec::default();
    for _ in 0..rows * cols {
        d.weights.push(match bits {
            HeadBits::Eight => i16::from(pick(u, i8::MIN, i8::MAX)?),
            HeadBits::Sixteen => pick(u, i16::MIN, i16::MAX)?,
        });
    }
    for _ in 0..rows {
        d.bias.push(pick(u, -BIAS_LIMIT, BIAS_LIMIT)?);
        d.multiplier.push(pick(u, MULTIPLIER_MIN, i32::MAX)?);
        d.shift.push(pick(u, SHIFT_MIN, SHIFT_MAX)?);
    }
    Ok(d)
}

/// A valid MLP blob from fuzz bytes, or `None` when the dims are over the cost budget.
pub fn arbitrary_mlp(u: &mut Unstructured<'_>) -> Result<Option<Vec<u8>>> {
    arbitrary_mlp_of(u, false)
}

/// A valid continuous blob (the quadratic action basis: 6 head rows per feature, int8 heads)
/// from fuzz bytes, or `None` when it is over the cost budget.
pub fn arbitrary_continuous(u: &mut Unstructured<'_>) -> Result<Option<Vec<u8>>> {
    arbitrary_mlp_of(u, true)
}

fn arbitrary_mlp_of(u: &mut Unstructured<'_>, continuous: bool) -> Result<Option<Vec<u8>>> {
    let policies = dim(u, MAX_POLICIES)?;
    let actions = if continuous { sf_infer::action_box::COEFFICIENTS } else { dim(u, MAX_ACTIONS)? };
    let features = dim(u, MAX_FEATURES)?;
    let inputs = dim(u, MAX_INPUTS)?;
    let layout = if u.arbitrary()? { TrunkLayout::PerPolicy } else { TrunkLayout::Shared };
    let layers = u.int_in_range(0..=MAX_HIDDEN_LAYERS)?;
    let mut widths = Vec::new();
    for _ in 0..layers {
        widths.push(dim(u, MAX_WIDTH)?);
    }
    let trunks = if layout == TrunkLayout::Shared { 1 } else { policies };
    let mut cols = inputs;
    let mut trunk_params = 0;
    for &w in &widths {
        trunk_params += w * cols;
        cols = w;
    }
    let h = cols;
    if trunks * trunk_params + policies * actions * features * h > MAX_PARAMS {
        return Ok(None);
    }
    let mut input_quant = Vec::new();
    for _ in 0..inputs {
        input_quant.push(InputQuant {
            multiplier: pick(u, MULTIPLIER_MIN, i32::MAX)?,
            shift: pick(u, SHIFT_MIN, SHIFT_MAX)?,
            zero_point: pick(u, i8::MIN, i8::MAX)?,
        });
    }
    let mut all_trunks = Vec::new();
    for _ in 0..trunks {
        let mut cols = inputs;
        let mut trunk = Vec::new();
        for &w in &widths {
            trunk.push(HiddenSpec {
                dense: dense(u, w, cols, HeadBits::Eight)?,
                output_zero_point: u.arbitrary()?,
            });
            cols = w;
        }
        all_trunks.push(trunk);
    }
    // int16 heads where the format allows them (at most MAX_WIDE_HEAD_INPUTS inputs).
    let head_bits = if !continuous && h <= MAX_WIDE_HEAD_INPUTS && u.arbitrary()? {
        HeadBits::Sixteen
    } else {
        HeadBits::Eight
    };
    let mut heads = Vec::new();
    for _ in 0..policies {
        heads.push(dense(u, actions * features, h, head_bits)?);
    }
    let spec = MlpSpec {
        policies,
        actions,
        features,
        layout,
        obs_frac_bits: u.int_in_range(0..=MAX_FRAC_BITS)?,
        psi_frac_bits: u.int_in_range(0..=MAX_FRAC_BITS)?,
        w_frac_bits: u.int_in_range(0..=MAX_FRAC_BITS)?,
        input_quant,
        trunks: all_trunks,
        heads,
        head_bits,
    };
    // Every field is in its documented range, so the writer (which parses its own output) must
    // accept it: a rejection here is a parser bug.
    let blob = if continuous {
        write_continuous(&spec, sf_infer::continuous::ActionBasis::Quadratic2)
    } else {
        write_mlp(&spec)
    };
    Ok(Some(blob.unwrap_or_else(|e| panic!("valid MLP spec rejected: {e:?}"))))
}

/// A valid tabular blob from fuzz bytes, or `None` when it is over the cost budget.
pub fn arbitrary_tabular(u: &mut Unstructured<'_>) -> Result<Option<Vec<u8>>> {
    let policies = dim(u, MAX_POLICIES)?;
    let states = dim(u, 1 << 12)?;
    let actions = dim(u, MAX_ACTIONS)?;
    let features = dim(u, MAX_FEATURES)?;
    let n = policies * states * actions * features;
    if n > MAX_PARAMS {
        return Ok(None);
    }
    let mut psi = Vec::with_capacity(n);
    for _ in 0..n {
        psi.push(u.arbitrary()?);
    }
    let spec = TabularSpec {
        policies,
        states,
        actions,
        features,
        psi_frac_bits: u.int_in_range(0..=MAX_FRAC_BITS)?,
        w_frac_bits: u.int_in_range(0..=MAX_FRAC_BITS)?,
        psi,
    };
    Ok(Some(write_tabular(&spec).unwrap_or_else(|e| panic!("valid tabular spec rejected: {e:?}"))))
}

/// `n` values from `src`, repeated or cut to length (zeros if `src` is empty).
pub fn fit(src: &[i16], n: usize) -> Vec<i16> {
    if src.is_empty() {
        return vec![0; n];
    }
    src.iter().copied().cycle().take(n).collect()
}

/// The GPI decision implied by per-policy Q rows `q[j][a]`, with the documented tie-break
/// (largest Q, then lowest action, then lowest policy).
fn expected_decision(q: &[Vec<i64>]) -> Decision {
    let mut best: Option<Decision> = None;
    for a in 0..q[0].len() {
        for (j, row) in q.iter().enumerate() {
            if best.is_none_or(|b| row[a] > b.q) {
                best = Some(Decision { action: a as u8, policy: j as u8, q: row[a] });
            }
        }
    }
    best.unwrap()
}

/// The continuous kind's calls: each decision is the GPI over the policies' box maxima of the
/// coefficients that `q_values` reports (same tie-break), inside the box, with a certificate
/// of at least 0; discrete calls are refused.
fn check_continuous(model: &Model<'_>, w: &[i16], obs: &[i16], state: u32) {
    use sf_infer::action_box::{maximize, COEFFICIENTS, FINE_BITS, ONE};
    let (p, d) = (model.policies(), model.features());
    let w = fit(w, d);
    let task = model.task(&w).expect("a task of length d");
    let obs = fit(obs, model.observation_len().expect("a continuous model takes observations"));
    let input = Input::Observation(&obs);
    let mut scratch = Scratch::<MAX_WIDTH>::new();
    assert_eq!(model.gpi(input, &task, &mut scratch), Err(Error::ActionSpaceMismatch));
    assert_eq!(model.decide_continuous(Input::State(state), &task, &mut scratch), Err(Error::WrongInputKind));
    let mut folded: Box<AnyFold> = Box::new(AnyFold::new());
    model.fold_task(&task, &mut *folded).expect("fold_task into a buffer of capacity size");
    for use_fold in [false, true] {
        let decision = if use_fold {
            model.decide_continuous_folded(input, &*folded, &mut scratch)
        } else {
            model.decide_continuous(input, &task, &mut scratch)
        };
        let mut expected: Result<Option<(usize, sf_infer::action_box::BoxMax)>, Error> = Ok(None);
        let mut upper = i64::MIN;
        for j in 0..p {
            let mut c = [0i64; COEFFICIENTS];
            if use_fold {
                model.q_values_folded(j, input, &*folded, &mut scratch, &mut c).expect("coefficients");
            } else {
                model.q_values(j, input, &task, &mut scratch, &mut c).expect("coefficients");
            }
            match (maximize(&c), &mut expected) {
                (Ok(m), Ok(best)) => {
                    upper = upper.max(m.upper);
                    if best.is_none_or(|(_, b)| m.value > b.value) {
                        *best = Some((j, m));
                    }
                }
                (Err(e), Ok(_)) => expected = Err(e),
                _ => {}
            }
        }
        match (decision, expected) {
            (Ok(dec), Ok(Some((j, m)))) => {
                assert_eq!((usize::from(dec.policy), dec.action), (j, m.action));
                assert!(dec.action.iter().all(|&a| (-ONE..=ONE).contains(&i32::from(a))));
                assert!(dec.eps_argmax >= 0 && dec.eps_argmax << FINE_BITS >= upper - m.value);
            }
            (Err(e), Err(want)) => assert_eq!(e, want),
            (got, want) => panic!("decision {got:?} against the coefficients' {want:?}"),
        }
    }
}

/// Runs every `Model` call on a valid model with fuzzed weights `w`, observation `obs` and
/// state `state` (each fitted to the model), and checks the answers against each other.
pub fn check_model(model: &Model<'_>, w: &[i16], obs: &[i16], state: u32) {
    if let Model::Continuous(_) = model {
        return check_continuous(model, w, obs, state);
    }
    let (p, a, d) = (model.policies(), model.actions(), model.features());
    assert!(
        (1..=MAX_POLICIES).contains(&p) && (1..=MAX_ACTIONS).contains(&a) && (1..=MAX_FEATURES).contains(&d)
    );
    assert_eq!(model.q_frac_bits(), model.psi_frac_bits() + model.w_frac_bits());
    let _ = (model.macs_per_decision(), model.macs_per_decision_folded(), model.kind());

    let w = fit(w, d);
    let task = model.task(&w).expect("a task of length d");
    assert_eq!(task.w(), &w[..]);
    if d < MAX_FEATURES {
        assert_eq!(model.task(&fit(&w, d + 1)), Err(Error::TaskLengthMismatch));
    }
    assert_eq!(model.task(&[]), Err(Error::TaskLengthMismatch));

    let obs_fit;
    let (input, wrong) = match model {
        Model::Tabular(t) => {
            obs_fit = Vec::new();
            let s = state % t.states() as u32;
            assert_eq!(
                model.gpi(Input::State(t.states() as u32), &task, &mut Scratch::<0>::new()),
                Err(Error::StateOutOfRange)
            );
            (Input::State(s), Input::Observation(&obs_fit))
        }
        Model::Universal(u) => {
            obs_fit = fit(obs, u.inputs());
            assert_eq!(
                model.gpi(Input::Observation(&obs_fit[1..]), &task, &mut Scratch::<MAX_WIDTH>::new()),
                Err(Error::InputLengthMismatch)
            );
            (Input::Observation(&obs_fit), Input::State(state))
        }
        Model::Mlp(m) => {
            obs_fit = fit(obs, m.inputs());
            assert_eq!(
                model.gpi(Input::Observation(&obs_fit[1..]), &task, &mut Scratch::<MAX_WIDTH>::new()),
                Err(Error::InputLengthMismatch)
            );
            if m.scratch_width() > 1 {
                assert_eq!(
                    model.gpi(Input::Observation(&obs_fit), &task, &mut Scratch::<1>::new()),
                    Err(Error::ScratchTooSmall)
                );
            }
            (Input::Observation(&obs_fit), Input::State(state))
        }
        Model::Continuous(_) => unreachable!("check_continuous takes continuous models"),
    };
    let mut scratch = Scratch::<MAX_WIDTH>::new();
    assert_eq!(model.gpi(wrong, &task, &mut scratch), Err(Error::WrongInputKind));

    // Unfolded: the decision must be the argmax of the per-policy Q values.
    let decision = model.gpi(input, &task, &mut scratch).expect("gpi on a valid model");
    let mut q = vec![vec![0i64; a]; p];
    for (j, row) in q.iter_mut().enumerate() {
        model.q_values(j, input, &task, &mut scratch, row).expect("q_values on a valid model");
    }
    assert_eq!(decision, expected_decision(&q));
    let mut short = vec![0i64; a - 1];
    assert_eq!(model.q_values(0, input, &task, &mut scratch, &mut short), Err(Error::OutputTooShort));
    assert_eq!(
        model.q_values(p, input, &task, &mut scratch, &mut q[0].clone()),
        Err(Error::PolicyOutOfRange)
    );

    // Folded: empty buffer, a too-small buffer, then the real fold.
    let mut folded: Box<AnyFold> = Box::new(AnyFold::new());
    assert_eq!(model.gpi_folded(input, &*folded, &mut scratch), Err(Error::NoTask));
    let (v_len, r_len) = model.folded_len();
    assert!(v_len <= MAX_POLICIES * MAX_ACTIONS * MAX_WIDTH && r_len <= MAX_POLICIES * MAX_ACTIONS);
    if r_len > 0 {
        let mut tiny = FoldedTask::<1, 1>::new();
        if v_len > 1 || r_len > 1 {
            assert_eq!(model.fold_task(&task, &mut tiny), Err(Error::FoldBufferTooSmall));
        }
    }
    model.fold_task(&task, &mut *folded).expect("fold_task into a buffer of capacity size");
    assert_eq!(folded.task(), Some(&task));
    let decision_f = model.gpi_folded(input, &*folded, &mut scratch).expect("gpi_folded on a valid model");
    let mut qf = vec![vec![0i64; a]; p];
    for (j, row) in qf.iter_mut().enumerate() {
        model.q_values_folded(j, input, &*folded, &mut scratch, row).expect("q_values_folded");
    }
    assert_eq!(decision_f, expected_decision(&qf));

    match model {
        // Folding a tabular task changes nothing.
        Model::Tabular(_) => assert_eq!((decision_f, &qf), (decision, &q)),
        // The universal kind's fold is the MLP's head fold (checked by tests/universal.rs
        // against the one-policy MLP on [obs; z] bit for bit); here only the API contract.
        Model::Universal(_) => {}
        Model::Continuous(_) => unreachable!("check_continuous takes continuous models"),
        Model::Mlp(m) => {
            if p * m.macs_per_decision() <= PSI_CHECK_BUDGET {
                check_fold_bound(m, &obs_fit, &w, &q, &qf, &folded);
            }
        }
    }
}

/// `|folded Q − unfolded Q| ≤ error_bound(row) + Σ_k |w_k|` for every (policy, action), outside
/// the two saturations the `fold` module documents (an exponent clamped to `EXP_MIN`, a ψ at
/// the int16 clamp).
fn check_fold_bound(
    m: &sf_infer::mlp::MlpModel<'_>,
    obs: &[i16],
    w: &[i16],
    q: &[Vec<i64>],
    qf: &[Vec<i64>],
    folded: &AnyFold,
) {
    let (a, d) = (m.actions(), m.features());
    let w_sum: i64 = w.iter().map(|&x| i64::from(x).abs()).sum();
    let mut scratch = Scratch::<MAX_WIDTH>::new();
    let mut psi = vec![0i16; d];
    for j in 0..m.policies() {
        for act in 0..a {
            let row = j * a + act;
            if folded.exponent(row) == Some(EXP_MIN) {
                continue;
            }
            m.psi(j, obs, act, &mut scratch, &mut psi).expect("psi on a valid model");
            if psi.iter().any(|&v| v == i16::MAX || v == i16::MIN) {
                continue;
            }
            let bound = folded.error_bound(row).expect("a folded row") + w_sum;
            let diff = (q[j][act] - qf[j][act]).abs();
            assert!(
                diff <= bound,
                "policy {j} action {act}: unfolded {} folded {} differ by {diff} > bound {bound} (E = {:?})",
                q[j][act],
                qf[j][act],
                folded.exponent(row)
            );
        }
    }
}

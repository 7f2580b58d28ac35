//! The universal kind (USFA): its Q values against the independent f64 reference of the same
//! integer scheme (`common::reference_q` on the network at `[obs; z_c]`), bit-exactness with the
//! equivalent one-policy MLP on `[obs; z]`, folding, GPI over the candidates, and one test per
//! rejection path of a malformed universal blob.
#![allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{random_mlp, reference_q, MlpDims, Rng};
use proptest::prelude::*;
use sf_infer::blob::{CRC32, CRC_LEN};
use sf_infer::capacity::MAX_SOURCES;
use sf_infer::error::{Array, Dim};
use sf_infer::mlp::{InputQuant, TrunkLayout};
use sf_infer::quantize::{from_fixed, to_fixed_i16};
use sf_infer::writer::{encode_universal, frame, write_mlp, write_universal, UniversalSpec};
use sf_infer::{Error, FoldedTask, Input, Model, ModelKind, Scratch};

/// Large enough for every random model below: A ≤ 5, h ≤ 24, (J + 1)·h_0 ≤ 5·24.
type Folded = FoldedTask<{ 5 * 24 + 2 * 5 * 24 }, 5>;

/// A random universal model: a random one-policy MLP on `[obs; z]` split into its universal
/// form, with `sources` random source vectors in the w format.
fn random_universal(
    inputs: usize,
    hidden: Vec<usize>,
    actions: usize,
    features: usize,
    sources: usize,
    seed: u64,
) -> UniversalSpec {
    let dims = MlpDims {
        inputs: inputs + features,
        hidden,
        policies: 1,
        actions,
        features,
        layout: TrunkLayout::Shared,
    };
    let mlp = random_mlp(&dims, seed);
    let mut rng = Rng(seed ^ 0xC0FFEE);
    let w_frac = mlp.w_frac_bits;
    let sources = (0..sources)
        .map(|_| (0..features).map(|_| to_fixed_i16(rng.real(-1.5, 1.5), w_frac).unwrap()).collect())
        .collect();
    UniversalSpec::from_mlp(&mlp, sources).unwrap()
}

/// z_c raw: w for candidate 0, the source c − 1 otherwise.
fn candidate(spec: &UniversalSpec, w_fixed: &[i16], c: usize) -> Vec<i16> {
    if c == 0 {
        w_fixed.to_vec()
    } else {
        spec.sources[c - 1].clone()
    }
}

proptest! {
    #![proptest_config(ProptestConfig::default())]

    /// Per candidate and action: the universal Q (unfolded and folded) equals the one-policy MLP's
    /// at `[obs; z_c]` bit for bit, lies within the f64 reference's rigorous bound (plus the fold's
    /// bound when folded), and GPI picks the best (candidate, action) with the documented ties.
    #[test]
    fn universal_q_matches_the_mlp_on_obs_and_z_and_the_reference(
        inputs in 1usize..7,
        hidden in prop::collection::vec(1usize..24, 1..3),
        actions in 1usize..6,
        features in 1usize..6,
        sources in 0usize..5,
        seed in any::<u64>(),
    ) {
        let spec = random_universal(inputs, hidden, actions, features, sources, seed);
        let blob = write_universal(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        prop_assert_eq!(model.kind(), ModelKind::Universal);
        prop_assert_eq!(model.policies(), sources + 1);
        let mlp_spec = spec.as_mlp();
        let mlp_blob = write_mlp(&mlp_spec).unwrap();
        let mlp = Model::from_bytes(&mlp_blob).unwrap();

        let mut rng = Rng(seed ^ 0x5EED);
        let w: Vec<f64> = (0..features).map(|_| rng.real(-2.0, 2.0)).collect();
        let w_fixed: Vec<i16> = w.iter().map(|&x| to_fixed_i16(x, spec.w_frac_bits).unwrap()).collect();
        let task = model.task(&w_fixed).unwrap();
        let mut folded = Folded::new();
        model.fold_task(&task, &mut folded).unwrap();
        let mut mlp_folded = Folded::new();
        mlp.fold_task(&task, &mut mlp_folded).unwrap();
        let q_lsb = 2f64.powi(-i32::from(model.q_frac_bits()));
        let mut scratch = Scratch::<32>::new();
        for _ in 0..4 {
            let obs: Vec<i16> = (0..inputs).map(|_| rng.int(-1200, 1200) as i16).collect();
            let input = Input::Observation(&obs);
            let mut all_u = Vec::new();
            let mut all_f = Vec::new();
            for c in 0..=sources {
                let x: Vec<i16> = obs.iter().copied().chain(candidate(&spec, &w_fixed, c)).collect();
                let (mut qu, mut qf) = (vec![0i64; actions], vec![0i64; actions]);
                let (mut mu, mut mf) = (vec![0i64; actions], vec![0i64; actions]);
                model.q_values(c, input, &task, &mut scratch, &mut qu).unwrap();
                model.q_values_folded(c, input, &folded, &mut scratch, &mut qf).unwrap();
                mlp.q_values(0, Input::Observation(&x), &task, &mut scratch, &mut mu).unwrap();
                mlp.q_values_folded(0, Input::Observation(&x), &mlp_folded, &mut scratch, &mut mf).unwrap();
                prop_assert_eq!(&qu, &mu, "candidate {} unfolded", c);
                prop_assert_eq!(&qf, &mf, "candidate {} folded", c);
                let reference = reference_q(&mlp_spec, &x, &w, &w_fixed);
                for a in 0..actions {
                    let (q64, bound) = reference[0][a];
                    let fold_bound = folded.error_bound(a).unwrap() as f64 * q_lsb;
                    prop_assert!((from_fixed(qu[a], model.q_frac_bits()) - q64).abs() <= bound + 1e-9,
                        "c={} a={}: unfolded {} vs f64 {} (bound {})", c, a, from_fixed(qu[a], model.q_frac_bits()), q64, bound);
                    prop_assert!((from_fixed(qf[a], model.q_frac_bits()) - q64).abs() <= bound + fold_bound + 1e-9,
                        "c={} a={}: folded vs f64 {}", c, a, q64);
                }
                all_u.push(qu);
                all_f.push(qf);
            }
            // GPI: the largest Q, ties to the lowest action, then the lowest candidate.
            let best = |q: &[Vec<i64>]| {
                let mut b = (0usize, 0usize, i64::MIN);
                for (c, row) in q.iter().enumerate() {
                    for (a, &v) in row.iter().enumerate() {
                        if v > b.2 || (v == b.2 && a < b.1) || (c == 0 && a == 0) {
                            b = (c, a, v);
                        }
                    }
                }
                b
            };
            let du = model.gpi(input, &task, &mut scratch).unwrap();
            let df = model.gpi_folded(input, &folded, &mut scratch).unwrap();
            let (bc, ba, bq) = best(&all_u);
            prop_assert_eq!((du.policy as usize, du.action as usize, du.q), (bc, ba, bq));
            let (bc, ba, bq) = best(&all_f);
            prop_assert_eq!((df.policy as usize, df.action as usize, df.q), (bc, ba, bq));
        }
    }
}

fn small() -> UniversalSpec {
    random_universal(3, vec![8, 6], 3, 4, 2, 11)
}

/// Recomputes the CRC after a deliberate edit, so the edit reaches the later checks.
fn recrc(blob: &mut [u8]) {
    let n = blob.len() - CRC_LEN;
    let crc = CRC32.checksum(&blob[..n]);
    blob[n..].copy_from_slice(&crc.to_le_bytes());
}

fn err_of(spec: &UniversalSpec) -> Error {
    Model::from_bytes(&encode_universal(spec).unwrap()).expect_err("blob should be rejected")
}

#[test]
fn round_trip_keeps_dims_candidates_and_quantizers() {
    let spec = small();
    let blob = write_universal(&spec).unwrap();
    let Model::Universal(m) = Model::from_bytes(&blob).unwrap() else { panic!("wrong kind") };
    assert_eq!((m.inputs(), m.actions(), m.features(), m.sources(), m.candidates()), (3, 3, 4, 2, 3));
    assert_eq!(m.mlp().hidden_widths().collect::<Vec<_>>(), vec![8, 6]);
    for (j, s) in spec.sources.iter().enumerate() {
        for (k, &v) in s.iter().enumerate() {
            assert_eq!(m.source_w(j, k), Some(v));
        }
    }
    assert_eq!(m.source_w(2, 0), None);
    assert_eq!(m.source_w(0, 4), None);
    for (k, q) in spec.task_quant.iter().enumerate() {
        assert_eq!(m.task_quant(k), Some(*q));
    }
    assert_eq!(m.task_quant(4), None);
    let model = Model::Universal(m);
    // A·h folded weights, two int16 per offset for (J + 1)·h_0 offsets; A rows.
    assert_eq!(model.folded_len(), (3 * 6 + 2 * 3 * 8, 3));
    assert_eq!(model.scratch_width(), 8);
    // Per candidate: h_0·d task columns, the trunk (8·3 + 6·8), the head A·d·h and ψ·w A·d.
    assert_eq!(model.macs_per_decision(), 3 * (8 * 4 + 8 * 3 + 6 * 8 + 3 * 4 * 6 + 3 * 4));
    assert_eq!(model.macs_per_decision_folded(), 3 * (8 * 3 + 6 * 8 + 3 * 6));
}

/// The reacher's USFA shape fits the buffers every board was built with for SF-DQN
/// (`firmware-example/boards/buffers.rs`: V = 36·64, R = 36, scratch 64).
#[test]
fn the_reacher_shape_fits_the_sf_dqn_buffers() {
    let dims = MlpDims {
        inputs: 18,
        hidden: vec![64, 64],
        policies: 1,
        actions: 9,
        features: 12,
        layout: TrunkLayout::Shared,
    };
    let sources = (0..4).map(|j| (0..12).map(|k| if k == j { 4096 } else { 0 }).collect()).collect();
    let spec = UniversalSpec::from_mlp(&random_mlp(&dims, 3), sources).unwrap();
    let blob = write_universal(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    assert_eq!(model.folded_len(), (9 * 64 + 2 * 5 * 64, 9));
    let (v, r) = model.folded_len();
    assert!(v <= 36 * 64 && r <= 36 && model.scratch_width() <= 64);
    let mut folded = Box::new(FoldedTask::<{ 36 * 64 }, 36>::new());
    let task = model.task(&[4096; 12]).unwrap();
    model.fold_task(&task, &mut *folded).unwrap();
    let mut scratch = Scratch::<64>::new();
    model.gpi_folded(Input::Observation(&[100; 6]), &*folded, &mut scratch).unwrap();
    assert_eq!(model.macs_per_decision_folded(), 5 * (64 * 6 + 64 * 64 + 9 * 64));
}

#[test]
fn folding_checks_capacity_and_refuses_foreign_buffers() {
    let spec = small();
    let blob = write_universal(&spec).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let task = model.task(&[512, -256, 100, 0]).unwrap();
    let obs = [100i16, -200, 300];
    let mut scratch = Scratch::<8>::new();
    let mut exact = FoldedTask::<{ 18 + 48 }, 3>::new();
    assert_eq!(model.gpi_folded(Input::Observation(&obs), &exact, &mut scratch), Err(Error::NoTask));
    model.fold_task(&task, &mut exact).unwrap();
    let d = model.gpi_folded(Input::Observation(&obs), &exact, &mut scratch).unwrap();
    assert!(usize::from(d.policy) < 3 && usize::from(d.action) < 3);
    let mut short = FoldedTask::<{ 18 + 47 }, 3>::new();
    assert_eq!(model.fold_task(&task, &mut short), Err(Error::FoldBufferTooSmall));
    let mut few_rows = FoldedTask::<{ 18 + 48 }, 2>::new();
    assert_eq!(model.fold_task(&task, &mut few_rows), Err(Error::FoldBufferTooSmall));
    assert_eq!(
        model.fold_task(&sf_infer::Task::new(&[1, 2]).unwrap(), &mut exact),
        Err(Error::TaskLengthMismatch)
    );
    assert_eq!(model.gpi_folded(Input::Observation(&obs), &exact, &mut scratch), Ok(d), "kept the task");
    assert_eq!(model.gpi(Input::State(0), &task, &mut scratch), Err(Error::WrongInputKind));
    assert_eq!(
        model.gpi(Input::Observation(&obs[..2]), &task, &mut scratch),
        Err(Error::InputLengthMismatch)
    );
    let mut out = [0i64; 3];
    assert_eq!(
        model.q_values(3, Input::Observation(&obs), &task, &mut scratch, &mut out),
        Err(Error::PolicyOutOfRange)
    );
    assert_eq!(
        model.q_values_folded(3, Input::Observation(&obs), &exact, &mut scratch, &mut out),
        Err(Error::PolicyOutOfRange)
    );

    // An MLP of the same head shape (1 policy, A = 3, h = 6) folded into a buffer: the
    // universal model refuses it, and the MLP refuses the universal one.
    let mlp_spec = random_mlp(
        &MlpDims {
            inputs: 3,
            hidden: vec![6],
            policies: 1,
            actions: 3,
            features: 4,
            layout: TrunkLayout::Shared,
        },
        5,
    );
    let mlp_blob = write_mlp(&mlp_spec).unwrap();
    let mlp = Model::from_bytes(&mlp_blob).unwrap();
    let mut other = FoldedTask::<{ 18 + 48 }, 3>::new();
    mlp.fold_task(&task, &mut other).unwrap();
    assert_eq!(model.gpi_folded(Input::Observation(&obs), &other, &mut scratch), Err(Error::FoldMismatch));
    assert_eq!(mlp.gpi_folded(Input::Observation(&obs), &exact, &mut scratch), Err(Error::FoldMismatch));
}

// ---- rejection of malformed universal blobs -----------------------------------------------------

#[test]
fn rejects_a_universal_blob_without_hidden_layers() {
    let mut spec = small();
    spec.trunk.clear();
    assert_eq!(err_of(&spec), Error::ZeroDimension(Dim::Layers));
}

#[test]
fn rejects_more_sources_than_the_capacity() {
    let mut spec = small();
    spec.sources = vec![vec![0; 4]; MAX_SOURCES + 1];
    assert_eq!(err_of(&spec), Error::CapacityExceeded(Dim::Sources));
    spec.sources.pop();
    assert!(write_universal(&spec).is_ok(), "{MAX_SOURCES} sources are accepted");
}

#[test]
fn rejects_task_arrays_whose_lengths_do_not_match_the_dims() {
    let mut spec = small();
    spec.task_quant.pop();
    assert_eq!(err_of(&spec), Error::PayloadLengthMismatch(Array::TaskMultiplier));

    let mut spec = small();
    spec.task_weights.pop();
    assert_eq!(err_of(&spec), Error::PayloadLengthMismatch(Array::TaskWeights));

    let mut spec = small();
    spec.sources[1].pop();
    assert_eq!(err_of(&spec), Error::PayloadLengthMismatch(Array::SourceW));

    // The MLP part is checked as an MLP body is.
    let mut spec = small();
    spec.head.bias.pop();
    assert_eq!(err_of(&spec), Error::PayloadLengthMismatch(Array::HeadBias));
    let mut spec = small();
    spec.input_quant.push(InputQuant { multiplier: 1 << 30, shift: 0, zero_point: 0 });
    assert_eq!(err_of(&spec), Error::PayloadLengthMismatch(Array::TrunkWeights));
}

#[test]
fn rejects_single_task_quantizer_arrays_of_the_wrong_length() {
    // The writer emits the three task-quantizer arrays from one list; edit the body to make
    // each one wrong alone. Body order: ... input_zero_point, task_multiplier, task_shift,
    // task_zero_point, ...: find task_shift by its contents.
    let mut spec = small();
    for (k, q) in spec.task_quant.iter_mut().enumerate() {
        q.shift = -(k as i8) - 20; // distinctive bytes
        q.zero_point = 77;
    }
    let blob = write_universal(&spec).unwrap();
    let d = spec.features;
    let shifts: Vec<u8> = spec.task_quant.iter().map(|q| q.shift as u8).collect();
    let zps: Vec<u8> = spec.task_quant.iter().map(|q| q.zero_point as u8).collect();
    let find = |needle: &[u8]| {
        blob.windows(needle.len() + 1).position(|w| w[0] as usize == d && &w[1..] == needle).unwrap()
    };
    for (needle, array) in [(&shifts, Array::TaskShift), (&zps, Array::TaskZeroPoint)] {
        // Shorten the array by one: its length byte d → d − 1, drop its last byte, keep the frame.
        let at = find(needle);
        let mut body = blob[12..blob.len() - CRC_LEN].to_vec();
        body[at - 12] = (d - 1) as u8;
        body.remove(at - 12 + d);
        let edited = frame(ModelKind::Universal, &body).unwrap();
        assert_eq!(Model::from_bytes(&edited).unwrap_err(), Error::PayloadLengthMismatch(array));
    }
}

#[test]
fn rejects_bad_task_quantizer_requantization() {
    let mut spec = small();
    spec.task_quant[2].multiplier = 5;
    assert_eq!(err_of(&spec), Error::InvalidRequantization);
    let mut spec = small();
    spec.task_quant[0].shift = 31;
    assert_eq!(err_of(&spec), Error::InvalidRequantization);
}

#[test]
fn rejects_an_mlp_body_under_the_universal_kind_and_the_reverse() {
    let mlp = write_mlp(&small().as_mlp()).unwrap();
    let mut as_universal = mlp.clone();
    as_universal[6] = ModelKind::Universal.code();
    recrc(&mut as_universal);
    assert!(Model::from_bytes(&as_universal).is_err());
    let mut as_mlp = write_universal(&small()).unwrap();
    as_mlp[6] = ModelKind::Mlp.code();
    recrc(&mut as_mlp);
    assert!(Model::from_bytes(&as_mlp).is_err());
}

#[test]
fn every_byte_flip_bit_flip_and_truncation_of_a_universal_blob_is_rejected() {
    let blob = write_universal(&small()).unwrap();
    assert!(Model::from_bytes(&blob).is_ok());
    let mut copy = blob.clone();
    for i in 0..blob.len() {
        for mask in [0xFFu8, 0x01, 0x02, 0x04, 0x08, 0x10, 0x20, 0x40, 0x80] {
            copy[i] ^= mask;
            assert!(Model::from_bytes(&copy).is_err(), "byte {i} ^ {mask:#x} accepted");
            copy[i] ^= mask;
        }
    }
    for n in 0..blob.len() {
        assert!(Model::from_bytes(&blob[..n]).is_err(), "truncation to {n} accepted");
    }
}

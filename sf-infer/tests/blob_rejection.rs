//! Blob round trip, one test per rejection path, exhaustive byte and bit flips, and the
//! argument errors of inference.
#![allow(clippy::indexing_slicing, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{random_mlp, MlpDims};
use sf_infer::blob::{CRC32, CRC_LEN, HEADER_LEN};
use sf_infer::capacity::{MAX_ACTIONS, MAX_FEATURES, MAX_HIDDEN_LAYERS, MAX_POLICIES, MAX_WIDTH};
use sf_infer::error::{Array, Dim};
use sf_infer::mlp::TrunkLayout;
use sf_infer::writer::{encode_mlp, encode_tabular, frame, write_mlp, write_tabular, MlpSpec, TabularSpec};
use sf_infer::{Error, Input, Model, ModelKind, Scratch, Task};

fn tabular_spec() -> TabularSpec {
    let (p, s, a, d) = (2, 3, 4, 5);
    TabularSpec {
        policies: p,
        states: s,
        actions: a,
        features: d,
        psi_frac_bits: 11,
        w_frac_bits: 12,
        psi: (0..p * s * a * d).map(|i| (i as i16 * 37) - 700).collect(),
    }
}

fn mlp_spec(layout: TrunkLayout) -> MlpSpec {
    let dims = MlpDims { inputs: 4, hidden: vec![8, 6], policies: 2, actions: 3, features: 4, layout };
    random_mlp(&dims, 7)
}

/// Recomputes the CRC after a deliberate edit, so the edit reaches the later checks.
fn recrc(blob: &mut [u8]) {
    let n = blob.len() - CRC_LEN;
    let crc = CRC32.checksum(&blob[..n]);
    blob[n..].copy_from_slice(&crc.to_le_bytes());
}

fn err(blob: &[u8]) -> Error {
    Model::from_bytes(blob).expect_err("blob should be rejected")
}

#[test]
fn tabular_round_trip_reads_back_every_entry() {
    let spec = tabular_spec();
    let blob = write_tabular(&spec).unwrap();
    let Model::Tabular(m) = Model::from_bytes(&blob).unwrap() else { panic!("wrong kind") };
    assert_eq!((m.policies(), m.states(), m.actions(), m.features()), (2, 3, 4, 5));
    assert_eq!((m.psi_frac_bits(), m.w_frac_bits()), (11, 12));
    let mut out = [0i16; 5];
    let mut i = 0;
    for j in 0..2 {
        for s in 0..3 {
            for a in 0..4 {
                m.psi(j, s, a, &mut out).unwrap();
                assert_eq!(&out[..], &spec.psi[i..i + 5]);
                i += 5;
            }
        }
    }
}

#[test]
fn mlp_round_trip_keeps_dims_and_quant_params() {
    for layout in [TrunkLayout::Shared, TrunkLayout::PerPolicy] {
        let spec = mlp_spec(layout);
        let blob = write_mlp(&spec).unwrap();
        let model = Model::from_bytes(&blob).unwrap();
        let Model::Mlp(m) = model else { panic!("wrong kind") };
        assert_eq!(m.layout(), layout);
        assert_eq!(m.hidden_widths().collect::<Vec<_>>(), vec![8, 6]);
        assert_eq!((m.inputs(), m.policies(), m.actions(), m.features()), (4, 2, 3, 4));
        for (i, q) in spec.input_quant.iter().enumerate() {
            assert_eq!(m.input_quant(i), Some(*q));
        }
        assert_eq!(m.input_quant(4), None);
        for (t, trunk) in spec.trunks.iter().enumerate() {
            for (l, layer) in trunk.iter().enumerate() {
                assert_eq!(m.hidden_zero_point(t, l), Some(layer.output_zero_point));
            }
        }
        assert_eq!(model.scratch_width(), 8);
        let trunk_macs = 4 * 8 + 8 * 6;
        let trunks = if layout == TrunkLayout::Shared { 1 } else { 2 };
        assert_eq!(model.macs_per_decision(), trunks * trunk_macs + 2 * 3 * 4 * 6 + 2 * 3 * 4);
    }
}

// ---- container ------------------------------------------------------------------------------

#[test]
fn rejects_truncated() {
    let blob = write_tabular(&tabular_spec()).unwrap();
    assert_eq!(err(&blob[..HEADER_LEN - 1]), Error::Truncated);
    assert_eq!(err(&blob[..blob.len() - 1]), Error::Truncated);
    assert_eq!(err(&[]), Error::Truncated);
}

#[test]
fn rejects_trailing_bytes() {
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob.push(0);
    assert_eq!(err(&blob), Error::TrailingBytes);
}

#[test]
fn rejects_bad_magic() {
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob[0] = b'X';
    assert_eq!(err(&blob), Error::BadMagic);
}

#[test]
fn rejects_unsupported_version() {
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob[4] = 2;
    recrc(&mut blob);
    assert_eq!(err(&blob), Error::UnsupportedVersion(2));
}

#[test]
fn rejects_crc_mismatch() {
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    let mid = blob.len() / 2;
    blob[mid] ^= 0x10;
    assert_eq!(err(&blob), Error::CrcMismatch);
}

#[test]
fn rejects_unknown_kind_and_reserved_byte() {
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob[6] = 9;
    recrc(&mut blob);
    assert_eq!(err(&blob), Error::UnknownModelKind(9));
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob[7] = 1;
    recrc(&mut blob);
    assert_eq!(err(&blob), Error::ReservedNotZero);
}

#[test]
fn rejects_a_declared_length_below_the_minimum() {
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob[8..12].copy_from_slice(&3u32.to_le_bytes());
    assert_eq!(err(&blob), Error::Truncated);
}

// ---- metadata ---------------------------------------------------------------------------------

#[test]
fn rejects_malformed_metadata() {
    // A body that ends in the middle of a varint.
    let blob = frame(ModelKind::Tabular, &[0x80]).unwrap();
    assert_eq!(err(&blob), Error::MalformedMetadata);
    // A tabular body read as an MLP: the arrays do not line up.
    let mut blob = write_tabular(&tabular_spec()).unwrap();
    blob[6] = ModelKind::Mlp.code();
    recrc(&mut blob);
    assert_eq!(err(&blob), Error::MalformedMetadata);
}

#[test]
fn rejects_unused_body_bytes() {
    let blob = write_tabular(&tabular_spec()).unwrap();
    let mut body = blob[HEADER_LEN..blob.len() - CRC_LEN].to_vec();
    body.push(0);
    assert_eq!(err(&frame(ModelKind::Tabular, &body).unwrap()), Error::UnusedBodyBytes);
}

#[test]
fn rejects_zero_dims() {
    let mut spec = tabular_spec();
    spec.actions = 0;
    spec.psi.clear();
    assert_eq!(err(&encode_tabular(&spec).unwrap()), Error::ZeroDimension(Dim::Actions));
    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.trunks[0][0].dense = Default::default();
    assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::ZeroDimension(Dim::Width));
}

#[test]
fn rejects_dims_above_capacity_instead_of_truncating() {
    let grow = |f: &dyn Fn(&mut TabularSpec)| {
        let mut spec = tabular_spec();
        f(&mut spec);
        spec.psi = vec![0; spec.policies * spec.states * spec.actions * spec.features];
        err(&encode_tabular(&spec).unwrap())
    };
    assert_eq!(grow(&|s| s.policies = MAX_POLICIES + 1), Error::CapacityExceeded(Dim::Policies));
    assert_eq!(grow(&|s| s.actions = MAX_ACTIONS + 1), Error::CapacityExceeded(Dim::Actions));
    assert_eq!(grow(&|s| s.features = MAX_FEATURES + 1), Error::CapacityExceeded(Dim::Features));
    // At capacity is fine.
    let mut spec = tabular_spec();
    spec.policies = MAX_POLICIES;
    spec.psi = vec![0; MAX_POLICIES * 3 * 4 * 5];
    assert!(write_tabular(&spec).is_ok());

    let dims = |hidden: Vec<usize>| MlpDims {
        inputs: 2,
        hidden,
        policies: 1,
        actions: 1,
        features: 1,
        layout: TrunkLayout::Shared,
    };
    let wide = random_mlp(&dims(vec![MAX_WIDTH + 1]), 1);
    assert_eq!(err(&encode_mlp(&wide).unwrap()), Error::CapacityExceeded(Dim::Width));
    let deep = random_mlp(&dims(vec![2; MAX_HIDDEN_LAYERS + 1]), 1);
    assert_eq!(err(&encode_mlp(&deep).unwrap()), Error::CapacityExceeded(Dim::Layers));
    let mut many_inputs = random_mlp(&dims(vec![2]), 1);
    let q = many_inputs.input_quant[0];
    many_inputs.input_quant = vec![q; 65];
    assert_eq!(err(&encode_mlp(&many_inputs).unwrap()), Error::CapacityExceeded(Dim::Inputs));
}

#[test]
fn rejects_payload_lengths_that_do_not_match_the_dims() {
    let mut spec = tabular_spec();
    spec.psi.pop();
    assert_eq!(err(&encode_tabular(&spec).unwrap()), Error::PayloadLengthMismatch(Array::Psi));

    type Edit = fn(&mut MlpSpec);
    let cases: [(Edit, Array); 6] = [
        (|s| s.heads[1].weights.push(0), Array::HeadWeights),
        (
            |s| {
                s.heads[0].bias.pop();
            },
            Array::HeadBias,
        ),
        (
            |s| {
                s.heads[0].shift.pop();
            },
            Array::HeadShift,
        ),
        (|s| s.trunks[0][1].dense.weights.push(1), Array::TrunkWeights),
        (
            |s| {
                s.trunks[0][0].dense.bias.pop();
            },
            Array::TrunkBias,
        ),
        (|s| s.trunks[0][0].dense.multiplier.push(1 << 30), Array::TrunkMultiplier),
    ];
    for (edit, array) in cases {
        let mut spec = mlp_spec(TrunkLayout::Shared);
        edit(&mut spec);
        assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::PayloadLengthMismatch(array));
    }
    // Per-policy trunks of different widths do not fit the one width list.
    let mut spec = mlp_spec(TrunkLayout::PerPolicy);
    spec.trunks[1].pop();
    assert!(matches!(err(&encode_mlp(&spec).unwrap()), Error::PayloadLengthMismatch(_)));
}

#[test]
fn rejects_bad_quant_params() {
    let mut spec = tabular_spec();
    spec.psi_frac_bits = 16;
    assert_eq!(err(&encode_tabular(&spec).unwrap()), Error::FracBitsOutOfRange);

    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.heads[0].multiplier[3] = (1 << 30) - 1;
    assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::InvalidRequantization);
    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.trunks[0][0].dense.shift[0] = 31;
    assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::InvalidRequantization);
    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.input_quant[2].multiplier = -5;
    assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::InvalidRequantization);
    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.heads[1].bias[0] = (1 << 30) + 1;
    assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::BiasOutOfRange);
    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.trunks[0][1].dense.bias[2] = i32::MIN;
    assert_eq!(err(&encode_mlp(&spec).unwrap()), Error::BiasOutOfRange);
}

#[test]
fn rejects_unknown_trunk_layout() {
    let mut blob = write_mlp(&mlp_spec(TrunkLayout::Shared)).unwrap();
    // Body: four one-byte varint dims, then the layout byte.
    assert_eq!(blob[HEADER_LEN + 4], 0);
    blob[HEADER_LEN + 4] = 2;
    recrc(&mut blob);
    assert_eq!(err(&blob), Error::UnknownTrunkLayout(2));
}

#[test]
fn writer_refuses_what_the_parser_rejects() {
    let mut spec = tabular_spec();
    spec.psi.pop();
    assert_eq!(write_tabular(&spec), Err(Error::PayloadLengthMismatch(Array::Psi)));
}

// ---- corruption -------------------------------------------------------------------------------

fn assert_every_flip_rejected(blob: &[u8]) {
    assert!(Model::from_bytes(blob).is_ok());
    let mut copy = blob.to_vec();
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

#[test]
fn every_byte_flip_bit_flip_and_truncation_is_rejected() {
    assert_every_flip_rejected(&write_tabular(&tabular_spec()).unwrap());
    assert_every_flip_rejected(&write_mlp(&mlp_spec(TrunkLayout::Shared)).unwrap());
    assert_every_flip_rejected(&write_mlp(&mlp_spec(TrunkLayout::PerPolicy)).unwrap());
}

// ---- inference arguments -----------------------------------------------------------------------

#[test]
fn inference_rejects_bad_arguments() {
    let blob = write_tabular(&tabular_spec()).unwrap();
    let tab = Model::from_bytes(&blob).unwrap();
    let task = tab.task(&[1, 2, 3, 4, 5]).unwrap();
    let mut s0 = Scratch::<0>::new();
    let mut out = [0i64; 4];
    assert_eq!(tab.q_values(2, Input::State(0), &task, &mut s0, &mut out), Err(Error::PolicyOutOfRange));
    assert_eq!(tab.q_values(0, Input::State(3), &task, &mut s0, &mut out), Err(Error::StateOutOfRange));
    assert_eq!(tab.gpi(Input::State(u32::MAX), &task, &mut s0), Err(Error::StateOutOfRange));
    assert_eq!(tab.gpi(Input::Observation(&[0; 4]), &task, &mut s0), Err(Error::WrongInputKind));
    assert_eq!(tab.q_values(0, Input::State(0), &task, &mut s0, &mut out[..3]), Err(Error::OutputTooShort));
    let short = Task::new(&[1, 2]).unwrap();
    assert_eq!(tab.gpi(Input::State(0), &short, &mut s0), Err(Error::TaskLengthMismatch));
    assert_eq!(tab.task(&[1, 2]), Err(Error::TaskLengthMismatch));
    let Model::Tabular(t) = tab else { unreachable!() };
    assert_eq!(t.psi(0, 0, 4, &mut [0; 5]), Err(Error::ActionOutOfRange));

    let blob = write_mlp(&mlp_spec(TrunkLayout::Shared)).unwrap();
    let mlp = Model::from_bytes(&blob).unwrap();
    let task = mlp.task(&[100, -200, 300, 0]).unwrap();
    let mut s8 = Scratch::<8>::new();
    let obs = [10i16, 20, 30, 40];
    assert!(mlp.gpi(Input::Observation(&obs), &task, &mut s8).is_ok());
    assert_eq!(mlp.gpi(Input::State(0), &task, &mut s8), Err(Error::WrongInputKind));
    assert_eq!(mlp.gpi(Input::Observation(&obs[..3]), &task, &mut s8), Err(Error::InputLengthMismatch));
    assert_eq!(
        mlp.gpi(Input::Observation(&obs), &task, &mut Scratch::<7>::new()),
        Err(Error::ScratchTooSmall)
    );
    let mut out = [0i64; 3];
    assert_eq!(
        mlp.q_values(2, Input::Observation(&obs), &task, &mut s8, &mut out),
        Err(Error::PolicyOutOfRange)
    );
    assert_eq!(
        mlp.q_values(0, Input::Observation(&obs), &task, &mut s8, &mut out[..2]),
        Err(Error::OutputTooShort)
    );

    assert_eq!(Task::new(&[]), Err(Error::ZeroDimension(Dim::Features)));
    assert_eq!(Task::new(&[0; MAX_FEATURES + 1]), Err(Error::CapacityExceeded(Dim::Features)));
    let mut t = Task::new(&[1, 2, 3]).unwrap();
    assert!(t.set(&[0; MAX_FEATURES + 1]).is_err());
    assert_eq!(t.w(), &[1, 2, 3], "a failed set leaves the task unchanged");
}

/// Scratch width is exactly the documented `max(inputs, widest hidden layer)`.
#[test]
fn scratch_width_is_exact() {
    let blob = write_mlp(&mlp_spec(TrunkLayout::PerPolicy)).unwrap();
    let model = Model::from_bytes(&blob).unwrap();
    let task = model.task(&[1, 1, 1, 1]).unwrap();
    let obs = [0i16; 4];
    assert!(model.gpi(Input::Observation(&obs), &task, &mut Scratch::<8>::new()).is_ok());
    assert!(model.gpi(Input::Observation(&obs), &task, &mut Scratch::<7>::new()).is_err());
    // Two int8 ping-pong buffers and one int16 buffer for the centred input.
    assert_eq!(Scratch::<8>::BYTES, 32);
}

/// int16 heads are read back exactly as written, and a 16-bit head wider than the int32
/// accumulator bound is rejected with its own error, while the same width with int8 heads loads.
#[test]
fn int16_heads_round_trip_and_are_limited_to_128_inputs() {
    use sf_infer::capacity::MAX_WIDE_HEAD_INPUTS;
    use sf_infer::mlp::HeadBits;
    let dims = MlpDims {
        inputs: 3,
        hidden: vec![6],
        policies: 2,
        actions: 2,
        features: 3,
        layout: TrunkLayout::Shared,
    };
    let spec = common::random_mlp_with(&dims, 11, HeadBits::Sixteen);
    let blob = write_mlp(&spec).unwrap();
    assert_eq!(blob[6], ModelKind::Mlp16.code());
    let Model::Mlp(m) = Model::from_bytes(&blob).unwrap() else { panic!("not an MLP") };
    assert_eq!((m.kind(), m.head_bits()), (ModelKind::Mlp16, HeadBits::Sixteen));
    assert!(spec.heads[0].weights.iter().any(|&w| i8::try_from(w).is_err()), "weights use the int16 range");

    let at_limit = MlpDims { hidden: vec![MAX_WIDE_HEAD_INPUTS], ..dims.clone() };
    write_mlp(&common::random_mlp_with(&at_limit, 1, HeadBits::Sixteen)).unwrap();
    let wider = MlpDims { hidden: vec![MAX_WIDE_HEAD_INPUTS + 1], ..dims };
    let blob = sf_infer::writer::encode_mlp(&common::random_mlp_with(&wider, 1, HeadBits::Sixteen)).unwrap();
    assert_eq!(err(&blob), Error::WideHeadTooWide);
    write_mlp(&common::random_mlp_with(&wider, 1, HeadBits::Eight)).unwrap();
}

/// A head weight outside int8 cannot be written into an int8-head blob: it is an error, not a
/// wrapped value.
#[test]
fn int8_heads_refuse_int16_weights() {
    let mut spec = mlp_spec(TrunkLayout::Shared);
    spec.heads[0].weights[0] = 300;
    assert_eq!(write_mlp(&spec).unwrap_err(), Error::Encode);
}

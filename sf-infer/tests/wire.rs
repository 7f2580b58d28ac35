//! The serial protocol: round trips, every rejection path, and the stable error codes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use sf_infer::error::{Array, Dim};
use sf_infer::wire::{decode, encode, DeviceMsg, FrameReader, HostMsg, Push, MAX_FRAME};
use sf_infer::Error;

fn frame_of<T: serde::Serialize>(msg: &T) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME];
    encode(msg, &mut buf).unwrap().to_vec()
}

/// Feeds bytes to a reader and collects what it produced.
fn frames(bytes: &[u8]) -> Vec<Result<Vec<u8>, ()>> {
    let mut r = FrameReader::<MAX_FRAME>::new();
    let mut out = Vec::new();
    for &b in bytes {
        match r.push(b) {
            Push::Pending => {}
            Push::Frame(f) => out.push(Ok(f.to_vec())),
            Push::Overflow => out.push(Err(())),
        }
    }
    out
}

fn host_msgs() -> Vec<HostMsg> {
    vec![
        HostMsg::Ping,
        HostMsg::SetTask { w: heapless::Vec::from_slice(&[4096, 0, -4096, 32767, -32768, 1]).unwrap() },
        HostMsg::SetTask { w: heapless::Vec::from_slice(&[i16::MIN; 32]).unwrap() },
        HostMsg::Observe {
            seq: 1,
            obs: heapless::Vec::from_slice(&[4096, 0, -1, 0, 12000, -12000]).unwrap(),
        },
        HostMsg::Observe { seq: u32::MAX, obs: heapless::Vec::from_slice(&[i16::MAX; 64]).unwrap() },
        HostMsg::SetMode { folded: false },
        HostMsg::GetStats,
    ]
}

#[test]
fn every_message_round_trips_through_a_frame() {
    for msg in host_msgs() {
        let f = frame_of(&msg);
        assert!(f.len() <= MAX_FRAME);
        assert_eq!(f.iter().filter(|&&b| b == 0).count(), 1, "exactly one delimiter, at the end");
        assert_eq!(*f.last().unwrap(), 0);
        let got = frames(&f);
        assert_eq!(got.len(), 1);
        let mut body = got[0].clone().unwrap();
        assert_eq!(decode::<HostMsg>(&mut body).unwrap(), msg);
    }
    let device = [
        DeviceMsg::Ready { kind: 1, policies: 4, actions: 9, features: 12, inputs: 6, blob_crc: 0x985c_3eeb },
        DeviceMsg::Pong,
        DeviceMsg::TaskSet { ticks: 123_456 },
        DeviceMsg::Action { seq: 7, action: 8, policy: 3, q: -(1 << 40), ticks: 9_999_999 },
        DeviceMsg::Error { seq: 0, code: 30 },
        DeviceMsg::Stats { stack_peak_bytes: 1500, frames_ok: 1, frames_bad: 2, decisions: 3 },
    ];
    for msg in device {
        let f = frame_of(&msg);
        let mut body = f[..f.len() - 1].to_vec();
        assert_eq!(decode::<DeviceMsg>(&mut body).unwrap(), msg);
    }
}

#[test]
fn a_known_frame_has_the_documented_bytes() {
    // Ping is variant 0: postcard body [0x00], CRC-32/ISO-HDLC of [0x00] = 0xD202EF8D (LE
    // 8D EF 02 D2), COBS of [00 8D EF 02 D2] = [01 05 8D EF 02 D2], then the delimiter.
    assert_eq!(frame_of(&HostMsg::Ping), vec![0x01, 0x05, 0x8D, 0xEF, 0x02, 0xD2, 0x00]);
}

#[test]
fn every_single_bit_flip_and_truncation_is_rejected() {
    let msg = host_msgs()[3].clone();
    let f = frame_of(&msg);
    let body = &f[..f.len() - 1];
    for i in 0..body.len() {
        for bit in 0..8 {
            let mut b = body.to_vec();
            b[i] ^= 1 << bit;
            if b.contains(&0) {
                continue; // a new delimiter splits the frame: the reader's job, tested below
            }
            assert!(decode::<HostMsg>(&mut b).is_err(), "flip byte {i} bit {bit} accepted");
        }
    }
    for n in 0..body.len() {
        let mut b = body[..n].to_vec();
        assert!(decode::<HostMsg>(&mut b).is_err(), "truncation to {n} accepted");
    }
}

#[test]
fn rejections_have_distinct_errors() {
    let f = frame_of(&HostMsg::Ping);
    let mut bad_crc = f[..f.len() - 1].to_vec();
    bad_crc[2] ^= 0x01;
    assert_eq!(decode::<HostMsg>(&mut bad_crc), Err(Error::FrameCrc));
    // COBS code byte pointing past the end.
    assert_eq!(decode::<HostMsg>(&mut [0x09, 0x01, 0x02]), Err(Error::FrameEncoding));
    // Valid COBS and CRC around an unknown tag (variant 9).
    let mut body = vec![9u8];
    body.extend_from_slice(&sf_infer::blob::CRC32.checksum(&body).to_le_bytes());
    let mut enc = vec![0u8; 16];
    let n = cobs::encode(&body, &mut enc);
    assert_eq!(decode::<HostMsg>(&mut enc[..n]), Err(Error::FrameMalformed));
    // A SetTask with more weights than MAX_FEATURES: postcard length 33, then 33 zeros.
    let mut body = vec![1u8, 33];
    body.extend(std::iter::repeat_n(0u8, 33));
    body.extend_from_slice(&sf_infer::blob::CRC32.checksum(&body).to_le_bytes());
    let mut enc = vec![0u8; 64];
    let n = cobs::encode(&body, &mut enc);
    assert_eq!(decode::<HostMsg>(&mut enc[..n]), Err(Error::FrameMalformed));
    // Output buffer too small to encode.
    assert_eq!(encode(&host_msgs()[4], &mut [0u8; 16]).err(), Some(Error::FrameOverflow));
}

#[test]
fn reader_drops_oversized_frames_and_recovers() {
    let good = frame_of(&HostMsg::Ping);
    let mut stream = vec![0x55u8; MAX_FRAME + 10];
    stream.push(0);
    stream.extend_from_slice(&good);
    stream.extend_from_slice(&[0, 0]); // empty frames are skipped
    stream.extend_from_slice(&good);
    let got = frames(&stream);
    assert_eq!(got.len(), 3);
    assert!(got[0].is_err());
    for g in &got[1..] {
        let mut b = g.clone().unwrap();
        assert_eq!(decode::<HostMsg>(&mut b), Ok(HostMsg::Ping));
    }
}

#[test]
fn error_codes_are_distinct_and_named_after_their_variant() {
    let all = [
        Error::Truncated,
        Error::TrailingBytes,
        Error::BadMagic,
        Error::UnsupportedVersion(9),
        Error::CrcMismatch,
        Error::UnknownModelKind(7),
        Error::ReservedNotZero,
        Error::MalformedMetadata,
        Error::UnusedBodyBytes,
        Error::ZeroDimension(Dim::Actions),
        Error::CapacityExceeded(Dim::Width),
        Error::PayloadLengthMismatch(Array::HeadBias),
        Error::FracBitsOutOfRange,
        Error::InvalidRequantization,
        Error::BiasOutOfRange,
        Error::UnknownTrunkLayout(3),
        Error::PolicyOutOfRange,
        Error::ActionOutOfRange,
        Error::StateOutOfRange,
        Error::WrongInputKind,
        Error::InputLengthMismatch,
        Error::TaskLengthMismatch,
        Error::OutputTooShort,
        Error::ScratchTooSmall,
        Error::FoldBufferTooSmall,
        Error::NoTask,
        Error::FoldMismatch,
        Error::FrameOverflow,
        Error::FrameEncoding,
        Error::FrameCrc,
        Error::FrameMalformed,
        Error::NonFinite,
        Error::Encode,
        Error::WideHeadTooWide,
        Error::WideHeadsUnsupported,
        Error::NoModel,
    ];
    let mut codes: Vec<u8> = all.iter().map(Error::code).collect();
    for e in &all {
        let debug = format!("{e:?}");
        let name = debug.split('(').next().unwrap();
        assert_eq!(Error::code_name(e.code()), name);
    }
    codes.sort();
    codes.dedup();
    assert_eq!(codes.len(), all.len());
    // Codes are 1..=N with no gap: a new variant takes the next number.
    assert_eq!(codes, (1..=all.len() as u8).collect::<Vec<_>>());
    assert_eq!(Error::NoModel.code(), 36);
    assert_eq!(Error::code_name(0), "unknown");
    assert_eq!(Error::code_name(200), "unknown");
}

/// The written-out `Serialize` of both message enums (`sf-infer/src/wire/ser.rs`, there for the
/// no-panic proof at opt-level "s") writes exactly the bytes of postcard's derive: compared on
/// every variant over edge and random field values. The mirror enums are converted by exhaustive
/// matches, so a new variant does not compile until it is mirrored here.
mod written_out_serialize_matches_the_derive {
    use super::*;
    use proptest::prelude::*;

    #[derive(serde::Serialize)]
    enum HostMirror {
        Ping,
        SetTask { w: heapless::Vec<i16, 32> },
        Observe { seq: u32, obs: heapless::Vec<i16, 64> },
        SetMode { folded: bool },
        GetStats,
    }

    #[derive(serde::Serialize)]
    enum DeviceMirror {
        Ready { kind: u8, policies: u8, actions: u8, features: u8, inputs: u8, blob_crc: u32 },
        Pong,
        TaskSet { ticks: u32 },
        Action { seq: u32, action: u8, policy: u8, q: i64, ticks: u32 },
        Error { seq: u32, code: u8 },
        Stats { stack_peak_bytes: u32, frames_ok: u32, frames_bad: u32, decisions: u32 },
    }

    fn host_mirror(m: &HostMsg) -> HostMirror {
        match m.clone() {
            HostMsg::Ping => HostMirror::Ping,
            HostMsg::SetTask { w } => HostMirror::SetTask { w: heapless::Vec::from_slice(&w).unwrap() },
            HostMsg::Observe { seq, obs } => {
                HostMirror::Observe { seq, obs: heapless::Vec::from_slice(&obs).unwrap() }
            }
            HostMsg::SetMode { folded } => HostMirror::SetMode { folded },
            HostMsg::GetStats => HostMirror::GetStats,
        }
    }

    fn device_mirror(m: &DeviceMsg) -> DeviceMirror {
        match *m {
            DeviceMsg::Ready { kind, policies, actions, features, inputs, blob_crc } => {
                DeviceMirror::Ready { kind, policies, actions, features, inputs, blob_crc }
            }
            DeviceMsg::Pong => DeviceMirror::Pong,
            DeviceMsg::TaskSet { ticks } => DeviceMirror::TaskSet { ticks },
            DeviceMsg::Action { seq, action, policy, q, ticks } => {
                DeviceMirror::Action { seq, action, policy, q, ticks }
            }
            DeviceMsg::Error { seq, code } => DeviceMirror::Error { seq, code },
            DeviceMsg::Stats { stack_peak_bytes, frames_ok, frames_bad, decisions } => {
                DeviceMirror::Stats { stack_peak_bytes, frames_ok, frames_bad, decisions }
            }
        }
    }

    fn same_bytes<A: serde::Serialize, B: serde::Serialize>(
        ours: &A,
        derived: &B,
    ) -> Result<(), TestCaseError> {
        let (mut a, mut b) = ([0u8; 512], [0u8; 512]);
        let a = postcard::to_slice(ours, &mut a).unwrap();
        let b = postcard::to_slice(derived, &mut b).unwrap();
        prop_assert_eq!(&*a, &*b);
        Ok(())
    }

    fn int<T: Arbitrary + Copy + 'static>(edges: &'static [T]) -> impl Strategy<Value = T> {
        prop_oneof![proptest::sample::select(edges), any::<T>()]
    }

    fn device_msg() -> impl Strategy<Value = DeviceMsg> {
        const U32: &[u32] =
            &[0, 1, 127, 128, 16_383, 16_384, (1 << 21) - 1, 1 << 21, (1 << 28) - 1, 1 << 28, u32::MAX];
        const I64: &[i64] = &[0, 1, -1, 63, -64, 64, -65, 1 << 40, i64::MAX, i64::MIN, i64::MIN + 1];
        let (u, q, b) = (|| int(U32), || int(I64), || any::<u8>());
        prop_oneof![
            (b(), b(), b(), b(), b(), u()).prop_map(
                |(kind, policies, actions, features, inputs, blob_crc)| {
                    DeviceMsg::Ready { kind, policies, actions, features, inputs, blob_crc }
                }
            ),
            Just(DeviceMsg::Pong),
            u().prop_map(|ticks| DeviceMsg::TaskSet { ticks }),
            (u(), b(), b(), q(), u()).prop_map(|(seq, action, policy, q, ticks)| DeviceMsg::Action {
                seq,
                action,
                policy,
                q,
                ticks
            }),
            (u(), b()).prop_map(|(seq, code)| DeviceMsg::Error { seq, code }),
            (u(), u(), u(), u()).prop_map(|(stack_peak_bytes, frames_ok, frames_bad, decisions)| {
                DeviceMsg::Stats { stack_peak_bytes, frames_ok, frames_bad, decisions }
            }),
        ]
    }

    fn host_msg() -> impl Strategy<Value = HostMsg> {
        const I16: &[i16] = &[0, 1, -1, 63, -64, 64, -65, 8191, -8192, 8192, i16::MAX, i16::MIN];
        let values = |n: usize| proptest::collection::vec(int(I16), 0..=n);
        prop_oneof![
            Just(HostMsg::Ping),
            values(32).prop_map(|w| HostMsg::SetTask { w: heapless::Vec::from_slice(&w).unwrap() }),
            (int(&[0u32, 127, 128, u32::MAX]), values(64)).prop_map(|(seq, obs)| HostMsg::Observe {
                seq,
                obs: heapless::Vec::from_slice(&obs).unwrap()
            }),
            any::<bool>().prop_map(|folded| HostMsg::SetMode { folded }),
            Just(HostMsg::GetStats),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(if cfg!(miri) { 16 } else { 2048 }))]
        #[test]
        fn device_messages(m in device_msg()) {
            same_bytes(&m, &device_mirror(&m))?;
        }

        #[test]
        fn host_messages(m in host_msg()) {
            same_bytes(&m, &host_mirror(&m))?;
        }
    }
}

//! The serial protocol: round trips, every rejection path, and the stable error codes.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use sf_infer::error::{Array, Dim};
use sf_infer::wire::{
    decode, encode, ready_protocol, DeviceMsg, FrameReader, HostMsg, Push, CHUNK_MAX, MAX_FRAME,
    PROTOCOL_VERSION,
};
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
        HostMsg::BeginUpdate { len: 64_904, crc: 0xFFFF_FFFF, seq: u32::MAX },
        HostMsg::Chunk { offset: 0, bytes: heapless::Vec::from_slice(&[0, 1, 0xFF]).unwrap() },
        HostMsg::Chunk { offset: u32::MAX, bytes: heapless::Vec::from_slice(&[0; CHUNK_MAX]).unwrap() },
        HostMsg::Chunk { offset: 7, bytes: heapless::Vec::from_slice(&[0xFF; CHUNK_MAX]).unwrap() },
        HostMsg::Commit,
        HostMsg::Abort,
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
        DeviceMsg::Ready {
            protocol: PROTOCOL_VERSION,
            kind: 1,
            policies: 4,
            actions: 9,
            features: 12,
            inputs: 6,
            blob_crc: 0x985c_3eeb,
            slot_seq: 1,
        },
        DeviceMsg::Pong,
        DeviceMsg::TaskSet { ticks: 123_456 },
        DeviceMsg::Action { seq: 7, action: 8, policy: 3, q: -(1 << 40), ticks: 9_999_999 },
        DeviceMsg::Error { seq: 0, code: 30 },
        DeviceMsg::Stats { stack_peak_bytes: 1500, frames_ok: 1, frames_bad: 2, decisions: 3 },
        DeviceMsg::Ack { offset: u32::MAX },
        DeviceMsg::Committed { slot_seq: 2, blob_crc: 0, task_kept: false },
        DeviceMsg::ContinuousAction {
            seq: 9,
            action: [16384, -16384],
            policy: 2,
            q: 1 << 33,
            eps_argmax: 1,
            ticks: 42,
        },
        DeviceMsg::ContinuousAction {
            seq: u32::MAX,
            action: [i16::MIN, i16::MAX],
            policy: 255,
            q: i64::MIN,
            eps_argmax: i64::MAX,
            ticks: u32::MAX,
        },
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

/// The frames of docs/PROTOCOL.md's update examples, byte for byte. The expected bytes were
/// computed outside Rust (Python's `zlib.crc32` and a hand-written COBS encoder), so they are an
/// independent reference for the varints, the CRC and the framing.
#[test]
fn the_update_messages_have_the_documented_bytes() {
    let hex = |s: &str| s.split(' ').map(|b| u8::from_str_radix(b, 16).unwrap()).collect::<Vec<u8>>();
    let host = [
        (
            HostMsg::BeginUpdate { len: 300, crc: 0x1234_5678, seq: 2 },
            "0E 05 AC 02 F8 AC D1 91 01 02 BE 07 D9 1F 00",
        ),
        (
            HostMsg::Chunk { offset: 240, bytes: heapless::Vec::from_slice(&[0, 1, 2]).unwrap() },
            "05 06 F0 01 03 07 01 02 6E 25 EE 33 00",
        ),
        (HostMsg::Commit, "06 07 2E 7A 66 4C 00"),
        (HostMsg::Abort, "06 08 BF 67 D9 DC 00"),
    ];
    for (msg, bytes) in host {
        assert_eq!(frame_of(&msg), hex(bytes), "{msg:?}");
    }
    let device = [
        (DeviceMsg::Ack { offset: 240 }, "08 06 F0 01 8B 74 77 98 00"),
        (
            DeviceMsg::Committed { slot_seq: 2, blob_crc: 0xDEAD_BEEF, task_kept: true },
            "0D 07 02 EF FD B6 F5 0D 01 44 14 71 E6 00",
        ),
        (
            DeviceMsg::Ready {
                protocol: 2,
                kind: 1,
                policies: 4,
                actions: 9,
                features: 12,
                inputs: 6,
                blob_crc: 0x985c_3eeb,
                slot_seq: 1,
            },
            "01 11 02 01 04 09 0C 06 EB FD F0 C2 09 01 72 91 59 CD 00",
        ),
    ];
    for (msg, bytes) in device {
        assert_eq!(frame_of(&msg), hex(bytes), "{msg:?}");
    }
    // The largest chunk fits the frame buffer with its worst-case offset.
    let big =
        HostMsg::Chunk { offset: u32::MAX, bytes: heapless::Vec::from_slice(&[0xFF; CHUNK_MAX]).unwrap() };
    assert!(frame_of(&big).len() <= MAX_FRAME);
    let over = [0u8; CHUNK_MAX + 1];
    assert!(heapless::Vec::<u8, CHUNK_MAX>::from_slice(&over).is_err());
}

/// A host reads the device's protocol version from `Ready`, whichever version sent it: a
/// version-1 `Ready` (no version field; kind 2 would look like version 2 if read naively) is
/// told apart by its layout, and a later version by its first field.
#[test]
fn the_protocol_version_is_read_from_any_ready() {
    #[derive(serde::Serialize)]
    enum V1 {
        Ready { kind: u8, policies: u8, actions: u8, features: u8, inputs: u8, blob_crc: u32 },
    }
    #[derive(serde::Serialize)]
    enum V3 {
        Ready { protocol: u16, fields: [u8; 3] },
    }
    let strip = |mut f: Vec<u8>| {
        f.pop();
        f
    };
    for kind in [0, 1, 2] {
        let v1 = V1::Ready { kind, policies: 4, actions: 9, features: 12, inputs: 6, blob_crc: 0x985c_3eeb };
        assert_eq!(ready_protocol(&mut strip(frame_of(&v1))), Some(1), "v1 Ready of kind {kind}");
    }
    let v2 = DeviceMsg::Ready {
        protocol: PROTOCOL_VERSION,
        kind: 2,
        policies: 4,
        actions: 9,
        features: 12,
        inputs: 6,
        blob_crc: 7,
        slot_seq: 0,
    };
    assert_eq!(ready_protocol(&mut strip(frame_of(&v2))), Some(PROTOCOL_VERSION));
    assert_eq!(PROTOCOL_VERSION, 3, "version 3 added ContinuousAction");
    let v3 = V3::Ready { protocol: 300, fields: [1, 2, 3] };
    assert_eq!(ready_protocol(&mut strip(frame_of(&v3))), Some(300));
    assert_eq!(ready_protocol(&mut strip(frame_of(&DeviceMsg::Pong))), None);
    let mut bad = strip(frame_of(&v2));
    bad[3] ^= 1;
    assert_eq!(ready_protocol(&mut bad), None, "a frame with a bad CRC");
    // A v1 host's decoder (the v1 layout) refuses a v2 Ready: trailing bytes, never a misread.
    #[derive(serde::Deserialize, Debug)]
    #[allow(dead_code)]
    enum V1In {
        Ready { kind: u8, policies: u8, actions: u8, features: u8, inputs: u8, blob_crc: u32 },
    }
    assert_eq!(decode::<V1In>(&mut strip(frame_of(&v2))).err(), Some(Error::FrameMalformed));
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
        Error::UpdateNotStarted,
        Error::UpdateOutOfOrder,
        Error::UpdateTooLarge,
        Error::UpdateOverflow,
        Error::UpdateIncomplete,
        Error::UpdateTimeout,
        Error::UpdateStale,
        Error::FlashError,
        Error::UpdateUnsupported,
        Error::UniversalUnsupported,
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
    assert_eq!(Error::UpdateUnsupported.code(), 45);
    assert_eq!(Error::UniversalUnsupported.code(), 46);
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
        BeginUpdate { len: u32, crc: u32, seq: u32 },
        Chunk { offset: u32, bytes: heapless::Vec<u8, 128> },
        Commit,
        Abort,
    }

    #[derive(serde::Serialize)]
    enum DeviceMirror {
        Ready {
            protocol: u16,
            kind: u8,
            policies: u8,
            actions: u8,
            features: u8,
            inputs: u8,
            blob_crc: u32,
            slot_seq: u32,
        },
        Pong,
        TaskSet {
            ticks: u32,
        },
        Action {
            seq: u32,
            action: u8,
            policy: u8,
            q: i64,
            ticks: u32,
        },
        Error {
            seq: u32,
            code: u8,
        },
        Stats {
            stack_peak_bytes: u32,
            frames_ok: u32,
            frames_bad: u32,
            decisions: u32,
        },
        Ack {
            offset: u32,
        },
        Committed {
            slot_seq: u32,
            blob_crc: u32,
            task_kept: bool,
        },
        ContinuousAction {
            seq: u32,
            action: [i16; 2],
            policy: u8,
            q: i64,
            eps_argmax: i64,
            ticks: u32,
        },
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
            HostMsg::BeginUpdate { len, crc, seq } => HostMirror::BeginUpdate { len, crc, seq },
            HostMsg::Chunk { offset, bytes } => {
                HostMirror::Chunk { offset, bytes: heapless::Vec::from_slice(&bytes).unwrap() }
            }
            HostMsg::Commit => HostMirror::Commit,
            HostMsg::Abort => HostMirror::Abort,
        }
    }

    fn device_mirror(m: &DeviceMsg) -> DeviceMirror {
        match *m {
            DeviceMsg::Ready { protocol, kind, policies, actions, features, inputs, blob_crc, slot_seq } => {
                DeviceMirror::Ready {
                    protocol,
                    kind,
                    policies,
                    actions,
                    features,
                    inputs,
                    blob_crc,
                    slot_seq,
                }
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
            DeviceMsg::Ack { offset } => DeviceMirror::Ack { offset },
            DeviceMsg::Committed { slot_seq, blob_crc, task_kept } => {
                DeviceMirror::Committed { slot_seq, blob_crc, task_kept }
            }
            DeviceMsg::ContinuousAction { seq, action, policy, q, eps_argmax, ticks } => {
                DeviceMirror::ContinuousAction { seq, action, policy, q, eps_argmax, ticks }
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
        const U16: &[u16] = &[0, 1, 2, 127, 128, 16_383, 16_384, u16::MAX];
        let (u, q, b) = (|| int(U32), || int(I64), || any::<u8>());
        prop_oneof![
            (int(U16), (b(), b(), b(), b(), b()), u(), u()).prop_map(
                |(protocol, (kind, policies, actions, features, inputs), blob_crc, slot_seq)| {
                    DeviceMsg::Ready {
                        protocol,
                        kind,
                        policies,
                        actions,
                        features,
                        inputs,
                        blob_crc,
                        slot_seq,
                    }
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
            u().prop_map(|offset| DeviceMsg::Ack { offset }),
            (u(), u(), any::<bool>()).prop_map(|(slot_seq, blob_crc, task_kept)| DeviceMsg::Committed {
                slot_seq,
                blob_crc,
                task_kept
            }),
            (u(), any::<[i16; 2]>(), b(), q(), q(), u()).prop_map(
                |(seq, action, policy, q, eps_argmax, ticks)| {
                    DeviceMsg::ContinuousAction { seq, action, policy, q, eps_argmax, ticks }
                }
            ),
        ]
    }

    fn host_msg() -> impl Strategy<Value = HostMsg> {
        const I16: &[i16] = &[0, 1, -1, 63, -64, 64, -65, 8191, -8192, 8192, i16::MAX, i16::MIN];
        const U32: &[u32] = &[0, 1, 127, 128, 16_383, 16_384, 1 << 28, u32::MAX];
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
            (int(U32), int(U32), int(U32)).prop_map(|(len, crc, seq)| HostMsg::BeginUpdate { len, crc, seq }),
            (int(U32), proptest::collection::vec(any::<u8>(), 0..=CHUNK_MAX)).prop_map(|(offset, bytes)| {
                HostMsg::Chunk { offset, bytes: heapless::Vec::from_slice(&bytes).unwrap() }
            }),
            Just(HostMsg::Commit),
            Just(HostMsg::Abort),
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

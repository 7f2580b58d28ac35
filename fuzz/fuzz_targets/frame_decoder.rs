//! The serial frame path on arbitrary bytes: `FrameReader::push` and `wire::decode` must never
//! panic, and must agree exactly with a reference built from the `cobs` and postcard crates
//! (the implementation sf-infer used before it got its own panic-free COBS code). Every
//! message that decodes must re-encode to the reference's bytes and decode back to itself.
//! Then the same bytes drive `wire::encode` of arbitrary messages into buffers of arbitrary
//! size, compared byte for byte with postcard's `CrcModifier<Cobs<Slice>>` flavor.
//!
//! Seeds: frames of every message kind written by `examples/seed_corpus.rs`, alone, as a
//! stream, and with bit flips.
#![no_main]

use arbitrary::{Arbitrary, Unstructured};
use libfuzzer_sys::fuzz_target;
use postcard::ser_flavors::{crc::CrcModifier, Cobs, Slice};
use serde::{de::DeserializeOwned, Serialize};
use sf_infer::blob::CRC32;
use sf_infer::wire::{decode, encode, DeviceMsg, FrameReader, HostMsg, Push, MAX_FRAME};
use sf_infer::Error;

/// `wire::decode` as it was written on the `cobs` crate.
fn reference_decode<T: DeserializeOwned>(frame: &mut [u8]) -> Result<T, Error> {
    let n = cobs::decode_in_place(frame).map_err(|_| Error::FrameEncoding)?;
    let data = frame.get(..n).ok_or(Error::FrameEncoding)?;
    let split = n.checked_sub(4).ok_or(Error::FrameCrc)?;
    let (body, crc) = data.split_at(split);
    if CRC32.checksum(body) != u32::from_le_bytes(crc.try_into().unwrap()) {
        return Err(Error::FrameCrc);
    }
    match postcard::take_from_bytes::<T>(body) {
        Ok((msg, [])) => Ok(msg),
        _ => Err(Error::FrameMalformed),
    }
}

/// `wire::encode` as it was written on postcard's flavors.
fn reference_encode<T: Serialize>(msg: &T, buf: &mut [u8]) -> Result<Vec<u8>, Error> {
    let cobs = Cobs::try_new(Slice::new(buf)).map_err(|_| Error::FrameOverflow)?;
    postcard::serialize_with_flavor(msg, CrcModifier::new(cobs, CRC32.digest()))
        .map(|f: &mut [u8]| f.to_vec())
        .map_err(|_| Error::FrameOverflow)
}

fn check_encode<T: Serialize + DeserializeOwned + PartialEq + core::fmt::Debug>(msg: &T, len: usize) {
    let mut buf = vec![0u8; len];
    let mut ref_buf = vec![0u8; len];
    let ours = encode(msg, &mut buf).map(|f| f.to_vec());
    let reference = reference_encode(msg, &mut ref_buf);
    assert_eq!(ours, reference, "encode differs from postcard's flavors for {msg:?} into {len} bytes");
    if let Ok(frame) = ours {
        assert_eq!(frame.iter().filter(|&&b| b == 0).count(), 1);
        assert_eq!(frame.last(), Some(&0));
        let mut body = frame[..frame.len() - 1].to_vec();
        assert_eq!(decode::<T>(&mut body).as_ref(), Ok(msg));
    }
}

fn check_frame(frame: &[u8]) {
    let host = decode::<HostMsg>(&mut frame.to_vec());
    assert_eq!(
        host,
        reference_decode::<HostMsg>(&mut frame.to_vec()),
        "HostMsg decode differs on {frame:02x?}"
    );
    let device = decode::<DeviceMsg>(&mut frame.to_vec());
    assert_eq!(
        device,
        reference_decode::<DeviceMsg>(&mut frame.to_vec()),
        "DeviceMsg decode differs on {frame:02x?}"
    );
    if let Ok(msg) = host {
        check_encode(&msg, MAX_FRAME.max(frame.len() + 2));
    }
    if let Ok(msg) = device {
        check_encode(&msg, MAX_FRAME.max(frame.len() + 2));
    }
}

fn vec_of<const N: usize>(u: &mut Unstructured<'_>) -> arbitrary::Result<heapless::Vec<i16, N>> {
    let len = u.int_in_range(0..=N)?;
    let mut v = heapless::Vec::new();
    for _ in 0..len {
        let _ = v.push(u.arbitrary()?);
    }
    Ok(v)
}

fn bytes_of<const N: usize>(u: &mut Unstructured<'_>) -> arbitrary::Result<heapless::Vec<u8, N>> {
    let len = u.int_in_range(0..=N)?;
    let mut v = heapless::Vec::new();
    for _ in 0..len {
        let _ = v.push(u.arbitrary()?);
    }
    Ok(v)
}

fn host_msg(u: &mut Unstructured<'_>) -> arbitrary::Result<HostMsg> {
    Ok(match u.int_in_range(0u8..=8)? {
        0 => HostMsg::Ping,
        1 => HostMsg::SetTask { w: vec_of(u)? },
        2 => HostMsg::Observe { seq: u.arbitrary()?, obs: vec_of(u)? },
        3 => HostMsg::SetMode { folded: u.arbitrary()? },
        4 => HostMsg::GetStats,
        5 => HostMsg::BeginUpdate { len: u.arbitrary()?, crc: u.arbitrary()?, seq: u.arbitrary()? },
        6 => HostMsg::Chunk { offset: u.arbitrary()?, bytes: bytes_of(u)? },
        7 => HostMsg::Commit,
        _ => HostMsg::Abort,
    })
}

fn device_msg(u: &mut Unstructured<'_>) -> arbitrary::Result<DeviceMsg> {
    Ok(match u.int_in_range(0u8..=7)? {
        0 => DeviceMsg::Ready {
            protocol: u.arbitrary()?,
            kind: u.arbitrary()?,
            policies: u.arbitrary()?,
            actions: u.arbitrary()?,
            features: u.arbitrary()?,
            inputs: u.arbitrary()?,
            blob_crc: u.arbitrary()?,
            slot_seq: u.arbitrary()?,
        },
        1 => DeviceMsg::Pong,
        2 => DeviceMsg::TaskSet { ticks: u.arbitrary()? },
        3 => DeviceMsg::Action {
            seq: u.arbitrary()?,
            action: u.arbitrary()?,
            policy: u.arbitrary()?,
            q: u.arbitrary()?,
            ticks: u.arbitrary()?,
        },
        4 => DeviceMsg::Error { seq: u.arbitrary()?, code: u.arbitrary()? },
        6 => DeviceMsg::Ack { offset: u.arbitrary()? },
        7 => DeviceMsg::Committed {
            slot_seq: u.arbitrary()?,
            blob_crc: u.arbitrary()?,
            task_kept: u.arbitrary()?,
        },
        _ => DeviceMsg::Stats {
            stack_peak_bytes: u.arbitrary()?,
            frames_ok: u.arbitrary()?,
            frames_bad: u.arbitrary()?,
            decisions: u.arbitrary()?,
        },
    })
}

fn encode_arbitrary(u: &mut Unstructured<'_>) -> arbitrary::Result<()> {
    while !u.is_empty() {
        let len = usize::arbitrary(u)? % (MAX_FRAME + 8);
        if bool::arbitrary(u)? {
            check_encode(&host_msg(u)?, len);
        } else {
            check_encode(&device_msg(u)?, len);
        }
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    // As the firmware reads a UART: byte by byte into a reader of the device's size.
    let mut reader = FrameReader::<MAX_FRAME>::new();
    let mut frames = 0usize;
    for &b in data {
        match reader.push(b) {
            Push::Frame(f) => {
                assert!(!f.is_empty() && f.len() <= MAX_FRAME && !f.contains(&0));
                frames += 1;
                check_frame(f);
            }
            Push::Overflow | Push::Pending => {}
        }
    }
    assert!(frames <= data.iter().filter(|&&b| b == 0).count());
    // The whole input as one frame, zeros included (decode stops at the first one).
    check_frame(data);
    let _ = encode_arbitrary(&mut Unstructured::new(data));
});

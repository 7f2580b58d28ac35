//! `Serialize` for the two message enums, written out so that encoding has no panic path at the
//! firmware's opt-level "s".
//!
//! postcard writes every `u16`/`u32`/`u64` (and an enum's variant index) through its varint
//! writer, which indexes a 5- or 10-byte array in a loop whose bound LLVM proves at opt-level 3
//! but not at "s": those were the only panic sites the link-time proof (`scripts/no-panic.sh`)
//! found at the setting the firmware ships. Here each varint is computed by [`Leb128`], whose loop
//! walks a fixed array, and handed to postcard as a tuple of raw bytes (a tuple has no length
//! prefix and a `u8` is one raw byte), so the frame holds exactly the bytes the derive writes:
//! `tests/wire.rs` compares the two encoders on every variant. The variant index is written as a
//! `u8`, which is its varint while there are fewer than 128 variants.
//!
//! Decoding stays postcard's derive.

use serde::ser::{SerializeTuple, Serializer};
use serde::Serialize;

use super::{DeviceMsg, HostMsg};

/// An unsigned integer in postcard's varint encoding: 7 bits a byte, low first, high bit set on
/// every byte but the last.
struct Leb128(u64);

impl Leb128 {
    /// A signed value, zig-zag mapped as postcard maps it (`0, −1, 1, −2, …` → `0, 1, 2, 3, …`).
    fn signed(v: i64) -> Leb128 {
        Leb128(((v << 1) ^ (v >> 63)) as u64)
    }
}

impl Serialize for Leb128 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut bytes = [0u8; 10];
        let mut len = 0;
        let mut v = self.0;
        for b in bytes.iter_mut() {
            len += 1;
            if v < 0x80 {
                *b = v as u8;
                break;
            }
            *b = (v as u8) | 0x80;
            v >>= 7;
        }
        let mut t = s.serialize_tuple(len)?;
        for b in bytes.iter().take(len) {
            t.serialize_element(b)?;
        }
        t.end()
    }
}

/// The fields of one message, in order, as a tuple (postcard writes a struct's fields back to
/// back, exactly like a tuple's elements).
struct Fields<T: SerializeTuple>(T);

impl<T: SerializeTuple> Fields<T> {
    fn u8(&mut self, v: u8) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&v)?;
        Ok(self)
    }
    fn u32(&mut self, v: u32) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&Leb128(u64::from(v)))?;
        Ok(self)
    }
    fn i64(&mut self, v: i64) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&Leb128::signed(v))?;
        Ok(self)
    }
    fn u16(&mut self, v: u16) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&Leb128(u64::from(v)))?;
        Ok(self)
    }
    fn bool(&mut self, v: bool) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&v)?;
        Ok(self)
    }
    /// A sequence of bytes: its length as a varint, then the bytes as they are.
    fn bytes(&mut self, v: &[u8]) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&Leb128(v.len() as u64))?;
        for x in v {
            self.0.serialize_element(x)?;
        }
        Ok(self)
    }
    /// A sequence of `i16`: its length as a varint, then each value zig-zag varint encoded.
    fn i16s(&mut self, v: &[i16]) -> Result<&mut Self, T::Error> {
        self.0.serialize_element(&Leb128(v.len() as u64))?;
        for &x in v {
            self.0.serialize_element(&Leb128::signed(i64::from(x)))?;
        }
        Ok(self)
    }
}

/// Starts a message: the variant index, then the caller's fields.
fn message<S: Serializer>(s: S, variant: u8) -> Result<Fields<S::SerializeTuple>, S::Error> {
    let mut f = Fields(s.serialize_tuple(0)?);
    f.u8(variant)?;
    Ok(f)
}

impl Serialize for HostMsg {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let f = match self {
            HostMsg::Ping => message(s, 0)?,
            HostMsg::SetTask { w } => {
                let mut f = message(s, 1)?;
                f.i16s(w)?;
                f
            }
            HostMsg::Observe { seq, obs } => {
                let mut f = message(s, 2)?;
                f.u32(*seq)?.i16s(obs)?;
                f
            }
            HostMsg::SetMode { folded } => {
                let mut f = message(s, 3)?;
                f.bool(*folded)?;
                f
            }
            HostMsg::GetStats => message(s, 4)?,
            HostMsg::BeginUpdate { len, crc, seq } => {
                let mut f = message(s, 5)?;
                f.u32(*len)?.u32(*crc)?.u32(*seq)?;
                f
            }
            HostMsg::Chunk { offset, bytes } => {
                let mut f = message(s, 6)?;
                f.u32(*offset)?.bytes(bytes)?;
                f
            }
            HostMsg::Commit => message(s, 7)?,
            HostMsg::Abort => message(s, 8)?,
        };
        f.0.end()
    }
}

impl Serialize for DeviceMsg {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let f = match self {
            DeviceMsg::Ready { protocol, kind, policies, actions, features, inputs, blob_crc, slot_seq } => {
                let mut f = message(s, 0)?;
                f.u16(*protocol)?.u8(*kind)?.u8(*policies)?.u8(*actions)?.u8(*features)?.u8(*inputs)?;
                f.u32(*blob_crc)?.u32(*slot_seq)?;
                f
            }
            DeviceMsg::Pong => message(s, 1)?,
            DeviceMsg::TaskSet { ticks } => {
                let mut f = message(s, 2)?;
                f.u32(*ticks)?;
                f
            }
            DeviceMsg::Action { seq, action, policy, q, ticks } => {
                let mut f = message(s, 3)?;
                f.u32(*seq)?.u8(*action)?.u8(*policy)?.i64(*q)?.u32(*ticks)?;
                f
            }
            DeviceMsg::Error { seq, code } => {
                let mut f = message(s, 4)?;
                f.u32(*seq)?.u8(*code)?;
                f
            }
            DeviceMsg::Stats { stack_peak_bytes, frames_ok, frames_bad, decisions } => {
                let mut f = message(s, 5)?;
                f.u32(*stack_peak_bytes)?.u32(*frames_ok)?.u32(*frames_bad)?.u32(*decisions)?;
                f
            }
            DeviceMsg::Ack { offset } => {
                let mut f = message(s, 6)?;
                f.u32(*offset)?;
                f
            }
            DeviceMsg::Committed { slot_seq, blob_crc, task_kept } => {
                let mut f = message(s, 7)?;
                f.u32(*slot_seq)?.u32(*blob_crc)?.bool(*task_kept)?;
                f
            }
            DeviceMsg::ContinuousAction { seq, action: [x, y], policy, q, eps_argmax, ticks } => {
                // An array is a tuple to postcard: no length, each i16 a zig-zag varint.
                let mut f = message(s, 8)?;
                f.u32(*seq)?.i64(i64::from(*x))?.i64(i64::from(*y))?.u8(*policy)?;
                f.i64(*q)?.i64(*eps_argmax)?.u32(*ticks)?;
                f
            }
        };
        f.0.end()
    }
}

//! Signed slots: the Ed25519 signature trailer after a slot's blob, and its check against the
//! firmware's keyring (`docs/PARTITION.md`, "Signed slots").
//!
//! ```text
//! slot = header (32 B) ‖ blob (len B) ‖ trailer (116 B) ‖ unused
//! trailer = "SG" ‖ u16 116 ‖ TLV version (u32) ‖ TLV key (32 B) ‖ TLV ed25519 (64 B)
//! signed message = "SFSIGv1\0" ‖ version (u32) ‖ len (u32) ‖ SHA-512(blob)   (80 B)
//! ```
//!
//! The signature covers the blob through its SHA-512, as MCUboot signs an image's hash, so the
//! device hashes the blob in place in flash and verifies a short message: no copy of the blob
//! in RAM, and any Ed25519 implementation can verify it. The model version is signed with it,
//! so an old signed model cannot be presented as a newer one ([`Error::VersionRollback`]).
//! The blob itself is unchanged: a reader that knows nothing of signatures still reads it.

use crate::{Error, Result};

/// An Ed25519 public key, as RFC 8032 encodes it.
pub type PublicKey = [u8; 32];

/// An Ed25519 signature, `R ‖ S` as RFC 8032 encodes it.
pub type Signature = [u8; 64];

/// The trailer's first two bytes, `53 47` (`"SG"`).
pub const TRAILER_MAGIC: [u8; 2] = *b"SG";
/// Bytes of a trailer: the 4-byte info header and three TLVs of 4 + 4, 4 + 32 and 4 + 64 bytes.
pub const TRAILER_LEN: usize = 116;
/// TLV type of the model version (a `u32`).
pub const TLV_VERSION: u16 = 0x0001;
/// TLV type of the signer's public key (32 bytes): it names the keyring entry to verify with.
pub const TLV_KEY: u16 = 0x0002;
/// TLV type of the Ed25519 signature (64 bytes); MCUboot's `IMAGE_TLV_ED25519` has the same.
pub const TLV_ED25519: u16 = 0x0024;
/// The first bytes of the signed message: they keep a signature made for another purpose
/// with the same key from passing for a model's.
pub const DOMAIN: [u8; 8] = *b"SFSIGv1\0";
/// Bytes of the signed message (`message`, feature `signature`).
pub const MESSAGE_LEN: usize = 80;

/// What a trailer holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Trailer {
    /// The model version: an update whose version is below the serving model's is refused.
    pub version: u32,
    /// The key the signature claims: it must be one of the firmware's keys.
    pub key: PublicKey,
    /// The signature of `message` (feature `signature`) for this version and the blob.
    pub signature: Signature,
}

/// The TLVs of a trailer in their one order: (offset of the TLV, type, value length).
const TLVS: [(usize, u16, usize); 3] = [(4, TLV_VERSION, 4), (12, TLV_KEY, 32), (48, TLV_ED25519, 64)];

fn u16_at(b: &[u8], o: usize) -> Option<u16> {
    match b.get(o..o.checked_add(2)?) {
        Some(&[x, y]) => Some(u16::from_le_bytes([x, y])),
        _ => None,
    }
}

/// Copies `N` bytes at `o`, or `None` past the end.
fn array_at<const N: usize>(b: &[u8], o: usize) -> Option<[u8; N]> {
    let mut out = [0u8; N];
    out.copy_from_slice(b.get(o..o.checked_add(N)?)?);
    Some(out)
}

impl Trailer {
    /// The trailer at the start of `bytes` (the slot's bytes after the blob, which may go on
    /// after the trailer): without the magic the blob is unsigned — [`Error::Unsigned`]
    /// (erased flash reads `FF FF`); a magic with another total length, another TLV type or
    /// length, or fewer bytes than a trailer — [`Error::MalformedSignature`].
    pub fn parse(bytes: &[u8]) -> Result<Trailer> {
        if bytes.get(..2) != Some(&TRAILER_MAGIC[..]) {
            return Err(Error::Unsigned);
        }
        let t = bytes.get(..TRAILER_LEN).ok_or(Error::MalformedSignature)?;
        if u16_at(t, 2) != Some(TRAILER_LEN as u16) {
            return Err(Error::MalformedSignature);
        }
        for (at, kind, len) in TLVS {
            if u16_at(t, at) != Some(kind) || u16_at(t, at + 2) != Some(len as u16) {
                return Err(Error::MalformedSignature);
            }
        }
        let fields = (array_at::<4>(t, 8), array_at::<32>(t, 16), array_at::<64>(t, 52));
        let (Some(version), Some(key), Some(signature)) = fields else {
            return Err(Error::MalformedSignature);
        };
        Ok(Trailer { version: u32::from_le_bytes(version), key, signature })
    }

    /// The trailer's bytes.
    pub fn emit(&self) -> [u8; TRAILER_LEN] {
        let mut t = [0u8; TRAILER_LEN];
        let mut put = |at: usize, bytes: &[u8]| {
            for (dst, src) in t.iter_mut().skip(at).zip(bytes) {
                *dst = *src;
            }
        };
        put(0, &TRAILER_MAGIC);
        put(2, &(TRAILER_LEN as u16).to_le_bytes());
        for (at, kind, len) in TLVS {
            put(at, &kind.to_le_bytes());
            put(at + 2, &(len as u16).to_le_bytes());
        }
        put(8, &self.version.to_le_bytes());
        put(16, &self.key);
        put(52, &self.signature);
        t
    }

    /// Checks this trailer for `blob` against the firmware's `keys`: its key must be one of
    /// them — [`Error::UntrustedKey`] — and its signature must verify —
    /// [`Error::SignatureInvalid`] (a forged signature, a flipped bit in it, or a blob or
    /// version other than the ones signed).
    /// Without feature `signature` this build cannot verify: [`Error::SignatureUnsupported`].
    pub fn check(&self, blob: &[u8], keys: &[PublicKey]) -> Result<()> {
        if !keys.contains(&self.key) {
            return Err(Error::UntrustedKey);
        }
        #[cfg(feature = "signature")]
        return verify(&self.key, &message(self.version, blob), &self.signature);
        #[cfg(not(feature = "signature"))]
        {
            let _ = blob;
            Err(Error::SignatureUnsupported)
        }
    }
}

/// The message a trailer signs (feature `signature`): [`DOMAIN`], the version and the blob's length (little-endian
/// `u32`s), and the SHA-512 of the blob.
#[cfg(feature = "signature")]
#[cfg_attr(docsrs, doc(cfg(feature = "signature")))]
pub fn message(version: u32, blob: &[u8]) -> [u8; MESSAGE_LEN] {
    use ed25519_compact::sha512::Hash;
    let mut m = [0u8; MESSAGE_LEN];
    let len = u32::try_from(blob.len()).unwrap_or(u32::MAX);
    let parts: [&[u8]; 4] = [&DOMAIN, &version.to_le_bytes(), &len.to_le_bytes(), &Hash::hash(blob)];
    for (dst, src) in m.iter_mut().zip(parts.into_iter().flatten()) {
        *dst = *src;
    }
    m
}

/// RFC 8032 Ed25519 verification of `signature` over `msg` with `key`, refusing a
/// non-canonical `S` (RFC 8032, 5.1.7: it would make a second valid signature of the same
/// message) and a key or `R` that is not a point: [`Error::SignatureInvalid`].
#[cfg(feature = "signature")]
#[cfg_attr(docsrs, doc(cfg(feature = "signature")))]
pub fn verify(key: &PublicKey, msg: &[u8], signature: &Signature) -> Result<()> {
    let mut state = begin_verify(key, signature)?;
    state.absorb(msg);
    end_verify(&state)
}

// Verification in two frames, neither inlined: decoding the key and `R` (about 2.5 KiB of stack
// on the M0) and the double scalar multiplication (about 3 KiB) then take the same stack
// in turn, where one frame holding both would need their sum under the serving firmware's.

/// Decodes the key and `R`, and checks that `S` is canonical.
#[cfg(feature = "signature")]
#[inline(never)]
fn begin_verify(key: &PublicKey, signature: &Signature) -> Result<ed25519_compact::VerifyingState> {
    let key = ed25519_compact::PublicKey::new(*key);
    key.verify_incremental(&ed25519_compact::Signature::new(*signature)).map_err(|_| Error::SignatureInvalid)
}

/// The verification equation, on the message absorbed.
#[cfg(feature = "signature")]
#[inline(never)]
fn end_verify(state: &ed25519_compact::VerifyingState) -> Result<()> {
    state.verify().map_err(|_| Error::SignatureInvalid)
}

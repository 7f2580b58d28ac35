//! The blob parser on arbitrary bytes: `Model::from_bytes` must never panic, and a model it
//! accepts must answer every call (see `sf_infer_fuzz::check_model`).
//!
//! Each input is parsed twice: as is (the container checks: magic, version, length, CRC), and
//! with its declared length and CRC repaired, so that mutations reach the postcard metadata
//! and the validation of dims, capacities, array lengths and quantization parameters behind
//! the CRC. Seeds: the shipped blobs and a few written by `examples/seed_corpus.rs`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sf_infer::blob::{BlobView, CRC32, CRC_LEN, HEADER_LEN};
use sf_infer::Model;
use sf_infer_fuzz::check_model;

fn parse(bytes: &[u8]) {
    let view = BlobView::new_checked(bytes);
    let Ok(model) = Model::from_bytes(bytes) else { return };
    // A model implies a valid container, and the view agrees with it.
    let view = view.expect("from_bytes accepted a blob whose container is invalid");
    assert_eq!(view.len(), bytes.len());
    assert_eq!(view.kind(), model.kind());
    // Weights, observation and state for the calls: taken from the blob's own tail.
    let tail: Vec<i16> =
        bytes.rchunks(2).take(96).map(|c| i16::from_le_bytes([c[0], *c.get(1).unwrap_or(&0)])).collect();
    let (w, obs) = tail.split_at(tail.len().min(32));
    check_model(&model, w, obs, u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]));
}

fuzz_target!(|data: &[u8]| {
    parse(data);
    if data.len() >= HEADER_LEN + CRC_LEN {
        let mut fixed = data.to_vec();
        let n = fixed.len();
        fixed[8..12].copy_from_slice(&(n as u32).to_le_bytes());
        let crc = CRC32.checksum(&fixed[..n - CRC_LEN]);
        fixed[n - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
        parse(&fixed);
    }
});

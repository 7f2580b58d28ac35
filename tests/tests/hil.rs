//! The main end-to-end test: the rapier2d reacher on the host drives the firmware in QEMU over
//! its UART, and every decision, the golden vectors and every return must equal `sf-infer` on
//! the host, bit for bit. Also: fault injection mid-episode, a corrupt blob at boot, and the
//! committed flash/RAM budgets.
//!
//! Needs `qemu-system-arm` (the README's test command installs it) and the thumb targets.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use sf_infer::wire::{DeviceMsg, HostMsg};
use sf_train::hil::link::{Incoming, Link};
use sf_train::hil::{build_firmware, run, Board, Fault, HilOptions, HilReport};
use sf_train::quant::golden::Golden;

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn options(board: Board, elf: PathBuf, faults: Vec<Fault>) -> HilOptions {
    let golden: Golden =
        serde_json::from_str(&std::fs::read_to_string(repo("models/reacher.golden.json")).unwrap()).unwrap();
    HilOptions {
        board,
        elf,
        blob: std::fs::read(repo("models/reacher.sfb")).unwrap(),
        reacher: Default::default(),
        tasks: sf_train::quant::test_tasks(),
        episodes: 1,
        seed: 0,
        max_steps: 100,
        golden: Some(golden),
        faults,
        timeout: Duration::from_secs(20),
    }
}

/// The committed ceiling for `board`: `firmware-example/budgets.json`.
fn budget(board: Board) -> (u64, u64) {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo("firmware-example/budgets.json")).unwrap())
            .unwrap();
    let b = &v[board.name()];
    (b["flash_bytes"].as_u64().unwrap(), b["ram_bytes"].as_u64().unwrap())
}

fn check_clean_run(r: &HilReport) {
    println!("{}", serde_json::to_string(r).unwrap());
    assert_eq!(r.decisions, 800, "8 test tasks × 100 steps");
    assert_eq!(r.mismatches, 0, "device decisions differ from host sf-infer");
    assert_eq!(r.golden_checked, 640);
    assert_eq!(r.golden_mismatches, 0, "golden vectors differ on {}", r.board.name());
    for t in &r.tasks {
        assert_eq!(t.r#return.to_bits(), t.host_return.to_bits(), "return differs for {:?}", t.w);
    }
    assert!(r.bit_exact);
    assert_eq!(r.timeouts, 0);
    assert!(r.ticks.median > 0 && r.ticks_unfolded.median > r.ticks.median, "folding must be cheaper");
    check_instructions(r);
    let (flash, ram) = budget(r.board);
    assert!(
        r.flash_bytes <= flash,
        "{}: flash {} B over the budget {flash} B",
        r.board.name(),
        r.flash_bytes
    );
    assert!(r.ram_bytes <= ram, "{}: RAM {} B over the budget {ram} B", r.board.name(), r.ram_bytes);
}

/// `instructions` in the JSON report: the tick medians × the board's instructions per tick
/// (`firmware-example/src/board/ticks.rs`), with the blob's MACs beside them.
fn check_instructions(r: &HilReport) {
    let v = serde_json::to_value(r).unwrap();
    let ipt = r.board.instructions_per_tick();
    for (key, ticks) in
        [("decision_folded", r.ticks), ("decision_unfolded", r.ticks_unfolded), ("fold", r.fold_ticks)]
    {
        let got = v["instructions"][key].as_f64().expect("instructions.<key> is a number");
        assert_eq!(got, f64::from(ticks.median) * ipt, "instructions.{key}");
        assert!(got > 0.0, "instructions.{key}");
    }
    let blob = std::fs::read(repo("models/reacher.sfb")).unwrap();
    let model = sf_infer::Model::from_bytes(&blob).unwrap();
    assert_eq!(v["macs"]["folded"].as_u64(), Some(model.macs_per_decision_folded() as u64));
    assert_eq!(v["macs"]["unfolded"].as_u64(), Some(model.macs_per_decision() as u64));
    assert!(r.instructions.decision_folded < r.instructions.decision_unfolded);
}

#[test]
fn m4f_is_bit_exact_and_survives_every_fault() {
    let elf = build_firmware(Board::Mps2An386, &repo("models/reacher.sfb"), &[], None).unwrap();
    let r = run(&options(Board::Mps2An386, elf, Fault::ALL.to_vec())).unwrap();
    check_clean_run(&r);
    assert_eq!(r.faults_injected, Fault::ALL.to_vec());
    // Every fault but silence draws at least one Error frame, each with its own code.
    for code in ["FrameCrc", "FrameOverflow", "FrameMalformed", "InputLengthMismatch"] {
        assert!(r.error_codes.iter().any(|c| c.starts_with(code)), "no {code} in {:?}", r.error_codes);
    }
    assert!(r.errors >= Fault::ALL.len() - 1);
}

#[test]
fn m0_is_bit_exact_within_64k_flash_and_8k_ram() {
    let elf = build_firmware(Board::Microbit, &repo("models/reacher.sfb"), &[], None).unwrap();
    let r = run(&options(Board::Microbit, elf, Vec::new())).unwrap();
    check_clean_run(&r);
    assert_eq!(r.errors, 0);
    assert!(r.flash_bytes <= 64 * 1024, "M0 flash {} B > 64 KiB", r.flash_bytes);
    assert!(r.ram_bytes <= 8 * 1024, "M0 RAM {} B (static + stack peak) > 8 KiB", r.ram_bytes);
}

#[test]
fn a_corrupt_blob_is_reported_at_boot_and_on_every_request() {
    let dir = std::env::temp_dir().join(format!("sf-corrupt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut blob = std::fs::read(repo("models/reacher.sfb")).unwrap();
    blob[1000] ^= 0x04;
    let path = dir.join("corrupt.sfb");
    std::fs::write(&path, &blob).unwrap();
    // Its own target dir, so the other tests' firmware is never the corrupt one.
    let elf = build_firmware(Board::Mps2An386, &path, &[], Some(&dir.join("target"))).unwrap();
    let mut link = Link::spawn(&Board::Mps2An386.qemu_args(&elf)).unwrap();
    let crc = sf_infer::Error::CrcMismatch.code();
    let first = link.recv(Duration::from_secs(20)).unwrap();
    assert_eq!(first, Some(Incoming::Msg(DeviceMsg::Error { seq: 0, code: crc })));
    link.send(&HostMsg::Ping).unwrap();
    assert_eq!(
        link.recv(Duration::from_secs(20)).unwrap(),
        Some(Incoming::Msg(DeviceMsg::Error { seq: 0, code: crc }))
    );
    let obs = heapless::Vec::from_slice(&[0i16; 6]).unwrap();
    link.send(&HostMsg::Observe { seq: 9, obs }).unwrap();
    assert_eq!(
        link.recv(Duration::from_secs(20)).unwrap(),
        Some(Incoming::Msg(DeviceMsg::Error { seq: 9, code: crc }))
    );
    drop(link);
    let _ = std::fs::remove_dir_all(Path::new(&dir));
}

#[test]
fn m3_builds_and_runs_within_budget() {
    let elf = build_firmware(Board::Lm3s6965evb, &repo("models/reacher.sfb"), &[], None).unwrap();
    let mut o = options(Board::Lm3s6965evb, elf, Vec::new());
    o.tasks.truncate(1);
    o.max_steps = 20;
    o.golden = None;
    let r = run(&o).unwrap();
    assert!(r.bit_exact && r.mismatches == 0 && r.decisions == 20);
    let (flash, ram) = budget(r.board);
    assert!(
        r.flash_bytes <= flash && r.ram_bytes <= ram,
        "M3: {} B flash, {} B RAM",
        r.flash_bytes,
        r.ram_bytes
    );
}

/// int16 heads (`export --head-bits 16`) on the two boards with the flash for them: the M4F runs
/// the assembly kernel that reads int16 rows from the blob (`dot3_w16`), the M3 its portable
/// twin; every decision and the golden vectors are bit-exact with the host, and a folded decision
/// costs what it costs with int8 heads (the folded weights are int16 either way). The M0 build
/// refuses the blob.
#[test]
fn int16_heads_are_bit_exact_on_the_m4f_and_m3() {
    use sf_infer::mlp::HeadBits;
    use sf_train::quant::{export_checkpoint, golden_vectors, ptq::PtqOptions, ExportOptions};
    let opts = ExportOptions {
        ptq: PtqOptions { head_bits: HeadBits::Sixteen, ..PtqOptions::default() },
        ..ExportOptions::default()
    };
    let e = export_checkpoint(&repo("models/reacher-ckpt"), &opts).unwrap();
    let golden = golden_vectors(&e, 32, 0).unwrap();
    let blob = e.quantized.blob;
    assert_eq!(sf_infer::Model::from_bytes(&blob).unwrap().kind(), sf_infer::ModelKind::Mlp16);
    let dir = std::env::temp_dir().join(format!("sf-int16-heads-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("reacher16.sfb");
    std::fs::write(&path, &blob).unwrap();
    for board in [Board::Mps2An386, Board::Lm3s6965evb] {
        // Its own target dir, so the other tests' firmware keeps the int8 blob.
        let elf = build_firmware(board, &path, &[], Some(&dir.join("target"))).unwrap();
        let mut o = options(board, elf, Vec::new());
        o.blob = blob.clone();
        o.golden = Some(golden.clone());
        o.tasks.truncate(2);
        let r = run(&o).unwrap();
        println!("{}", serde_json::to_string(&r).unwrap());
        assert_eq!((r.decisions, r.mismatches), (200, 0), "{}: device differs from host", board.name());
        assert_eq!((r.golden_checked, r.golden_mismatches), (640, 0), "{}: golden vectors", board.name());
        assert!(r.bit_exact && r.timeouts == 0);
        assert!(r.instructions.decision_folded < r.instructions.decision_unfolded);
    }
    // The M0 build keeps int8 heads only: it refuses the blob at boot, naming the reason.
    let elf = build_firmware(Board::Microbit, &path, &[], Some(&dir.join("target"))).unwrap();
    let mut link = Link::spawn(&Board::Microbit.qemu_args(&elf)).unwrap();
    let code = sf_infer::Error::WideHeadsUnsupported.code();
    assert_eq!(
        link.recv(Duration::from_secs(20)).unwrap(),
        Some(Incoming::Msg(DeviceMsg::Error { seq: 0, code }))
    );
    drop(link);
    let _ = std::fs::remove_dir_all(&dir);
}

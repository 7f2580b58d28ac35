//! The main end-to-end test: the rapier2d reacher on the host drives the firmware in QEMU over
//! its UART, and every decision, the golden vectors and every return must equal `sf-infer` on
//! the host, bit for bit. Also: fault injection mid-episode, a corrupt or missing model at boot,
//! the choice between the two slots, the flash images, and the committed flash/RAM budgets.
//!
//! The firmware is built once per board without a model; each run puts the blob's slot image
//! in place with QEMU's generic loader, the way a flasher writes it.
//!
//! Needs `qemu-system-arm` (the README's test command installs it) and the thumb targets.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;
use std::time::Duration;

use sf_infer::wire::{DeviceMsg, HostMsg};
use sf_train::hil::image::{self, Slot};
use sf_train::hil::link::{Incoming, Link};
use sf_train::hil::{build_firmware, run, Board, Fault, HilOptions, HilReport};
use sf_train::quant::golden::Golden;

mod common;

use common::{near_readme, readme_feature_flash, repo};

fn options(board: Board, elf: PathBuf, faults: Vec<Fault>) -> HilOptions {
    let golden: Golden =
        serde_json::from_str(&std::fs::read_to_string(repo("models/reacher.golden.json")).unwrap()).unwrap();
    HilOptions {
        board,
        elf,
        blob: std::fs::read(repo("models/reacher.sfb")).unwrap(),
        slot: Some((Slot::A, 1)),
        reacher: Default::default(),
        tasks: sf_train::quant::test_tasks(),
        episodes: 1,
        seed: 0,
        max_steps: 100,
        golden: Some(golden),
        faults,
        timeout: Duration::from_secs(20),
        update: None,
    }
}

/// The committed ceilings for `board`'s firmware without a model: `firmware-example/budgets.json`.
fn budget(board: Board) -> (u64, u64) {
    let b = &budgets()[board.name()];
    (b["flash_bytes"].as_u64().unwrap(), b["ram_bytes"].as_u64().unwrap())
}

fn budgets() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(repo("firmware-example/budgets.json")).unwrap()).unwrap()
}

/// The README's figures for `board`'s model-less default build, from its table headed
/// `| board | firmware flash (no model) | RAM (static + stack peak) |`: flash, and RAM where
/// given. The build decides them, so a change that moves them must move the README too.
fn readme_sizes(board: Board) -> (u64, Option<u64>) {
    let readme = std::fs::read_to_string(repo("README.md")).unwrap();
    let row_name = match board.name() {
        "mps2-an386" => "MPS2-AN386, Cortex-M4F",
        "lm3s6965evb" => "LM3S6965, Cortex-M3",
        _ => "micro:bit, Cortex-M0",
    };
    let rows: Vec<Vec<String>> = readme
        .lines()
        .skip_while(|l| !l.starts_with("| board | firmware flash (no model) |"))
        .take_while(|l| l.starts_with('|'))
        .map(|l| l.split('|').map(|c| c.trim().to_string()).collect())
        .collect();
    let row = rows
        .iter()
        .find(|c| c[1] == row_name || c[1].starts_with(&format!("{row_name} (")))
        .unwrap_or_else(|| panic!("the README's firmware table has no row {row_name:?}"));
    let bytes = |s: &str| s.strip_suffix(" B").map(|n| n.replace(' ', "").parse::<u64>().unwrap());
    (bytes(&row[2]).expect("flash in B"), bytes(&row[3]))
}

/// `r`'s flash (and, for a whole clean run, RAM) against the README's table, within
/// [`near_readme`].
fn check_readme_sizes(r: &HilReport, whole_run: bool) {
    let (flash, ram) = readme_sizes(r.board);
    assert!(
        near_readme(r.flash_bytes, flash),
        "{}: the build takes {} B of flash, the README says {flash} B (more than 0.5 % apart)",
        r.board.name(),
        r.flash_bytes
    );
    if let (true, Some(ram)) = (whole_run, ram) {
        assert!(
            near_readme(r.ram_bytes, ram),
            "{}: RAM {} B (static + stack peak), the README says {ram} B (more than 0.5 % apart)",
            r.board.name(),
            r.ram_bytes
        );
    }
}

/// The model-less firmware for `board`, built once into the firmware's own target dir.
fn firmware(board: Board) -> PathBuf {
    build_firmware(board, None, &[], None).unwrap()
}

/// A slot image file of `bytes` (header included) for QEMU's loader, removed on drop.
struct RawFile(PathBuf);

impl RawFile {
    fn new(name: &str, bytes: &[u8]) -> RawFile {
        let p = std::env::temp_dir().join(format!("sf-hil-{}-{name}", std::process::id()));
        std::fs::write(&p, bytes).unwrap();
        RawFile(p)
    }
}

impl Drop for RawFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// The slot image bytes of `blob` with sequence number `seq`, header computed for `blob` as is
/// (even if it is not a valid model: the host tool would refuse it).
fn raw_slot(blob: &[u8], seq: u32) -> Vec<u8> {
    let mut b = sf_infer::partition::SlotHeader::for_blob(blob, seq).emit().to_vec();
    b.extend_from_slice(blob);
    b
}

/// Boots `board`'s firmware with `loads` and returns the link and the first message.
fn boot(board: Board, loads: &[(PathBuf, u64)]) -> (Link, Option<Incoming>) {
    let mut link = Link::spawn(&board.qemu_args_loading(&firmware(board), loads)).unwrap();
    let first = link.recv(Duration::from_secs(20)).unwrap();
    (link, first)
}

fn ask(link: &mut Link, msg: &HostMsg) -> Option<Incoming> {
    link.send(msg).unwrap();
    link.recv(Duration::from_secs(20)).unwrap()
}

fn error(seq: u32, e: sf_infer::Error) -> Option<Incoming> {
    Some(Incoming::Msg(DeviceMsg::Error { seq, code: e.code() }))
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
    let r = run(&options(Board::Mps2An386, firmware(Board::Mps2An386), Fault::ALL.to_vec())).unwrap();
    check_clean_run(&r);
    // The faults cost no stack beyond a clean run's (the demo's figure).
    check_readme_sizes(&r, true);
    assert_eq!(r.faults_injected, Fault::ALL.to_vec());
    // Every fault but silence draws at least one Error frame, each with its own code.
    for code in ["FrameCrc", "FrameOverflow", "FrameMalformed", "InputLengthMismatch"] {
        assert!(r.error_codes.iter().any(|c| c.starts_with(code)), "no {code} in {:?}", r.error_codes);
    }
    assert!(r.errors >= Fault::ALL.len() - 1);
}

#[test]
fn m0_is_bit_exact_and_fits_64k_flash_and_8k_ram_with_the_model() {
    let r = run(&options(Board::Microbit, firmware(Board::Microbit), Vec::new())).unwrap();
    check_clean_run(&r);
    check_readme_sizes(&r, true);
    assert_eq!(r.errors, 0);
    // The M0 target is 64 KiB of flash for the firmware and the reacher's blob together.
    let blob = std::fs::metadata(repo("models/reacher.sfb")).unwrap().len();
    assert!(r.flash_bytes + blob <= 64 * 1024, "M0 firmware {} B + blob {blob} B > 64 KiB", r.flash_bytes);
    assert!(r.ram_bytes <= 8 * 1024, "M0 RAM {} B (static + stack peak) > 8 KiB", r.ram_bytes);
}

/// The universal reacher (`models/reacher-usfa.sfb`: one network ψ(s, a, z), GPI over
/// C = {w} ∪ the 4 training tasks) on every board, through the firmware's feature `universal`:
/// every decision and the golden vectors bit-exact with host sf-infer, and on the M0 the
/// firmware and the blob together within 64 KiB of flash and 8 KiB of RAM.
#[test]
fn the_universal_model_is_bit_exact_on_every_board_and_fits_the_m0() {
    let blob = std::fs::read(repo("models/reacher-usfa.sfb")).unwrap();
    let model = sf_infer::Model::from_bytes(&blob).unwrap();
    assert_eq!(model.kind(), sf_infer::ModelKind::Universal);
    assert_eq!(sf_train::hil::features_for_blob(&blob), ["universal"]);
    let golden: Golden =
        serde_json::from_str(&std::fs::read_to_string(repo("models/reacher-usfa.golden.json")).unwrap())
            .unwrap();
    for board in Board::ALL {
        let mut o = options(board, sf_train::hil::firmware_for_blob(board, &blob).unwrap(), Vec::new());
        o.blob = blob.clone();
        o.golden = Some(golden.clone());
        let r = run(&o).unwrap();
        println!("{}", serde_json::to_string(&r).unwrap());
        assert_eq!((r.decisions, r.mismatches), (800, 0), "{}: device differs from host", board.name());
        assert_eq!((r.golden_checked, r.golden_mismatches), (640, 0), "{}: golden vectors", board.name());
        for t in &r.tasks {
            assert_eq!(
                t.r#return.to_bits(),
                t.host_return.to_bits(),
                "{}: return for {:?}",
                board.name(),
                t.w
            );
        }
        assert!(r.bit_exact && r.timeouts == 0 && r.errors == 0, "{}", board.name());
        let readme = readme_feature_flash("`UniversalUnsupported`) the firmware takes ", board);
        assert!(
            near_readme(r.flash_bytes, readme),
            "{}: universal firmware {} B of flash, the README says {readme} B (more than 0.5 % apart)",
            board.name(),
            r.flash_bytes
        );
        assert!(r.instructions.decision_folded < r.instructions.decision_unfolded, "{}", board.name());
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["macs"]["folded"].as_u64(), Some(model.macs_per_decision_folded() as u64));
        assert_eq!(v["macs"]["unfolded"].as_u64(), Some(model.macs_per_decision() as u64));
        println!(
            "{}: universal firmware {} B flash + blob {} B, RAM {} B; instructions per decision: \
             folded {:.0}, unfolded {:.0}; SetTask {:.0}",
            board.name(),
            r.flash_bytes,
            blob.len(),
            r.ram_bytes,
            r.instructions.decision_folded,
            r.instructions.decision_unfolded,
            r.instructions.fold
        );
        if board == Board::Microbit {
            let flash = r.flash_bytes + blob.len() as u64;
            assert!(flash <= 64 * 1024, "M0 firmware + USFA blob: {flash} B of flash > 64 KiB");
            assert!(r.ram_bytes <= 8 * 1024, "M0 RAM {} B (static + stack peak) > 8 KiB", r.ram_bytes);
        }
    }
}

/// The default builds leave the universal kind out for flash: a universal slot is refused at
/// boot by name, not served or misread.
#[test]
fn a_default_build_refuses_a_universal_slot_by_name() {
    let file =
        RawFile::new("usfa.bin", &raw_slot(&std::fs::read(repo("models/reacher-usfa.sfb")).unwrap(), 1));
    let addr = Board::Microbit.partition().unwrap().slot_a;
    let (mut link, first) = boot(Board::Microbit, &[(file.0.clone(), addr)]);
    assert_eq!(first, error(0, sf_infer::Error::UniversalUnsupported), "the M0's default build, at boot");
    let w = heapless::Vec::from_slice(&[0i16; 12]).unwrap();
    assert_eq!(ask(&mut link, &HostMsg::SetTask { w }), error(0, sf_infer::Error::NoModel));
}

/// The slot figures of budgets.json are the partition's, and the reacher's slot image fits.
#[test]
fn slot_budgets_match_the_partition() {
    let blob = std::fs::read(repo("models/reacher.sfb")).unwrap();
    for board in Board::ALL {
        let p = board.partition().unwrap();
        let b = &budgets()[board.name()];
        assert_eq!(b["slot_bytes"].as_u64(), Some(p.slot_len), "{}", board.name());
        assert_eq!(b["slot_a"].as_str(), Some(format!("{:#x}", p.slot_a).as_str()), "{}", board.name());
        assert_eq!(b["slot_b"].as_str(), Some(format!("{:#x}", p.slot_b).as_str()), "{}", board.name());
        let seg = image::slot_segment(board, &blob, Slot::A, 1).unwrap();
        assert!(seg.bytes.len() as u64 <= p.slot_len);
    }
}

#[test]
fn a_corrupt_slot_is_reported_at_boot_and_nothing_but_ping_is_served() {
    let mut slot = raw_slot(&std::fs::read(repo("models/reacher.sfb")).unwrap(), 1);
    slot[1000] ^= 0x04;
    let file = RawFile::new("corrupt.bin", &slot);
    let addr = Board::Mps2An386.partition().unwrap().slot_a;
    let (mut link, first) = boot(Board::Mps2An386, &[(file.0.clone(), addr)]);
    assert_eq!(first, error(0, sf_infer::Error::CrcMismatch), "the slot's CRC, at boot");
    assert_eq!(ask(&mut link, &HostMsg::Ping), Some(Incoming::Msg(DeviceMsg::Pong)));
    let obs = heapless::Vec::from_slice(&[0i16; 6]).unwrap();
    assert_eq!(ask(&mut link, &HostMsg::Observe { seq: 9, obs }), error(9, sf_infer::Error::NoModel));
    assert_eq!(ask(&mut link, &HostMsg::GetStats), error(0, sf_infer::Error::NoModel));
}

#[test]
fn an_empty_partition_answers_no_model_on_every_board() {
    for board in Board::ALL {
        let (mut link, first) = boot(board, &[]);
        assert_eq!(first, error(0, sf_infer::Error::NoModel), "{}", board.name());
        assert_eq!(ask(&mut link, &HostMsg::Ping), Some(Incoming::Msg(DeviceMsg::Pong)));
        let w = heapless::Vec::from_slice(&[0i16; 12]).unwrap();
        assert_eq!(ask(&mut link, &HostMsg::SetTask { w }), error(0, sf_infer::Error::NoModel));
    }
}

/// Two slots: the valid one with the higher sequence number is served; a newer slot whose blob
/// is torn (an interrupted write) loses to the older valid one.
#[test]
fn the_newer_valid_slot_is_served() {
    let board = Board::Lm3s6965evb;
    let p = board.partition().unwrap();
    let blob = std::fs::read(repo("models/reacher.sfb")).unwrap();
    let crc = sf_train::quant::golden::blob_crc(&blob);
    let ready = |link_first: Option<Incoming>| match link_first {
        Some(Incoming::Msg(DeviceMsg::Ready { blob_crc, .. })) => blob_crc,
        other => panic!("expected Ready, got {other:?}"),
    };
    // A = seq 1 (a blob the M3 accepts), B = seq 2 with an int16-head blob would also do; the
    // point is the choice, so B holds the same blob at seq 2 and A a torn seq 3.
    let mut torn = raw_slot(&blob, 3);
    torn[2000..].fill(0xFF);
    let (a, b) = (RawFile::new("torn.bin", &torn), RawFile::new("b.bin", &raw_slot(&blob, 2)));
    let (mut link, first) = boot(board, &[(a.0.clone(), p.slot_a), (b.0.clone(), p.slot_b)]);
    assert_eq!(ready(first), crc, "slot B (seq 2) serves; torn A (seq 3) does not");
    assert_eq!(ask(&mut link, &HostMsg::Ping), Some(Incoming::Msg(DeviceMsg::Pong)));
    drop(link);
    // Both valid: the higher sequence number (B, 5) over A (4); a model the M3 refuses in B
    // would leave A serving, which the unit tests of sf_infer::partition cover.
    let (a, b) = (RawFile::new("a4.bin", &raw_slot(&blob, 4)), RawFile::new("b5.bin", &raw_slot(&blob, 5)));
    let (_link, first) = boot(board, &[(a.0.clone(), p.slot_a), (b.0.clone(), p.slot_b)]);
    assert_eq!(ready(first), crc);
}

/// The three image formats hold the slot (and the firmware) at the right addresses, read back
/// by independent decoders (the `ihex` reader, the `uf2-decode` crate); a combined raw image
/// loaded at address 0, with no ELF, boots and serves the model, and so does a HEX slot image
/// beside the model-less ELF.
#[test]
fn images_read_back_and_a_combined_image_boots() {
    let blob = std::fs::read(repo("models/reacher.sfb")).unwrap();
    let board = Board::Microbit;
    let p = board.partition().unwrap();
    let slot = image::slot_segment(board, &blob, Slot::B, 7).unwrap();
    assert_eq!(slot.addr, p.slot_b);
    let fw = image::elf_segments(board, &firmware(board)).unwrap();
    let mut all = fw.clone();
    all.push(slot.clone());
    // Intel HEX, through the ihex crate's reader.
    let hex = image::to_hex(&all).unwrap();
    let mut mem = std::collections::BTreeMap::new();
    let mut upper = 0u32;
    for rec in ihex::Reader::new(&hex) {
        match rec.unwrap() {
            ihex::Record::ExtendedLinearAddress(u) => upper = u32::from(u) << 16,
            ihex::Record::Data { offset, value } => {
                for (i, b) in value.into_iter().enumerate() {
                    mem.insert(upper + u32::from(offset) + i as u32, b);
                }
            }
            ihex::Record::EndOfFile => {}
            other => panic!("unexpected record {other:?}"),
        }
    }
    for seg in &all {
        for (i, b) in seg.bytes.iter().enumerate() {
            assert_eq!(mem.get(&(seg.addr as u32 + i as u32)), Some(b), "HEX at {:#x}", seg.addr + i as u64);
        }
    }
    assert_eq!(mem.len(), all.iter().map(|s| s.bytes.len()).sum::<usize>());
    // UF2, through uf2-decode: the slot alone, at the slot's address, with the nRF51 family.
    let uf2 = image::to_uf2(std::slice::from_ref(&slot), board.uf2_family());
    assert_eq!(uf2.len() % 512, 0);
    let (bin, families) = uf2_decode::convert_from_uf2(&uf2).unwrap();
    assert_eq!(families.get(&0x1b57_745f), Some(&p.slot_b), "{families:?}");
    assert_eq!(&bin[..slot.bytes.len()], &slot.bytes[..]);
    assert!(bin[slot.bytes.len()..].iter().all(|&b| b == 0xFF), "padding is erased flash");
    // Raw binary of firmware and slot from address 0: QEMU boots it with no ELF at all.
    let (base, raw) = image::to_bin(&all);
    assert_eq!(base, 0);
    let file = RawFile::new("combined.bin", &raw);
    let args: Vec<String> =
        ["-machine", "microbit", "-display", "none", "-monitor", "none", "-serial", "stdio"]
            .iter()
            .map(|s| s.to_string())
            .chain(["-icount".into(), "shift=0".into(), "-device".into()])
            .chain([format!("loader,file={},addr=0x0,force-raw=on", file.0.display())])
            .collect();
    let mut link = Link::spawn(&args).unwrap();
    match link.recv(Duration::from_secs(20)).unwrap() {
        Some(Incoming::Msg(DeviceMsg::Ready { blob_crc, .. })) => {
            assert_eq!(blob_crc, sf_train::quant::golden::blob_crc(&blob))
        }
        other => panic!("the combined image did not boot to Ready: {other:?}"),
    }
    assert_eq!(ask(&mut link, &HostMsg::Ping), Some(Incoming::Msg(DeviceMsg::Pong)));
    drop(link);
    // The slot alone as Intel HEX, which QEMU's loader reads as HEX (no force-raw), beside the
    // model-less M4F firmware: the addresses are the file's own.
    let m4 = Board::Mps2An386;
    let hex = image::to_hex(&[image::slot_segment(m4, &blob, Slot::B, 3).unwrap()]).unwrap();
    let file = RawFile::new("slot-b.hex", hex.as_bytes());
    let mut args = m4.qemu_args(&firmware(m4));
    args.extend(["-device".to_string(), format!("loader,file={}", file.0.display())]);
    let mut link = Link::spawn(&args).unwrap();
    match link.recv(Duration::from_secs(20)).unwrap() {
        Some(Incoming::Msg(DeviceMsg::Ready { blob_crc, .. })) => {
            assert_eq!(blob_crc, sf_train::quant::golden::blob_crc(&blob))
        }
        other => panic!("the HEX slot did not boot to Ready: {other:?}"),
    }
}

#[test]
fn m3_builds_and_runs_within_budget() {
    let mut o = options(Board::Lm3s6965evb, firmware(Board::Lm3s6965evb), Vec::new());
    o.tasks.truncate(1);
    o.max_steps = 20;
    o.golden = None;
    let r = run(&o).unwrap();
    println!("{}", serde_json::to_string(&r).unwrap());
    assert!(r.bit_exact && r.mismatches == 0 && r.decisions == 20);
    check_readme_sizes(&r, false);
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
    assert_eq!(blob.len(), 64_904);
    for board in [Board::Mps2An386, Board::Lm3s6965evb] {
        // The same model-less firmware as the int8 runs: only the slot differs.
        let mut o = options(board, firmware(board), Vec::new());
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
    // The M0 build keeps int8 heads only: `sf-train image` refuses the blob, which would not
    // fit its 40 KiB slot anyway.
    let err = image::slot_segment(Board::Microbit, &blob, Slot::A, 1).unwrap_err();
    assert!(format!("{err:#}").contains("does not fit"), "{err:#}");
    assert!(blob.len() as u64 > Board::Microbit.partition().unwrap().max_blob());
}

/// A valid int8 MLP one hidden layer of `width` wide: 6 inputs, 1 policy, 2 actions, 2 features.
fn mlp_of_width(width: usize) -> Vec<u8> {
    use sf_infer::mlp::{HeadBits, InputQuant, TrunkLayout};
    use sf_infer::writer::{write_mlp, DenseSpec, HiddenSpec, MlpSpec};
    let dense = |rows: usize, cols: usize| DenseSpec {
        weights: vec![1; rows * cols],
        bias: vec![0; rows],
        multiplier: vec![1 << 30; rows],
        shift: vec![-8; rows],
    };
    write_mlp(&MlpSpec {
        policies: 1,
        actions: 2,
        features: 2,
        layout: TrunkLayout::Shared,
        obs_frac_bits: 8,
        psi_frac_bits: 8,
        w_frac_bits: 8,
        input_quant: vec![InputQuant { multiplier: 1 << 30, shift: -1, zero_point: 0 }; 6],
        trunks: vec![vec![HiddenSpec { dense: dense(width, 6), output_zero_point: -128 }]],
        heads: vec![dense(4, width)],
        head_bits: HeadBits::Eight,
    })
    .unwrap()
}

/// A model wider than the firmware's scratch: `sf-train image` refuses it naming the buffers,
/// and the device, given its slot anyway, refuses it at boot with `ScratchTooSmall`.
#[test]
fn a_model_larger_than_the_buffers_is_refused_naming_the_capacity() {
    let board = Board::Microbit;
    let (fits, wide) = (mlp_of_width(64), mlp_of_width(65));
    assert!(image::slot_segment(board, &fits, Slot::A, 1).is_ok());
    let err = format!("{:#}", image::slot_segment(board, &wide, Slot::A, 1).unwrap_err());
    assert!(err.contains("buffers") && err.contains("scratch"), "{err}");
    let file = RawFile::new("wide.bin", &raw_slot(&wide, 1));
    let (mut link, first) = boot(board, &[(file.0.clone(), board.partition().unwrap().slot_a)]);
    assert_eq!(first, error(0, sf_infer::Error::ScratchTooSmall));
    assert_eq!(ask(&mut link, &HostMsg::Ping), Some(Incoming::Msg(DeviceMsg::Pong)));
}

//! Updating the model over the serial link, end to end under QEMU: between two tasks of the
//! reacher HIL on the M4F (decisions bit-exact with the new model after it, with the old one
//! after an interrupted update), through QEMU's `-serial pty` opened as a real port, and on the
//! micro:bit's emulated NVMC (the `update` feature).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;
use std::time::Duration;

use sf_infer::wire::{DeviceMsg, HostMsg};
use sf_infer::{Input, Model};
use sf_train::hil::image::Slot;
use sf_train::hil::link::{Incoming, Link};
use sf_train::hil::update::{send_update, Interrupt};
use sf_train::hil::{build_firmware, run, Board, HilOptions, HilReport};
use sf_train::quant::golden::{blob_crc, Golden};

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn reacher() -> Vec<u8> {
    std::fs::read(repo("models/reacher.sfb")).unwrap()
}

/// The reacher's network exported again with int16 heads: another blob of the same dims.
fn reacher16() -> Vec<u8> {
    use sf_infer::mlp::HeadBits;
    use sf_train::quant::{export_checkpoint, ptq::PtqOptions, ExportOptions};
    let opts = ExportOptions {
        ptq: PtqOptions { head_bits: HeadBits::Sixteen, ..PtqOptions::default() },
        ..ExportOptions::default()
    };
    export_checkpoint(&repo("models/reacher-ckpt"), &opts).unwrap().quantized.blob
}

/// Two test tasks on the M4F, the update after the first.
fn run_with_update(blob: Vec<u8>, interrupt: Interrupt) -> HilReport {
    let board = Board::Mps2An386;
    let mut tasks = sf_train::quant::test_tasks();
    tasks.truncate(2);
    let r = run(&HilOptions {
        board,
        elf: build_firmware(board, None, &[], None).unwrap(),
        blob: reacher(),
        slot: Some((Slot::A, 1)),
        reacher: Default::default(),
        tasks,
        episodes: 1,
        seed: 0,
        max_steps: 100,
        golden: None,
        faults: Vec::new(),
        timeout: Duration::from_secs(20),
        update: Some((0, blob, interrupt)),
    })
    .unwrap();
    println!("{}", serde_json::to_string(&r.update).unwrap());
    r
}

#[test]
fn m4f_updated_between_tasks_decides_bit_exact_with_the_new_model() {
    let new = reacher16();
    assert_ne!(blob_crc(&new), blob_crc(&reacher()));
    let r = run_with_update(new.clone(), Interrupt::None);
    let u = r.update.as_ref().unwrap();
    assert_eq!(u.refused, None);
    assert_eq!(u.slot_seq, Some(2), "one above slot A's seq 1");
    assert_eq!(u.blob_crc, Some(blob_crc(&new)), "the device serves the new blob");
    assert_eq!(u.task_kept, Some(true), "same dims and w format: the task is folded again");
    assert_eq!(u.bytes, new.len());
    println!(
        "M4F update: {} B in {:.3} s = {:.0} B/s over the emulated UART ({} chunks)",
        u.bytes, u.seconds, u.bytes_per_s, u.chunks
    );
    // The second task ran on the new model, checked decision by decision against the host.
    assert_eq!((r.decisions, r.mismatches), (200, 0));
    // The stack peak includes the update's path; the board's RAM ceiling still holds.
    println!(
        "M4F with an update: flash {} B, RAM {} B (stack peak {} B)",
        r.flash_bytes, r.ram_bytes, r.stack_peak_bytes
    );
    let budgets: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(repo("firmware-example/budgets.json")).unwrap())
            .unwrap();
    assert!(r.ram_bytes <= budgets["mps2-an386"]["ram_bytes"].as_u64().unwrap(), "RAM {} B", r.ram_bytes);
    assert!(r.bit_exact && r.timeouts == 0);
}

#[test]
fn an_update_interrupted_halfway_or_by_a_corrupt_chunk_leaves_the_old_model() {
    for (interrupt, refused) in
        [(Interrupt::StopHalfway, None), (Interrupt::CorruptChunk, Some("UpdateOutOfOrder"))]
    {
        let r = run_with_update(reacher16(), interrupt);
        let u = r.update.as_ref().unwrap();
        assert_eq!(u.slot_seq, None, "{interrupt:?}: nothing committed");
        assert_eq!(u.refused.as_deref(), refused, "{interrupt:?}");
        // Both tasks checked against the old model (the host keeps it when nothing committed).
        assert_eq!((r.decisions, r.mismatches), (200, 0), "{interrupt:?}");
        assert!(r.bit_exact, "{interrupt:?}");
    }
}

/// Decisions of the device for the golden vectors of task 0, against host `sf-infer`.
fn check_golden(link: &mut Link, blob: &[u8]) {
    check_decisions(link, blob, true)
}

/// As [`check_golden`]; with `set_task` false the device must still hold task 0 from before.
fn check_decisions(link: &mut Link, blob: &[u8], set_task: bool) {
    let golden: Golden =
        serde_json::from_str(&std::fs::read_to_string(repo("models/reacher.golden.json")).unwrap()).unwrap();
    assert_eq!(golden.blob_crc, blob_crc(blob));
    let model = Model::from_bytes(blob).unwrap();
    let w = &golden.tasks[0];
    if set_task {
        link.send(&HostMsg::SetTask { w: heapless::Vec::from_slice(w).unwrap() }).unwrap();
        assert!(matches!(
            link.recv(Duration::from_secs(20)).unwrap(),
            Some(Incoming::Msg(DeviceMsg::TaskSet { .. }))
        ));
    }
    let task = model.task(w).unwrap();
    let mut folded = Box::new(sf_train::quant::report::HostFolded::new());
    model.fold_task(&task, &mut *folded).unwrap();
    let mut scratch = sf_train::quant::report::HostScratch::new();
    for (i, obs) in golden.observations.iter().take(16).enumerate() {
        let seq = i as u32 + 1;
        link.send(&HostMsg::Observe { seq, obs: heapless::Vec::from_slice(obs).unwrap() }).unwrap();
        let d = model.gpi_folded(Input::Observation(obs), &*folded, &mut scratch).unwrap();
        match link.recv(Duration::from_secs(20)).unwrap() {
            Some(Incoming::Msg(DeviceMsg::Action { seq: s, action, policy, q, .. })) => {
                assert_eq!((s, action, policy, q), (seq, d.action, d.policy, d.q), "observation {i}")
            }
            other => panic!("expected Action, got {other:?}"),
        }
    }
}

/// `sf-train update`'s path for a real device: QEMU's UART on a pseudo-terminal, opened with the
/// `serialport` crate. An empty partition takes the reacher, which then decides bit-exact.
#[test]
fn an_empty_m4f_is_updated_through_a_pty_as_through_a_real_port() {
    let board = Board::Mps2An386;
    let elf = build_firmware(board, None, &[], None).unwrap();
    let (mut link, pty) = Link::spawn_pty(&board.qemu_args(&elf), 115_200).unwrap();
    assert!(pty.starts_with("/dev/pts/"), "{pty}");
    let err = sf_infer::Error::NoModel.code();
    assert_eq!(
        link.recv(Duration::from_secs(20)).unwrap(),
        Some(Incoming::Msg(DeviceMsg::Error { seq: 0, code: err }))
    );
    let blob = reacher();
    let r = send_update(&mut link, &blob, 0, Duration::from_secs(20), Interrupt::None).unwrap();
    println!(
        "M4F update over {pty}: {} B in {:.3} s = {:.0} B/s ({} chunks)",
        r.bytes, r.seconds, r.bytes_per_s, r.chunks
    );
    assert_eq!((r.refused.as_deref(), r.slot_seq, r.task_kept), (None, Some(1), Some(false)));
    check_golden(&mut link, &blob);
}

/// The micro:bit's NVMC as QEMU models it: a build with the `update` feature programs slot A
/// of an empty partition, and serves the result bit-exact.
#[test]
fn the_microbit_nvmc_takes_an_update_with_the_update_feature() {
    let board = Board::Microbit;
    let dir = repo("firmware-example/target/with-update");
    let elf = build_firmware(board, None, &["update"], Some(&dir)).unwrap();
    let mut link = Link::spawn(&board.qemu_args(&elf)).unwrap();
    let first = link.recv(Duration::from_secs(20)).unwrap();
    assert_eq!(
        first,
        Some(Incoming::Msg(DeviceMsg::Error { seq: 0, code: sf_infer::Error::NoModel.code() }))
    );
    let blob = reacher();
    let r = send_update(&mut link, &blob, 0, Duration::from_secs(60), Interrupt::None).unwrap();
    println!("M0 (NVMC) update: {} B in {:.3} s = {:.0} B/s", r.bytes, r.seconds, r.bytes_per_s);
    assert_eq!((r.refused.as_deref(), r.slot_seq), (None, Some(1)));
    check_golden(&mut link, &blob);
    // The default micro:bit build takes no update.
    let elf = build_firmware(board, None, &[], None).unwrap();
    let mut link = Link::spawn(&board.qemu_args(&elf)).unwrap();
    let _ = link.recv(Duration::from_secs(20)).unwrap();
    let r = send_update(&mut link, &blob, 0, Duration::from_secs(20), Interrupt::None).unwrap();
    assert_eq!(r.refused.as_deref(), Some("UpdateUnsupported"));
}

/// The slots' NorFlash driver on each board that has one, under QEMU (feature
/// `flash-selftest`: the firmware checks erase, NOR writes and refusals on slot B, and exits
/// with the number of the first failed check, 0 when all pass): the MPS2's SSRAM backing and
/// the micro:bit's NVMC.
#[test]
fn the_slot_flash_driver_behaves_as_nor_flash_on_each_board() {
    let dir = repo("firmware-example/target/flash-selftest");
    for (board, features) in
        [(Board::Mps2An386, &["flash-selftest"][..]), (Board::Microbit, &["update", "flash-selftest"][..])]
    {
        let elf = build_firmware(board, None, features, Some(&dir)).unwrap();
        let args: Vec<String> = board
            .qemu_args(&elf)
            .into_iter()
            .map(|a| if a == "stdio" { "null".to_string() } else { a })
            .collect();
        let out = std::process::Command::new("qemu-system-arm").args(&args).output().unwrap();
        assert_eq!(
            out.status.code(),
            Some(0),
            "{}: the flash check failed at step {:?}",
            board.name(),
            out.status.code()
        );
    }
}

/// Signed builds (feature `signed`, the keyring of `keys/TEST-ONLY-owner.pub`) on the M4F and
/// the micro:bit's `update` build: an empty partition takes the reacher signed by the owner's
/// (test) key, which then decides bit-exact; then an unsigned image, a forged signature (the
/// owner's key named over another key's signature), a bit-flipped one, another key's, and a
/// version below the serving one are each refused by name, and after each the reacher still
/// decides bit-exact.
#[test]
fn signed_builds_take_the_owners_update_and_refuse_the_rest_by_name() {
    use ed25519_dalek::SigningKey;
    use sf_train::signing;
    let owner = signing::read_secret(&repo("keys/TEST-ONLY-owner.key"), "test key").unwrap();
    // Another key, made now: no second secret is committed.
    let mut seed = [0u8; 32];
    getrandom::fill(&mut seed).unwrap();
    let stranger = SigningKey::from_bytes(&seed);
    let blob = reacher();
    let other = std::fs::read(repo("models/seed-example.sfb")).unwrap();
    let good = signing::sign(&blob, 5, &owner);
    let mut flipped = signing::sign(&other, 6, &owner);
    let last = flipped.len() - 1;
    flipped[last] ^= 0x01;
    let mut forged = signing::sign(&other, 6, &stranger);
    let key_at = other.len() + 16;
    forged[key_at..key_at + 32].copy_from_slice(&owner.verifying_key().to_bytes());
    let refusals = [
        ("unsigned", other.clone(), "Unsigned"),
        ("forged", forged, "SignatureInvalid"),
        ("bit-flipped", flipped, "SignatureInvalid"),
        ("another key's", signing::sign(&other, 6, &stranger), "UntrustedKey"),
        ("rolled back", signing::sign(&other, 4, &owner), "VersionRollback"),
    ];
    for (board, features, dir) in [
        (Board::Mps2An386, &["signed"][..], "signed"),
        (Board::Microbit, &["update", "signed"][..], "update-signed"),
    ] {
        let elf =
            build_firmware(board, None, features, Some(&repo("firmware-example/target").join(dir))).unwrap();
        let mut link = Link::spawn(&board.qemu_args(&elf)).unwrap();
        let _ = link.recv(Duration::from_secs(20)).unwrap();
        let t = Duration::from_secs(120);
        let r = send_update(&mut link, &good, 0, t, Interrupt::None).unwrap();
        println!("{}: signed update of {} B in {:.3} s", board.name(), r.bytes, r.seconds);
        assert_eq!((r.refused.as_deref(), r.slot_seq), (None, Some(1)), "{}", board.name());
        check_golden(&mut link, &blob);
        for (name, image, want) in &refusals {
            let r = send_update(&mut link, image, 0, t, Interrupt::None).unwrap();
            assert_eq!(
                (r.refused.as_deref(), r.slot_seq),
                (Some(*want), None),
                "{}: the {name} update",
                board.name()
            );
            // The task set before the refused update still serves: the firmware folds it again
            // after the signature checks that took its buffers' place.
            check_decisions(&mut link, &blob, false);
        }
        // RAM: the firmware's static data and the deepest stack so far, which includes the six
        // verifications above.
        link.send(&HostMsg::GetStats).unwrap();
        let Some(Incoming::Msg(DeviceMsg::Stats { stack_peak_bytes, .. })) = link.recv(t).unwrap() else {
            panic!("no Stats")
        };
        let sizes = sf_train::hil::elf::sizes(&elf).unwrap();
        let ram = sizes.static_ram + u64::from(stack_peak_bytes);
        println!("{}: signed build, flash {} B", board.name(), sizes.flash);
        println!("{}: signed build, RAM {ram} B (stack peak {stack_peak_bytes} B)", board.name());
        // The M0's RAM goal holds through the verifications: the serving firmware drops its
        // decision buffers while a signature is checked (firmware-example/src/app.rs, `serve`).
        if board == Board::Microbit {
            assert!(ram <= 8 * 1024, "{}: RAM {ram} B while verifying, over 8 KiB", board.name());
        }
        // Boot verifies the slot it serves: the owner's slot serves, a flipped bit does not.
        let mut bad = good.clone();
        bad[blob.len() + 60] ^= 0x80;
        for (image, ready) in [(&good, true), (&bad, false)] {
            let file = sf_train::hil::SlotFile::write(board, image, Slot::A, 1).unwrap();
            let args = board.qemu_args_loading(&elf, &[(file.path.clone(), file.addr)]);
            let mut link = Link::spawn(&args).unwrap();
            let first = link.recv(Duration::from_secs(60)).unwrap();
            let code = sf_infer::Error::SignatureInvalid.code();
            match first {
                Some(Incoming::Msg(DeviceMsg::Ready { .. })) if ready => check_golden(&mut link, &blob),
                Some(Incoming::Msg(DeviceMsg::Error { seq: 0, code: c })) if !ready => assert_eq!(c, code),
                other => panic!(
                    "{}: boot with a {} slot: {other:?}",
                    board.name(),
                    if ready { "signed" } else { "tampered" }
                ),
            }
        }
    }
}

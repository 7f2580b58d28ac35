//! `sf-train image` end to end through the binary: the slot at its address, the errors naming
//! their flag, and no file written but `--out`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_sf-train"))
}

fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

fn tempdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sf-image-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn a_bin_image_is_the_slot_and_prints_its_base_address() {
    let dir = tempdir("bin");
    // Files beside --out that a careless writer could clobber.
    std::fs::write(dir.join("b.tmp"), b"keep").unwrap();
    std::fs::write(dir.join("b.bin.partial"), b"keep").unwrap();
    let out = dir.join("b.bin");
    let o = bin()
        .args(["image", "--board", "microbit", "--model"])
        .arg(repo("models/reacher.sfb"))
        .args(["--slot", "b", "--seq", "7", "--format", "bin", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("base address 0x36000"), "{stdout}");
    let blob = std::fs::read(repo("models/reacher.sfb")).unwrap();
    let image = std::fs::read(&out).unwrap();
    assert_eq!(&image[32..], &blob[..]);
    let h = sf_infer::partition::SlotHeader::parse(&image).unwrap();
    assert_eq!((h.seq, h.len as usize), (7, blob.len()));
    assert_eq!(std::fs::read(dir.join("b.tmp")).unwrap(), b"keep");
    assert_eq!(std::fs::read(dir.join("b.bin.partial")).unwrap(), b"keep");
    let mut names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    assert_eq!(names, ["b.bin", "b.bin.partial", "b.tmp"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_inputs_are_named_and_nothing_is_written() {
    let dir = tempdir("bad");
    let mut corrupt = std::fs::read(repo("models/reacher.sfb")).unwrap();
    corrupt[100] ^= 1;
    std::fs::write(dir.join("corrupt.sfb"), &corrupt).unwrap();
    std::fs::write(dir.join("not.elf"), b"hello").unwrap();
    let out = dir.join("x.hex");
    let run = |extra: &[&str], model: PathBuf| {
        bin()
            .args(["image", "--board", "lm3s6965evb", "--format", "hex", "--model"])
            .arg(model)
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = run(&[], dir.join("corrupt.sfb"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--model") && err.contains("CRC"), "{err}");
    let elf = dir.join("not.elf");
    let o = run(&["--with-firmware", elf.to_str().unwrap()], repo("models/reacher.sfb"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--with-firmware") && err.contains("not an ELF"), "{err}");
    let o = bin().args(["image", "--board", "microbit", "--format", "zip"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

//! Flash and static-RAM sizes of a firmware ELF, from its section headers (ELF32, little
//! endian, as every Cortex-M toolchain emits), so no binutils are needed.

use std::path::Path;

use anyhow::Context;

/// Section sizes of interest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Sizes {
    /// `.vector_table + .text + .rodata + .data` (the initialised data is stored in flash too).
    pub flash: u64,
    /// `.data + .bss + .uninit`: RAM taken before the stack.
    pub static_ram: u64,
    /// `.text` alone.
    pub text: u64,
    /// `.rodata` alone (the embedded blob lives here).
    pub rodata: u64,
}

fn u16_at(b: &[u8], o: usize) -> anyhow::Result<u16> {
    Ok(u16::from_le_bytes(b.get(o..o + 2).context("ELF truncated")?.try_into()?))
}

fn u32_at(b: &[u8], o: usize) -> anyhow::Result<u32> {
    Ok(u32::from_le_bytes(b.get(o..o + 4).context("ELF truncated")?.try_into()?))
}

/// Reads the section sizes of `path`.
pub fn sizes(path: &Path) -> anyhow::Result<Sizes> {
    let b = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    anyhow::ensure!(b.get(..4) == Some(b"\x7fELF"), "{} is not an ELF file", path.display());
    anyhow::ensure!(
        b.get(4) == Some(&1) && b.get(5) == Some(&1),
        "{}: not a little-endian ELF32",
        path.display()
    );
    let shoff = u32_at(&b, 0x20)? as usize;
    let shentsize = u16_at(&b, 0x2E)? as usize;
    let shnum = u16_at(&b, 0x30)? as usize;
    let shstrndx = u16_at(&b, 0x32)? as usize;
    let section = |i: usize| -> anyhow::Result<(u32, u32, u32)> {
        let o = shoff + i * shentsize;
        Ok((u32_at(&b, o)?, u32_at(&b, o + 0x10)?, u32_at(&b, o + 0x14)?)) // name, offset, size
    };
    let (_, strtab, _) = section(shstrndx)?;
    let name = |off: u32| -> String {
        let start = (strtab + off) as usize;
        let end = b[start.min(b.len())..].iter().position(|&c| c == 0).map_or(b.len(), |p| start + p);
        String::from_utf8_lossy(&b[start.min(b.len())..end]).into_owned()
    };
    let mut s = Sizes::default();
    for i in 0..shnum {
        let (n, _, size) = section(i)?;
        let size = u64::from(size);
        match name(n).as_str() {
            ".vector_table" => s.flash += size,
            ".text" => {
                s.flash += size;
                s.text = size;
            }
            ".rodata" => {
                s.flash += size;
                s.rodata = size;
            }
            ".data" => {
                s.flash += size;
                s.static_ram += size;
            }
            ".bss" | ".uninit" => s.static_ram += size,
            _ => {}
        }
    }
    Ok(s)
}

/// The core an ELF is built for: `e_machine` and, from its `.ARM.attributes` section,
/// `Tag_CPU_arch` (the EABI's numbering: 10 ARMv7, 11 ARMv6-M, 12 ARMv6S-M, 13 ARMv7E-M, …),
/// `Tag_CPU_arch_profile` (`'M'`, `'A'`, …) and whether it uses the FPU (`Tag_FP_arch` ≠ 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Arch {
    /// `e_machine` (40 is ARM).
    pub machine: u16,
    /// `Tag_CPU_arch`, if the ELF has the attributes.
    pub cpu_arch: Option<u64>,
    /// `Tag_CPU_arch_profile`, if given.
    pub profile: Option<u8>,
    /// `Tag_FP_arch` ≠ 0.
    pub fpu: bool,
}

/// `e_machine` of ARM.
pub const EM_ARM: u16 = 40;

impl Arch {
    /// What the ELF is for, in words: "ARMv7E-M (Cortex-M4F/M7)", "x86-64", …
    pub fn describe(&self) -> String {
        if self.machine != EM_ARM {
            let m = match self.machine {
                3 => "x86".to_string(),
                62 => "x86-64".to_string(),
                183 => "AArch64".to_string(),
                243 => "RISC-V".to_string(),
                m => format!("e_machine {m}"),
            };
            return format!("{m}, not ARM");
        }
        match self.cpu_arch {
            Some(10) if self.profile == Some(b'M') => "ARMv7-M (Cortex-M3)".to_string(),
            Some(11) => "ARMv6-M (Cortex-M0/M0+)".to_string(),
            Some(12) => "ARMv6S-M (Cortex-M0/M0+)".to_string(),
            Some(13) if self.fpu => "ARMv7E-M with FPU (Cortex-M4F/M7)".to_string(),
            Some(13) => "ARMv7E-M (Cortex-M4/M7)".to_string(),
            Some(a) => {
                let profile = self.profile.map(|p| format!(", profile {}", p as char)).unwrap_or_default();
                format!("ARM, Tag_CPU_arch {a}{profile}")
            }
            None => "ARM (no .ARM.attributes)".to_string(),
        }
    }
}

fn uleb(b: &[u8], at: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*at)?;
        *at += 1;
        v |= u64::from(byte & 0x7F) << shift;
        if byte & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

/// The `aeabi` file attributes `(tag, value)` of an `.ARM.attributes` section (string values
/// skipped); `None` if it is malformed.
fn aeabi_attributes(s: &[u8]) -> Option<Vec<(u64, u64)>> {
    let mut out = Vec::new();
    if s.first() != Some(&b'A') {
        return None;
    }
    let mut at = 1;
    while at + 4 <= s.len() {
        let len = u32::from_le_bytes(s.get(at..at + 4)?.try_into().ok()?) as usize;
        let section = s.get(at..at + len)?;
        at += len.max(4);
        let vendor_end = section.get(4..)?.iter().position(|&c| c == 0)? + 4;
        if &section[4..vendor_end] != b"aeabi" {
            continue;
        }
        let mut p = vendor_end + 1;
        while p + 5 <= section.len() {
            let tag = section[p];
            let sub_len = u32::from_le_bytes(section.get(p + 1..p + 5)?.try_into().ok()?) as usize;
            let sub = section.get(p..p + sub_len)?;
            p += sub_len.max(5);
            if tag != 1 {
                continue; // section or symbol attributes
            }
            let mut q = 5;
            while q < sub.len() {
                let t = uleb(sub, &mut q)?;
                let is_string = t == 4 || t == 5 || t == 67 || (t > 32 && t % 2 == 1);
                if t == 32 {
                    uleb(sub, &mut q)?;
                }
                if is_string || t == 32 {
                    q += sub.get(q..)?.iter().position(|&c| c == 0)? + 1;
                } else {
                    out.push((t, uleb(sub, &mut q)?));
                }
            }
        }
    }
    Some(out)
}

/// Reads the architecture of the ELF `b` (see [`Arch`]).
pub fn arch(b: &[u8]) -> anyhow::Result<Arch> {
    anyhow::ensure!(b.get(..4) == Some(b"\x7fELF"), "not an ELF file");
    let machine = u16_at(b, 0x12)?;
    if machine != EM_ARM {
        return Ok(Arch { machine, cpu_arch: None, profile: None, fpu: false });
    }
    anyhow::ensure!(b.get(4) == Some(&1) && b.get(5) == Some(&1), "not a little-endian ELF32");
    let shoff = u32_at(b, 0x20)? as usize;
    let shentsize = u16_at(b, 0x2E)? as usize;
    let shnum = u16_at(b, 0x30)? as usize;
    let mut a = Arch { machine, cpu_arch: None, profile: None, fpu: false };
    for i in 0..shnum {
        let o = shoff + i * shentsize;
        // SHT_ARM_ATTRIBUTES = 0x7000_0003.
        if u32_at(b, o + 4)? != 0x7000_0003 {
            continue;
        }
        let (off, size) = (u32_at(b, o + 0x10)? as usize, u32_at(b, o + 0x14)? as usize);
        let attrs =
            b.get(off..off + size).and_then(aeabi_attributes).context(".ARM.attributes is malformed")?;
        for (tag, v) in attrs {
            match tag {
                6 => a.cpu_arch = Some(v),
                7 => a.profile = u8::try_from(v).ok().filter(|&p| p != 0),
                10 => a.fpu = v != 0,
                _ => {}
            }
        }
    }
    Ok(a)
}

/// Refuses the ELF at `path`, given as `flag`, unless it is built for `board`'s core: ARM, and
/// (when it carries `.ARM.attributes`, as every Rust and GCC build does) the board's
/// architecture. The error names `flag`, the ELF's core and the board's.
pub fn check_for_board(path: &Path, flag: &str, board: super::Board) -> anyhow::Result<()> {
    let b = std::fs::read(path).with_context(|| format!("{flag} {}", path.display()))?;
    let a = arch(&b).with_context(|| format!("{flag} {}", path.display()))?;
    let fits = a.machine == EM_ARM
        && match (board, a.cpu_arch) {
            (_, None) => true,
            (super::Board::Microbit, Some(arch)) => arch == 11 || arch == 12,
            (super::Board::Lm3s6965evb, Some(arch)) => arch == 10 && a.profile.is_none_or(|p| p == b'M'),
            (super::Board::Mps2An386, Some(arch)) => arch == 13,
        };
    anyhow::ensure!(
        fits,
        "{flag} {}: built for {}, but --board {} is a {}; build firmware-example for it \
         (cd firmware-example && cargo build --release --target {} --no-default-features \
         --features board-{})",
        path.display(),
        a.describe(),
        board.name(),
        board.core(),
        board.target(),
        board.name()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hil::Board;

    /// A minimal ELF32 with one `.ARM.attributes` section: `Tag_CPU_name`, `Tag_CPU_arch`,
    /// `Tag_CPU_arch_profile 'M'` and `Tag_FP_arch`.
    fn elf(machine: u16, cpu: &str, arch: u8, fp: u8) -> Vec<u8> {
        let mut attrs = vec![5u8];
        attrs.extend_from_slice(cpu.as_bytes());
        attrs.extend_from_slice(&[0, 6, arch, 7, b'M', 10, fp]);
        let mut sub = vec![1u8];
        sub.extend_from_slice(&(5 + attrs.len() as u32).to_le_bytes());
        sub.extend_from_slice(&attrs);
        let mut sec = vec![b'A'];
        sec.extend_from_slice(&(4 + 6 + sub.len() as u32).to_le_bytes());
        sec.extend_from_slice(b"aeabi\0");
        sec.extend_from_slice(&sub);
        let mut b = vec![0u8; 52];
        b[..6].copy_from_slice(b"\x7fELF\x01\x01");
        b[0x12..0x14].copy_from_slice(&machine.to_le_bytes());
        let sec_at = b.len();
        b.extend_from_slice(&sec);
        let shoff = b.len();
        b.extend_from_slice(&[0u8; 40]); // the null section
        let mut sh = [0u8; 40];
        sh[4..8].copy_from_slice(&0x7000_0003u32.to_le_bytes());
        sh[0x10..0x14].copy_from_slice(&(sec_at as u32).to_le_bytes());
        sh[0x14..0x18].copy_from_slice(&(sec.len() as u32).to_le_bytes());
        b.extend_from_slice(&sh);
        b[0x20..0x24].copy_from_slice(&(shoff as u32).to_le_bytes());
        b[0x2E..0x30].copy_from_slice(&40u16.to_le_bytes());
        b[0x30..0x32].copy_from_slice(&2u16.to_le_bytes());
        b
    }

    #[test]
    fn the_core_is_read_from_the_arm_attributes() {
        let m4f = arch(&elf(EM_ARM, "cortex-m4", 13, 6)).unwrap();
        assert_eq!((m4f.cpu_arch, m4f.profile, m4f.fpu), (Some(13), Some(b'M'), true));
        assert_eq!(m4f.describe(), "ARMv7E-M with FPU (Cortex-M4F/M7)");
        assert_eq!(arch(&elf(EM_ARM, "cortex-m0", 12, 0)).unwrap().describe(), "ARMv6S-M (Cortex-M0/M0+)");
        assert_eq!(arch(&elf(62, "", 0, 0)).unwrap().describe(), "x86-64, not ARM");
    }

    #[test]
    fn an_elf_for_another_core_is_refused_naming_the_flag_and_both_cores() {
        let dir = std::env::temp_dir().join(format!("sf-elf-arch-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (m4f, m0, m3) = (dir.join("m4f.elf"), dir.join("m0.elf"), dir.join("m3.elf"));
        std::fs::write(&m4f, elf(EM_ARM, "cortex-m4", 13, 6)).unwrap();
        std::fs::write(&m0, elf(EM_ARM, "cortex-m0", 12, 0)).unwrap();
        std::fs::write(&m3, elf(EM_ARM, "cortex-m3", 10, 0)).unwrap();
        let e = check_for_board(&m4f, "--elf", Board::Microbit).unwrap_err().to_string();
        assert!(e.starts_with(&format!("--elf {}: built for ARMv7E-M with FPU", m4f.display())), "{e}");
        assert!(e.contains("--board microbit is a Cortex-M0 (ARMv6-M)"), "{e}");
        assert!(check_for_board(&m0, "--with-firmware", Board::Mps2An386).is_err());
        assert!(check_for_board(&m3, "--elf", Board::Mps2An386).is_err());
        check_for_board(&m4f, "--elf", Board::Mps2An386).unwrap();
        check_for_board(&m0, "--elf", Board::Microbit).unwrap();
        check_for_board(&m3, "--elf", Board::Lm3s6965evb).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

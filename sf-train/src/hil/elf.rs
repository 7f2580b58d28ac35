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

//! What the hardware-in-the-loop step needs beyond Rust itself, checked before any work starts.
//!
//! Building `firmware-example` needs the board's Rust target (listed in `rust-toolchain.toml`,
//! so rustup normally installs it on first use); running it needs QEMU's `qemu-system-arm`; the
//! integer kernels' C peers need the ARM GCC and newlib. `sf-train demo` installs what is missing
//! the way `scripts/test.sh` does (`rustup target add`, then `apt-get update` and
//! `apt-get install`, through `sudo` unless it runs as root); `--no-install`, `sf-train hil` and
//! any machine without apt-get get one error that says exactly what to install instead of a
//! compiler error about a missing target.

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::hil::{repo_root, Board};

/// A Debian package the HIL step needs and how its presence is recognised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Package {
    /// The apt package name.
    pub apt: &'static str,
    /// What it provides, for the message.
    pub provides: &'static str,
}

/// QEMU's ARM system emulator, which runs the firmware.
pub const QEMU: Package = Package { apt: "qemu-system-arm", provides: "the qemu-system-arm emulator" };
/// The ARM GCC, for the kernels' C peers.
pub const GCC: Package = Package { apt: "gcc-arm-none-eabi", provides: "arm-none-eabi-gcc" };
/// newlib for the ARM GCC.
pub const NEWLIB: Package =
    Package { apt: "libnewlib-arm-none-eabi", provides: "newlib for arm-none-eabi-gcc" };

/// What is missing for the HIL step on one board.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Missing {
    /// Rust targets the active toolchain lacks.
    pub rust_targets: Vec<&'static str>,
    /// Debian packages whose command or files are absent.
    pub packages: Vec<Package>,
}

impl Missing {
    /// Nothing is missing.
    pub fn is_empty(&self) -> bool {
        self.rust_targets.is_empty() && self.packages.is_empty()
    }

    /// The commands that would install what is missing, one per line.
    pub fn install_commands(&self) -> Vec<String> {
        let mut out = Vec::new();
        if !self.rust_targets.is_empty() {
            out.push(format!("rustup target add {}", self.rust_targets.join(" ")));
        }
        if !self.packages.is_empty() {
            let names: Vec<&str> = self.packages.iter().map(|p| p.apt).collect();
            out.push("sudo apt-get update".into());
            out.push(format!("sudo apt-get install -y {}", names.join(" ")));
        }
        out
    }

    /// One message naming each missing piece and the commands that install it.
    pub fn explain(&self, board: Board) -> String {
        let mut what: Vec<String> =
            self.rust_targets.iter().map(|t| format!("the Rust target {t} (for {})", board.name())).collect();
        what.extend(self.packages.iter().map(|p| format!("{} (Debian package {})", p.provides, p.apt)));
        format!(
            "the hardware-in-the-loop step needs {}; install with:\n    {}\n(or run ./scripts/test.sh once, which installs them)",
            what.join(", "),
            self.install_commands().join("\n    ")
        )
    }
}

/// `name` as an executable on `PATH`, if any.
pub fn find_on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path).map(|d| d.join(name)).find(|p| is_executable(p))
}

fn is_executable(p: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        p.metadata().map(|m| m.is_file() && m.permissions().mode() & 0o111 != 0).unwrap_or(false)
    }
    #[cfg(not(unix))]
    {
        p.is_file()
    }
}

/// Whether newlib for arm-none-eabi is installed (Debian puts it in one of two places).
fn newlib_present() -> bool {
    ["/usr/lib/arm-none-eabi/newlib/libc.a", "/usr/lib/arm-none-eabi/lib/libc.a"]
        .iter()
        .any(|p| Path::new(p).is_file())
}

/// The sysroot of the toolchain that builds the firmware: `rustc` run in `firmware-example`,
/// where `rust-toolchain.toml` (in its parent) selects the toolchain, as it does for the build.
fn firmware_sysroot() -> Option<PathBuf> {
    let rustc = std::env::var_os("RUSTC").unwrap_or_else(|| "rustc".into());
    let out = Command::new(&rustc)
        .current_dir(repo_root().join("firmware-example"))
        .args(["--print", "sysroot"])
        .output()
        .ok()?;
    out.status.success().then(|| PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// What the HIL step on `board` lacks. `build` says whether the firmware will be built (else
/// only QEMU is needed).
pub fn check(board: Board, build: bool) -> Missing {
    let mut m = Missing::default();
    if build {
        let target = board.target();
        let installed =
            firmware_sysroot().is_some_and(|s| s.join("lib/rustlib").join(target).join("lib").is_dir());
        if !installed {
            m.rust_targets.push(target);
        }
    }
    if find_on_path("qemu-system-arm").is_none() {
        m.packages.push(QEMU);
    }
    if build {
        if find_on_path("arm-none-eabi-gcc").is_none() {
            m.packages.push(GCC);
        }
        if !newlib_present() {
            m.packages.push(NEWLIB);
        }
    }
    m
}

/// Fails with [`Missing::explain`] unless everything the HIL step needs is present.
pub fn require(board: Board, build: bool) -> anyhow::Result<()> {
    let m = check(board, build);
    anyhow::ensure!(m.is_empty(), "{}", m.explain(board));
    Ok(())
}

fn run(program: impl AsRef<OsStr>, args: &[&str]) -> anyhow::Result<()> {
    let program = program.as_ref();
    eprintln!("  $ {} {}", program.to_string_lossy(), args.join(" "));
    let status = Command::new(program)
        .current_dir(repo_root().join("firmware-example"))
        .env("DEBIAN_FRONTEND", "noninteractive")
        .args(args)
        .status()
        .map_err(|e| anyhow::anyhow!("cannot run {}: {e}", program.to_string_lossy()))?;
    anyhow::ensure!(status.success(), "`{} {}` failed ({status})", program.to_string_lossy(), args.join(" "));
    Ok(())
}

/// Installs what [`check`] finds missing, as `scripts/test.sh` does, then checks again. Any
/// failure ends in the one message of [`Missing::explain`].
pub fn install_missing(board: Board, build: bool) -> anyhow::Result<()> {
    let missing = check(board, build);
    if missing.is_empty() {
        return Ok(());
    }
    let explain = |why: String| anyhow::anyhow!("{why}\n{}", missing.explain(board));
    eprintln!("installing what the hardware-in-the-loop step needs:");
    if !missing.rust_targets.is_empty() {
        let mut args = vec!["target", "add"];
        args.extend(&missing.rust_targets);
        run("rustup", &args).map_err(|e| explain(e.to_string()))?;
    }
    if !missing.packages.is_empty() {
        if find_on_path("apt-get").is_none() {
            return Err(explain("this machine has no apt-get".into()));
        }
        let root = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.trim_ascii() == b"0");
        let names: Vec<&str> = missing.packages.iter().map(|p| p.apt).collect();
        let mut install = vec!["install", "-y"];
        install.extend(&names);
        let result = if root {
            run("apt-get", &["update"]).and_then(|()| run("apt-get", &install))
        } else {
            let mut sudo_install = vec!["env", "DEBIAN_FRONTEND=noninteractive", "apt-get"];
            sudo_install.extend(&install);
            run("sudo", &["apt-get", "update"]).and_then(|()| run("sudo", &sudo_install))
        };
        result.map_err(|e| explain(e.to_string()))?;
    }
    let left = check(board, build);
    anyhow::ensure!(left.is_empty(), "{}", left.explain(board));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_message_names_every_missing_piece_and_its_install_command() {
        let m = Missing { rust_targets: vec!["thumbv6m-none-eabi"], packages: vec![QEMU, NEWLIB] };
        let s = m.explain(Board::Microbit);
        assert!(s.contains("the Rust target thumbv6m-none-eabi (for microbit)"), "{s}");
        assert!(s.contains("rustup target add thumbv6m-none-eabi"), "{s}");
        assert!(s.contains("sudo apt-get install -y qemu-system-arm libnewlib-arm-none-eabi"), "{s}");
        assert!(!s.contains("gcc-arm-none-eabi"), "{s}");
        assert!(Missing::default().is_empty() && Missing::default().install_commands().is_empty());
    }

    #[test]
    fn path_lookup_finds_executables_only() {
        // `sh` is on every unix PATH; a name that cannot exist is not.
        assert!(find_on_path("sh").is_some());
        assert!(find_on_path("no-such-program-sf-train").is_none());
    }
}

//! Files the user names on the command line: checked before anything is computed, written
//! through a fresh temporary file beside them that never outlives a failure.

use std::path::{Path, PathBuf};

use anyhow::Context;

/// Checks that `path`, given as `flag`, can be written as a file: it is not a directory, and
/// its parent is a directory or can be made one (the nearest existing ancestor is a
/// directory). Nothing is created. Call it for every output before any work.
pub fn check(path: &Path, flag: &str) -> anyhow::Result<()> {
    let shown = path.display();
    anyhow::ensure!(
        path.file_name().is_some(),
        "{flag} {shown}: not a file name (give a path ending in one)"
    );
    if path.is_dir() {
        anyhow::bail!("{flag} {shown}: is a directory; give a file name (e.g. {shown}/NAME)");
    }
    let parent = path.parent().unwrap_or(Path::new(""));
    match nearest_existing_ancestor(parent) {
        Some(a) if !a.is_dir() => anyhow::bail!(
            "{flag} {shown}: {} is a file, not a directory, so {shown} cannot be created",
            a.display()
        ),
        _ => Ok(()),
    }
}

/// Checks that `dir`, given as `flag`, can be an output directory: it is one, or it and its
/// missing parents can be created (the nearest existing ancestor is a directory).
pub fn check_dir(dir: &Path, flag: &str) -> anyhow::Result<()> {
    match nearest_existing_ancestor(dir) {
        Some(a) if a.is_dir() => Ok(()),
        Some(a) if a == dir => {
            anyhow::bail!("{flag} {}: is a file; give a directory to write into", dir.display())
        }
        Some(a) => anyhow::bail!(
            "{flag} {}: {} is a file, not a directory, so {} cannot be created",
            dir.display(),
            a.display(),
            dir.display()
        ),
        None => Ok(()),
    }
}

/// `start` or its nearest ancestor that exists, as it is on disk; `None` when none does within
/// the path as given (a relative path whose first component is missing: the current directory
/// is its parent, and that is a directory).
fn nearest_existing_ancestor(start: &Path) -> Option<&Path> {
    start.ancestors().take_while(|a| !a.as_os_str().is_empty()).find(|a| std::fs::metadata(a).is_ok())
}

/// [`check`] on each `(flag, path)`, and no two naming the same file.
pub fn check_all(outputs: &[(&str, &Path)]) -> anyhow::Result<()> {
    for (i, (flag, path)) in outputs.iter().enumerate() {
        check(path, flag)?;
        if let Some((other, _)) = outputs[..i].iter().find(|(_, p)| same_file(p, path)) {
            anyhow::bail!("{flag} {}: the same file as {other}; give two different files", path.display());
        }
    }
    Ok(())
}

fn same_file(a: &Path, b: &Path) -> bool {
    let abs = |p: &Path| -> PathBuf {
        let p = if p.is_absolute() {
            p.to_path_buf()
        } else {
            std::env::current_dir().unwrap_or_default().join(p)
        };
        match (p.parent().and_then(|d| std::fs::canonicalize(d).ok()), p.file_name()) {
            (Some(d), Some(n)) => d.join(n),
            _ => p,
        }
    };
    abs(a) == abs(b)
}

/// Writes `bytes` to `path`, given as `flag`: its parent directories are created, then a fresh
/// temporary file beside it (created new, so no other file is overwritten) is renamed over
/// `path`. On any failure the temporary file is removed and the error names `flag`.
pub fn write(path: &Path, flag: &str, bytes: &[u8]) -> anyhow::Result<()> {
    use std::io::Write;
    check(path, flag)?;
    let name = path.file_name().with_context(|| format!("{flag} {}: not a file name", path.display()))?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{flag} {}: creating {}", path.display(), dir.display()))?;
    }
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".partial-{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .with_context(|| format!("{flag} {}: creating {}", path.display(), tmp.display()))?;
    let done = f.write_all(bytes).and_then(|()| f.sync_all()).and_then(|()| std::fs::rename(&tmp, path));
    if let Err(e) = done {
        let _ = std::fs::remove_file(&tmp);
        return Err(e).with_context(|| format!("{flag} {}", path.display()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("sf-outfile-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_directory_or_a_file_as_parent_is_refused_naming_the_flag() {
        let d = dir("check");
        let e = check(&d, "--golden").unwrap_err().to_string();
        assert!(e.starts_with(&format!("--golden {}: is a directory", d.display())), "{e}");
        std::fs::write(d.join("f"), "x").unwrap();
        let e = check(&d.join("f/x.sfb"), "--out").unwrap_err().to_string();
        assert!(e.contains("--out") && e.contains("is a file, not a directory"), "{e}");
        // A missing parent is fine (it is created), and so is a plain name.
        check(&d.join("new/sub/x.sfb"), "--out").unwrap();
        check(Path::new("x.sfb"), "--out").unwrap();
        let e = check_dir(&d.join("f"), "--out").unwrap_err().to_string();
        assert!(e.contains("--out") && e.contains("is a file; give a directory"), "{e}");
        check_dir(&d.join("new/dir"), "--out").unwrap();
        let e = check_all(&[("--out", &d.join("a.json")), ("--golden", &d.join("./a.json"))]).unwrap_err();
        assert!(e.to_string().contains("the same file as --out"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_failed_write_leaves_no_temporary_file() {
        let d = dir("write");
        std::fs::create_dir_all(d.join("taken")).unwrap();
        let e = write(&d.join("taken"), "--out", b"abc").unwrap_err().to_string();
        assert!(e.contains("--out"), "{e}");
        write(&d.join("sub/ok.bin"), "--out", b"abc").unwrap();
        assert_eq!(std::fs::read(d.join("sub/ok.bin")).unwrap(), b"abc");
        let left: Vec<_> =
            std::fs::read_dir(d.join("sub")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, [std::ffi::OsString::from("ok.bin")]);
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2);
        std::fs::remove_dir_all(&d).unwrap();
    }
}

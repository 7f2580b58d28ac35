//! What the HIL tests share: the repository's paths and the README's size figures.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::path::PathBuf;

use sf_train::hil::Board;

/// A path in the repository.
pub fn repo(path: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// How far a measured size may sit from the README's figure: 0.5 %. The same sources build a
/// few bytes larger or smaller in another folder (a clone's path enters the crates' hashes and so
/// the code layout: 4 B on the M4F default build and 28 B on its universal build between three
/// clones), so an exact figure would hold only in the folder that measured it.
pub fn near_readme(measured: u64, readme: u64) -> bool {
    measured.abs_diff(readme) * 200 <= readme
}

/// The README's flash figure for `board`'s model-less build with a feature, from the sentence
/// that follows `anchor` ("… the firmware takes A B on the M4F, B B on the M3 and C B on the
/// M0.").
pub fn readme_feature_flash(anchor: &str, board: Board) -> u64 {
    let readme =
        std::fs::read_to_string(repo("README.md")).unwrap().split_whitespace().collect::<Vec<_>>().join(" ");
    let from = readme.find(anchor).unwrap_or_else(|| panic!("the README has no {anchor:?}"));
    let text = &readme[from..];
    let parts: Vec<u64> = text[..text.find(" on the M0.").expect("… on the M0.")]
        .split(" B on the ")
        .take(3)
        .map(|s| s.trim_end_matches(" B"))
        .map(|s| {
            s.rsplit(|c: char| !(c.is_ascii_digit() || c == ' '))
                .next()
                .unwrap()
                .replace(' ', "")
                .parse()
                .unwrap()
        })
        .collect();
    parts[match board.name() {
        "mps2-an386" => 0,
        "lm3s6965evb" => 1,
        _ => 2,
    }]
}

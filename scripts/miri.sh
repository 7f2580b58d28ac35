#!/usr/bin/env bash
# sf-infer's tests under miri (the Rust interpreter that checks for undefined behaviour):
#   1. `cargo +nightly miri test -p sf-infer`: the no_std build's unit tests and doctests;
#   2. the same with `--all-features`: every integration test (blob rejection, wire, folding,
#      properties, seed examples) and the `std`-only writer and quantizer.
# Installs the nightly toolchain's miri and rust-src components if they are missing.
#
# PROPTEST_CASES=8 bounds the property tests (proptest's default is 256 cases per property;
# miri runs roughly 100x slower than native code), so the run takes minutes, not hours. It
# only shrinks how many random inputs each property sees under miri; the native
# `cargo test` still runs the full count. Override with PROPTEST_CASES=N scripts/miri.sh.
set -euo pipefail
cd "$(dirname "$0")/.."

rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
rustup component add miri rust-src --toolchain nightly
cargo +nightly miri setup

export PROPTEST_CASES=${PROPTEST_CASES:-8}
# proptest would write failure files into the source tree; under miri it cannot anyway
# (isolation), so keep its regression file read-only.
export PROPTEST_DISABLE_FAILURE_PERSISTENCE=1
# miri's isolation hides the host environment from the tests unless a variable is forwarded.
export MIRIFLAGS="${MIRIFLAGS:-} -Zmiri-env-forward=PROPTEST_CASES -Zmiri-env-forward=PROPTEST_DISABLE_FAILURE_PERSISTENCE"

step() { printf '\n==> %s\n' "$*"; }
start=$(date +%s)
step "cargo +nightly miri test -p sf-infer"
cargo +nightly miri test -p sf-infer
mid=$(date +%s)
step "cargo +nightly miri test -p sf-infer --all-features (PROPTEST_CASES=$PROPTEST_CASES)"
cargo +nightly miri test -p sf-infer --all-features
end=$(date +%s)
echo
echo "miri: clean; default features $((mid - start)) s, all features $((end - mid)) s"

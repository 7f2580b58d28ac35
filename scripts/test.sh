#!/usr/bin/env bash
# The full test suite: what CI runs, and what a developer runs before pushing.
# Installs what it needs (the thumb targets, QEMU), so it works on a fresh machine.
set -euo pipefail
cd "$(dirname "$0")/.."

# Each step prints its name, and the previous step's wall time, so a slow step shows in CI's log.
suite_start=$SECONDS
step_start=$SECONDS
step_name=""
step_end() {
    [ -n "$step_name" ] && printf '<== %s: %d s (suite %d s)\n' "$step_name" $((SECONDS - step_start)) $((SECONDS - suite_start))
    return 0
}
step() {
    step_end
    step_name=$*
    step_start=$SECONDS
    printf '\n==> %s\n' "$*"
}
# Checks skipped because something outside the repository is missing; named in the closing line.
skipped=0

THUMB_TARGETS=(thumbv6m-none-eabi thumbv7m-none-eabi thumbv7em-none-eabihf)

step "install toolchain pieces"
rustup target add "${THUMB_TARGETS[@]}"
rustup component add rustfmt clippy
# The HIL tests run the firmware under QEMU (Debian's qemu-system-arm); the integer kernels build
# C peers with the ARM GCC and newlib. `sf-train demo` checks for the same three packages.
if ! command -v qemu-system-arm >/dev/null || ! command -v arm-none-eabi-gcc >/dev/null \
    || ! { [ -f /usr/lib/arm-none-eabi/newlib/libc.a ] || [ -f /usr/lib/arm-none-eabi/lib/libc.a ]; }; then
    SUDO=$([ "$(id -u)" -eq 0 ] && echo "" || echo sudo)
    $SUDO apt-get update
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi
fi
qemu-system-arm --version | head -1
arm-none-eabi-gcc --version | head -1
# The sweep's Slurm backend is tested against a real one-node Slurm (scripts/slurm-test.sh).
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null \
    || ! command -v munged >/dev/null; then
    SUDO=$([ "$(id -u)" -eq 0 ] && echo "" || echo sudo)
    $SUDO apt-get update
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y slurmctld slurmd slurm-client munge
fi

# The SF-DQN update is checked against a PyTorch twin (sf-train/tests/torch_twin.rs). PyPI's Linux
# wheel is the CUDA build, about 5 GB with its packages; installed once per machine.
if ! python3 -c "import torch" 2>/dev/null; then
    python3 -m pip install --quiet torch
fi
python3 -c "import torch; print('torch', torch.__version__)"

step "format"
# A merge's conflict markers left in any tracked file.
if git grep -nE '^(<<<<<<< |>>>>>>> )' -- . ':!*.proptest-regressions'; then
    echo "conflict markers in tracked files (above)" >&2
    exit 1
fi
cargo fmt --all --check
(cd firmware-example && cargo fmt --check)
(cd bench/cmsis-peer && cargo fmt --check)
(cd python && cargo fmt --check)

step "clippy (host workspace, all features)"
cargo clippy --workspace --all-targets --all-features -- -D warnings

step "tests (host workspace, all features)"
test_log=$(mktemp)
cargo test --workspace --all-features 2>&1 | tee "$test_log"

step "python: pip install ./python (maturin, abi3 wheel), clippy on the extension, pytest"
# The Python package is a user's path into the toolkit, so it is installed the way a user does
# (pip, which builds the extension with maturin), then tested from outside the source tree so
# that the installed package, not python/sf_gpi, is what the tests import. The extension's Rust
# build uses the workspace's target directory, so CI caches one directory and a rebuild after a
# change recompiles the extension crate alone; its dependency tree is compiled once more than the
# workspace's (numpy's ndarray adds features to num-complex and matrixmultiply, so candle,
# nalgebra and rapier2d get other fingerprints).
python3 -m pip install --quiet maturin gymnasium numpy pytest safetensors
CARGO_TARGET_DIR="$PWD/target" python3 -m pip install --quiet --force-reinstall --no-deps ./python
(cd python && CARGO_TARGET_DIR="$PWD/../target" cargo clippy --release --all-targets --quiet -- -D warnings)
py_xml=$(mktemp)
py_rc=0
(cd "$(mktemp -d)" && SF_TRAIN="$OLDPWD/target/debug/sf-train" \
    python3 -m pytest -q -p no:cacheprovider "$OLDPWD/python/tests" --junitxml="$py_xml") || py_rc=$?
[ "$py_rc" -eq 0 ] || { echo "pytest failed (exit $py_rc)" >&2; exit "$py_rc"; }

step "feature sets: each crate's default features, and each feature on its own"
# The run above builds everything with --all-features; a user of the crate gets its defaults,
# so those are tested in full, and every other feature alone is at least compiled with its tests.
cargo test -p sf-infer 2>&1 | tee -a "$test_log" | grep -E '^(test result|error)'
for f in universal continuous signature std peer-access; do
    cargo check -p sf-infer --tests --no-default-features --features "$f" --quiet
done
echo "feature sets checked: sf-infer default (tested), universal, continuous, signature, std, peer-access (firmware-example's below)"

step "sf-infer on every thumb target, default features: no std anywhere in its tree"
for t in "${THUMB_TARGETS[@]}"; do
    cargo build -p sf-infer --release --target "$t"
done
# No dependency of the device build may enable std or alloc.
if cargo tree -p sf-infer --target thumbv6m-none-eabi -e no-dev,features --prefix none \
    | grep -E 'feature "(std|alloc|use-std)"'; then
    echo "sf-infer's default dependency tree enables std or alloc" >&2
    exit 1
fi

step "firmware-example: clippy for each board, and each feature alone on its board (the HIL tests ran the builds)"
# One clippy per set: the dependencies' check builds are shared, so each set costs only the
# firmware crate itself.
(
    cd firmware-example
    cargo clippy --release --quiet -- -D warnings
    cargo clippy --release --quiet --no-default-features --features board-mps2-an386,unsigned -- -D warnings
    cargo clippy --release --quiet --target thumbv7m-none-eabi --no-default-features --features board-lm3s6965evb -- -D warnings
    cargo clippy --release --quiet --target thumbv6m-none-eabi --no-default-features --features board-microbit -- -D warnings
    for f in f32-baseline update universal continuous signed flash-selftest; do
        cargo clippy --release --quiet --features "$f" -- -D warnings
    done
    for f in update,unsigned universal continuous flash-selftest update,signed; do
        cargo clippy --release --quiet --target thumbv6m-none-eabi --no-default-features --features "board-microbit,$f" -- -D warnings
    done
    echo "firmware-example clippy-clean: 3 boards; the M4F signed (default) and unsigned; f32-baseline, update, universal, continuous, signed, flash-selftest alone (M4F) and update+unsigned, universal, continuous, flash-selftest, update+signed (M0)"
)

step "kernels: the shipped firmware runs the assembly kernels (disassembly check)"
./scripts/check-kernels.sh

step "CMSIS-NN peer: the same network through CMSIS-NN's kernels, checked against sf-infer on the device"
# Needs Arm's CMSIS-NN tree ($CMSIS_NN or ../shared/peers/cmsis-nn): without it the script
# exits 77 and the check counts as 3 skipped (one per board), except under CI=true.
peer_rc=0
./scripts/cmsis-peer.sh || peer_rc=$?
case $peer_rc in
    0) ;;
    77) skipped=$((skipped + 3)) ;;
    *) exit "$peer_rc" ;;
esac

step "no-panic proof: a probe calling sf-infer's whole public API must link without a panic handler"
./scripts/no-panic.sh

step "fuzz smoke run: 60 s per target (the recorded 10-minute runs are in bench/results/fuzz.md)"
./scripts/fuzz.sh 60

step "sf-infer as published: rustdoc -D warnings per feature set, the docs.rs build, cargo publish --dry-run"
# After the fuzz step, which installs the nightly toolchain the docs.rs build uses.
./scripts/crate-checks.sh

step "sweep on a real Slurm: one node on localhost, 2 configs x 2 seeds of the smoke sweep"
# The daemons run as root (through sudo for another user); the jobs run the sf-train that the
# tests above built.
SUDO=$([ "$(id -u)" -eq 0 ] && echo "" || echo sudo)
$SUDO env SF_TRAIN="$PWD/target/debug/sf-train" ./scripts/slurm-test.sh

echo
step_end
# One closing line for the whole suite, summed over every cargo test binary and the pytest run
# (its JUnit XML totals), plus the checks skipped above for want of something outside the
# repository.
read -r py_tests py_failed py_skipped < <(python3 - "$py_xml" <<'PY'
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
suites = [root] if root.tag == "testsuite" else list(root.iter("testsuite"))
total = lambda k: sum(int(s.get(k, 0)) for s in suites)
print(total("tests"), total("failures") + total("errors"), total("skipped"))
PY
)
awk -v skipped="$skipped" -v pyt="$py_tests" -v pyf="$py_failed" -v pys="$py_skipped" \
    '/^test result:/ { p += $4; f += $6; s += $8 }
    END { printf "tests: %d passed, %d failed, %d skipped\n", p + pyt - pyf - pys, f + pyf, s + skipped + pys }' "$test_log"

#!/usr/bin/env bash
# Fuzzes sf-infer with cargo-fuzz (libFuzzer, nightly, AddressSanitizer): each target for
# SECONDS (default 60, the CI smoke run; the recorded runs in bench/results/fuzz.md used 600).
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]     targets: blob_parser frame_decoder gpi update (default: all)
#
# Installs what it needs (the nightly toolchain, cargo-fuzz from crates.io), writes the seed
# corpora (fuzz/examples/seed_corpus.rs: the shipped models/*.sfb and frames of every message
# kind encoded by sf_infer::wire::encode) into fuzz/corpus/<target>/, which also keeps what the
# fuzzer finds between runs (gitignored). Prints the executions of each target and exits
# non-zero if any target crashed; the crashing input is in fuzz/artifacts/<target>/, replay it
# with `cargo +nightly fuzz run <target> <file>` and shrink it with `cargo +nightly fuzz tmin`.
set -euo pipefail
cd "$(dirname "$0")/../fuzz"

secs=${1:-60}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(blob_parser frame_decoder gpi update)

rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
cargo +nightly fuzz --version >/dev/null 2>&1 || cargo install cargo-fuzz --locked

echo "==> seed corpora"
cargo +nightly run --quiet --release --example seed_corpus
echo "==> build fuzz targets"
cargo +nightly fuzz build

mkdir -p artifacts
# libFuzzer runs one thread per target, so the targets run side by side, as many at once as
# there are cores (FUZZ_JOBS overrides): the same seconds per target, less wall time.
jobs=${FUZZ_JOBS:-$(nproc)}
fuzz_one() {
    local t=$1 log="artifacts/$1.log"
    # -timeout: an input that runs for more than 10 s is a hang and fails the run like a crash.
    if cargo +nightly fuzz run "$t" "corpus/$t" -- \
        -max_total_time="$secs" -timeout=10 -print_final_stats=1 >"$log" 2>&1; then
        echo ok >"artifacts/$t.status"
    else
        echo crash >"artifacts/$t.status"
    fi
}
running=0
for t in "${targets[@]}"; do
    echo "==> fuzz $t for ${secs}s"
    rm -f "artifacts/$t.status"
    fuzz_one "$t" &
    running=$((running + 1))
    if [ "$running" -ge "$jobs" ]; then
        wait -n
        running=$((running - 1))
    fi
done
wait

summary=()
failed=0
for t in "${targets[@]}"; do
    log="artifacts/$t.log"
    if [ "$(cat "artifacts/$t.status" 2>/dev/null)" = ok ]; then
        result="no crash"
    else
        result="CRASH (see fuzz/$log and fuzz/artifacts/$t/)"
        failed=1
        grep -E 'panicked|ERROR|SUMMARY|Test unit written' "$log" | head -5 || true
    fi
    execs=$(awk '/stat::number_of_executed_units/ { print $2 }' "$log" | tail -1)
    cov=$(grep -oE 'cov: [0-9]+' "$log" | tail -1 | cut -d' ' -f2)
    corpus=$(find "corpus/$t" -type f | wc -l)
    summary+=("$(printf '%-14s %12s execs in %5ss  cov %6s  corpus %5s  %s' "$t" "${execs:-?}" "$secs" "${cov:-?}" "$corpus" "$result")")
done

echo
printf '%s\n' "${summary[@]}"
exit "$failed"

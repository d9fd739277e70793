#!/usr/bin/env bash
# Fuzz the USB protocol decoders for a bounded time.
#   crates/skelfuse-usb/fuzz/run.sh [SECONDS]     (default 60)
# With cargo-fuzz and a nightly toolchain (cargo install cargo-fuzz; rustup toolchain install
# nightly) this runs the libFuzzer target `decode`. Without them it runs the stable, bounded
# random-and-mutated-bytes test instead, with more iterations, so the check still happens.
set -euo pipefail
seconds="${1:-60}"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
if cargo fuzz --version >/dev/null 2>&1 && rustup run nightly rustc --version >/dev/null 2>&1; then
    cd "$here"
    mkdir -p corpus/decode
    exec cargo +nightly fuzz run decode corpus/decode -- -max_total_time="$seconds" -max_len=4096 -rss_limit_mb=1024
fi
echo "cargo-fuzz or nightly missing: running the stable bounded fuzz test instead" >&2
cd "$here/.."
SKELFUSE_FUZZ_ITERATIONS="${SKELFUSE_FUZZ_ITERATIONS:-$((seconds * 20000))}" \
    exec cargo test -p skelfuse-usb --release --test random_bytes -- --nocapture

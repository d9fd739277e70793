#!/bin/sh
# Fuzz the wire decoder for SECONDS (default 60), starting from the valid frames in seeds/.
# Needs nightly and cargo-fuzz: cargo install cargo-fuzz; rustup toolchain install nightly.
set -e
cd "$(dirname "$0")"
mkdir -p corpus/wire_decode
cargo +nightly fuzz run wire_decode corpus/wire_decode seeds -- -max_total_time="${1:-60}" -max_len=70000 -rss_limit_mb=1024

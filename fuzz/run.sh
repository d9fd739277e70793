#!/bin/sh
# Fuzz the wire decoder for SECONDS (default 60) on a seed corpus of valid frames made by the tests.
# Needs nightly and cargo-fuzz: cargo install cargo-fuzz; rustup toolchain install nightly.
set -e
cd "$(dirname "$0")"
mkdir -p corpus/wire_decode
cargo +nightly fuzz run wire_decode corpus/wire_decode -- -max_total_time="${1:-60}" -max_len=70000 -rss_limit_mb=1024

#!/bin/sh
# Fuzz the core's parsers for SECONDS each (default 60): the wire decoder (from the valid frames in
# seeds/) and the K4ABT CSV number parser. Give target names after SECONDS to run only those.
# Needs nightly and cargo-fuzz: cargo install cargo-fuzz; rustup toolchain install nightly.
set -e
cd "$(dirname "$0")"
seconds="${1:-60}"
[ $# -gt 0 ] && shift
targets="${*:-wire_decode delimited_parse}"
for target in $targets; do
    mkdir -p "corpus/$target"
    seeds=""
    [ "$target" = wire_decode ] && seeds=seeds
    cargo +nightly fuzz run "$target" "corpus/$target" $seeds -- -max_total_time="$seconds" -max_len=70000 -rss_limit_mb=1024
done

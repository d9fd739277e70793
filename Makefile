# One task runner: the README's commands and CI are these targets.
PYTHON ?= python3
PYTEST_ARGS ?= -q

.PHONY: help install wheel wheel-manylinux2014 lint test test-rust test-python test-simd-paths bench bench-rust bench-python demo fuzz clean

help:  ## list the targets
	@grep -E '^[a-z-]+:.*##' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

install:  ## build the Rust extension (release) and install skelfuse editable, with the test tools
	$(PYTHON) -m pip install -e ".[test]"

# The wheel users install without a Rust toolchain: abi3 (one wheel for every CPython >= 3.10),
# manylinux_2_34 (the oldest glibc a build on this machine's glibc 2.36 allows: maturin and auditwheel
# check the symbol versions; manylinux2014 would need zig or the manylinux image), SIMD kernels
# chosen at run time. The same cargo build as `make install`'s, so after it this takes 1 s.
WHEEL_COMPAT ?= manylinux_2_34

wheel:  ## build the manylinux abi3 wheel into dist/ (pip install dist/skelfuse-*.whl needs no Rust)
	@$(PYTHON) -m maturin --version >/dev/null 2>&1 || $(PYTHON) -m pip install "maturin>=1.7,<2"
	$(PYTHON) -m maturin build --release --compatibility $(WHEEL_COMPAT) --out dist

# For glibc >= 2.17 (manylinux2014: RHEL 7/8, Ubuntu 18.04/20.04) maturin links with zig (from PyPI).
# A zig build shares no artifacts with the native one, so it has its own target dir: a cold build
# the first time (59 s to 1 min 53 s measured on 2 cores, as busy as the machine was), incremental after.
wheel-manylinux2014:  ## the same wheel for glibc >= 2.17, linked with zig (pip installs ziglang)
	$(PYTHON) -m pip install -q "maturin>=1.7,<2" "ziglang>=0.13,<0.16"
	$(PYTHON) -m maturin build --release --zig --compatibility manylinux2014 --out dist --target-dir target/zig

# Lints, first after the install so that their failures show in seconds: clippy with warnings as
# errors (the crates' [workspace.lints] deny unwrap/expect/panic), ruff and mypy as pyproject.toml
# configures them. No `cargo fmt --check`: the project's Rust is not rustfmt-formatted.
lint:  ## clippy (-D warnings), ruff and mypy; the tools come with `make install` (the [test] extra)
	cargo clippy --workspace --all-targets -- -D warnings
	$(PYTHON) -m ruff check python tests benches
	$(PYTHON) -m mypy

test: install lint wheel test-rust test-python test-simd-paths  ## lint, then every test: Rust (cargo test) and Python (pytest), on every SIMD path
# tests/test_wheel.py installs the wheel just built (expanded when pytest starts, after `wheel`).
test: export SKELFUSE_WHEEL = $(firstword $(shell ls -t dist/skelfuse-*.whl 2>/dev/null))

test-rust:  ## cargo test for the whole workspace
	cargo test --workspace

test-python:  ## pytest (exit code 5, "no tests collected", is an error here too)
	$(PYTHON) -m pytest $(PYTEST_ARGS)

# SKELFUSE_SIMD is read once per process, so each other path the CPU runs gets its own processes:
# the core's tests and the Python tests marked `kernels` (the suites above ran the default path).
test-simd-paths:  ## the kernel tests again on every other SIMD path this CPU runs (SKELFUSE_SIMD)
	@paths="$$(env -u SKELFUSE_SIMD $(PYTHON) -c 'import skelfuse as sf; c = sf.cpu_features(); print(" ".join(p for p in c["supported"] if p != c["path"]))')"; \
	echo "SIMD paths this CPU runs besides the default: $${paths:-none}"; \
	for p in $$paths; do \
		echo "== SKELFUSE_SIMD=$$p"; \
		SKELFUSE_SIMD=$$p cargo test -p skelfuse-core --lib || exit 1; \
		SKELFUSE_SIMD=$$p $(PYTHON) -m pytest $(PYTEST_ARGS) -m kernels || exit 1; \
	done

bench: bench-rust bench-python  ## every benchmark, side by side with its references

bench-rust:  ## criterion benches of each pipeline stage
	cargo bench -p skelfuse-core --bench pipeline

bench-python:  ## fuse() against NumPy and onnxruntime, with the FLOP bound
	$(PYTHON) -m pip install -q -e ".[bench]"
	$(PYTHON) benches/bench_fuse.py

demo:  ## the main job, no camera needed
	skelfuse demo

fuzz:  ## libFuzzer on every parser, 60 s each (needs cargo-fuzz and a nightly toolchain)
	sh fuzz/run.sh 60
	crates/skelfuse-usb/fuzz/run.sh 60

clean:
	cargo clean
	rm -rf python/skelfuse/_core*.so .pytest_cache dist

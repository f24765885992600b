# Two commands set everything up on a fresh Debian 12 machine with the Rust toolchain:
#   make demo   installs what is missing, builds, and plays the benchmark phrase in the twin
#   make test   installs what is missing, builds, checks formatting, lints and import cycles,
#               and runs the whole test suite
SHELL := /bin/bash
CARGO_TARGET_DIR ?= $(HOME)/.cache/guqin-target
export CARGO_TARGET_DIR
BIN := $(CARGO_TARGET_DIR)/debug

.PHONY: demo test build lint deps check-scores

deps:
	@scripts/install-deps.sh

build: deps
	cargo build --workspace --bins

demo: build
	@scripts/demo.sh "$(BIN)"

test: build lint
	cargo test --workspace --no-fail-fast

# The formatting rule (rustfmt.toml), clippy's lints and one direction of imports between the
# modules of every crate, as CI checks them.
lint: deps
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings
	python3 scripts/module-cycles.py

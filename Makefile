# Two commands set everything up on a fresh Debian 12 machine with the Rust toolchain:
#   make demo   installs what is missing, builds, and plays the benchmark phrase in the twin
#   make test   installs what is missing, builds, checks formatting, lints and import cycles,
#               and runs the test suite's fast tier (cargo-nextest), ending with the slowest tests
# and one more for the long runs:
#   make soak   the tests at full scale, the soak-only tests, a minute of fuzzing per input
#               edge and a whole piece live
SHELL := /bin/bash
CARGO_TARGET_DIR ?= $(HOME)/.cache/guqin-target
export CARGO_TARGET_DIR
BIN := $(CARGO_TARGET_DIR)/debug
# Where nextest leaves its JUnit report (the workspace's target/ or the build's).
JUNIT = $$(ls -t target/nextest/$(1)/junit.xml $(CARGO_TARGET_DIR)/nextest/$(1)/junit.xml 2>/dev/null | head -n 1)

.PHONY: demo test soak build lint deps nextest

deps:
	@scripts/install-deps.sh

# The test runner, built once into its own folder if the machine has none.
nextest:
	@cargo nextest --version >/dev/null 2>&1 || \
	  cargo install cargo-nextest --locked --target-dir $(HOME)/.cache/cargo-nextest-build

build: deps
	cargo build --workspace --bins

demo: build
	@scripts/demo.sh "$(BIN)"

test: build lint nextest
	@status=0; cargo nextest run --workspace || status=$$?; \
	  python3 scripts/slowest.py "$(call JUNIT,default)"; exit $$status

soak: build nextest
	@status=0; GUQIN_SOAK=1 cargo nextest run --workspace --profile soak --run-ignored all \
	  -E 'not test(=stack::a_stalled_foxglove_viewer_against_none_gate_latency) & not test(=ros2::the_ros2_bridge_on_against_off_gate_latency)' \
	  || status=$$?; \
	  python3 scripts/slowest.py "$(call JUNIT,soak)"; [ $$status -eq 0 ] || exit $$status
	"$(BIN)/guqin-fuzz" all --seconds 60
	GUQIN_SOAK=1 bench/whole-piece.sh

# The formatting rule (rustfmt.toml), clippy's lints and one direction of dependencies between
# the modules of every crate at every depth, as CI checks them.
lint: deps
	cargo fmt --all --check
	cargo clippy --workspace --all-targets -- -D warnings
	python3 scripts/module-cycles.py --self-test
	python3 scripts/module-cycles.py

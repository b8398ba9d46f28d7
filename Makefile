# Two entry points for a fresh Debian machine (both install what they need first):
#   make demo   the main job: collect a small dataset, train briefly, evaluate
#   make test   the test suite (release mode: candle is ~90x slower in debug)

.PHONY: setup build demo test lint bench

setup:
	@scripts/setup

build: setup
	cargo build --release

demo: build
	scripts/demo

test: setup
	cargo test --release

lint: setup
	cargo fmt --check
	cargo clippy --release --all-targets -- -D warnings

bench: build
	target/release/reg bench

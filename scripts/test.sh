#!/usr/bin/env bash
# README command (b): set up whatever is missing, build, run every test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
# Service binaries first: the system tests start them as real processes.
cargo build --workspace --bins --locked
cargo test --workspace --locked -- --test-threads=2

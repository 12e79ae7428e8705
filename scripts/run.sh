#!/usr/bin/env bash
# README command (a): set up whatever is missing, build, and run the main
# job: the simulated all-in-one setup (deploy/sim.toml).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
cargo build --workspace --bins --locked
target="${CARGO_TARGET_DIR:-target}"
exec "$target/debug/vnav" launch deploy/sim.toml "$@"

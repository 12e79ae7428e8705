#!/usr/bin/env bash
# README command (a): set up whatever is missing, build (release: the simulated flight runs
# in real time), and run the main job: the hall mission flown end to end on VO in the
# simulated all-in-one setup (deploy/missions/hall.toml over deploy/sim.toml). Extra
# arguments go to `vnav fly` (e.g. --lockstep for faster than real time, --truth).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
source scripts/env.sh
cargo build --release --workspace --bins --locked
target="${CARGO_TARGET_DIR:-target}"
exec "$target/release/vnav" fly deploy/missions/hall.toml "$@"

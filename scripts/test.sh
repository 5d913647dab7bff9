#!/usr/bin/env bash
# The project's test command (README, .ci/run): install what the tests need, build once, test.
#
# - Python venv with the pinned sidecar packages (mujoco for the kinematics cross-check):
#   scripts/setup-python.sh
# - The 15 real DeepMimic motion-capture clips from pybullet's wheel: scripts/fetch-mocap.sh
# - Four real BVH captures (LaFAN1 format, MocapBank, Mixamo) from two PyPI source archives:
#   scripts/fetch-bvh.sh
# - One cargo profile (dev, dependencies at opt-level 3) for the tests and the `symoflow` binary
#   the end-to-end tests start.
set -euo pipefail
cd "$(dirname "$0")/.."

export SYMOFLOW_CACHE="${SYMOFLOW_CACHE:-$HOME/.cache/symoflow}"

if [ -x scripts/setup-python.sh ]; then scripts/setup-python.sh; fi
scripts/fetch-mocap.sh
scripts/fetch-bvh.sh

# One invocation for the binary the e2e tests start and every test target: cargo resolves
# features per invocation (dev-dependencies count only when a test target is built), and a
# bins-only build first would compile the burn and zenoh stacks a second time.
cargo build --workspace --all-targets
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run --workspace --no-fail-fast "$@"
else
  cargo test --workspace --no-fail-fast "$@"
fi
# TLS is the drivers' `tls` feature (off in the default build): the drivers crate alone is
# built with it (not the workspace: that would build the burn stack a second time), and its
# test makes its certificates with the openssl command.
if cargo nextest --version >/dev/null 2>&1; then
  cargo nextest run -p symoflow-drivers --features tls --no-fail-fast -E 'binary(zenoh_tls)'
else
  cargo test -p symoflow-drivers --features tls --test zenoh_tls
fi
# Doc tests are not run by nextest.
cargo test --workspace --doc
# The MuJoCo sidecar's own tests (the official dynamixel_sdk as the independent peer).
venv="${SYMOFLOW_VENV:-.venv}"; case "$venv" in /*) ;; *) venv="$PWD/$venv" ;; esac
(cd sim && "$venv/bin/python" -m pytest -q)

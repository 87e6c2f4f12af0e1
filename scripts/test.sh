#!/usr/bin/env bash
# Run every test of fbsfast on a fresh machine (Rust toolchain, Python >= 3.10
# with pip): install the package with its test extras (one optimised build),
# the Rust unit tests of the core (the same release profile, so faer is not
# compiled twice), then pytest against the installed package.
set -euo pipefail
cd "$(dirname "$0")/.."

python3 -m pip install --quiet ".[test]"
cargo test --release -p fbsfast-core
# pytest runs from the repository root: the sources live under python/, so
# `import fbsfast` is the installed package (with its compiled core).
python3 -m pytest -q tests "$@"

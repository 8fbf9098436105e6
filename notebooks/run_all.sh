#!/usr/bin/env bash
# Executes every notebook in this folder headless with the evcxr REPL, in order, and stops at the
# first failing cell (exit status 1). Installs evcxr_repl when it is missing (about 10 minutes).
#   bash notebooks/run_all.sh
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v evcxr >/dev/null 2>&1; then
    echo "evcxr not found: installing evcxr_repl (cargo install evcxr_repl --locked)"
    cargo install evcxr_repl --locked
fi
cargo run --release --example run_notebooks -- notebooks/0*.ipynb

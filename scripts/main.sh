#!/usr/bin/env bash
# README command 1: set up the venv, then run the demo (initialise a
# bent-over goal, print validity and leg forces) in a private network
# namespace. Extra arguments go to `assembler demo`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh
exec bash scripts/netns.sh assembler demo "$@"

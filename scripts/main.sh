#!/usr/bin/env bash
# README command 1: set up the venv, then run the main job in a private
# network namespace: the simulated Assembler (leg driver + simulator, state
# node, planner, one process each) plans a force-optimal pose and a
# trust-region trajectory to a bent-over pose and executes it, printing the
# progress and a summary; forces.png and nodes.log go to main_job/.
# Extra arguments go to `python -m assembler_ros.main_job` (--goal, --method, --out).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh
exec bash scripts/netns.sh python -m assembler_ros.main_job "$@"

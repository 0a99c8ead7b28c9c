#!/usr/bin/env bash
# README command 2: set up the venv, then run the test suite in a private
# network namespace (tests start ROS 2 nodes). Extra arguments go to pytest,
# e.g. `bash scripts/test.sh -q -k package`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh
rc=0
bash scripts/netns.sh python -m pytest "$@" || rc=$?
if [ "$rc" -eq 5 ]; then
  # pytest's "no tests collected": a green run that tested nothing is a bug
  # (a bad -k, a broken testpaths), so fail loudly.
  echo "[test] FAILED: pytest collected no tests (exit 5); check the -k/path arguments and test/" >&2
  exit 1
fi
exit "$rc"

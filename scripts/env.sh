# shellcheck shell=bash
# Set up (once) and activate the project's virtualenv in <repo>/.venv.
#
#   source scripts/env.sh     # what scripts/main.sh and scripts/test.sh do
#   bash scripts/env.sh       # just install / check
#
# Installs requirements.txt (ROS 2 Jazzy comes as PyPI wheels here, so no
# /opt/ros sourcing is needed) and then this package in editable mode, so
# modules added under assembler_ros/ are picked up without a reinstall.
# A stamp (hash of requirements.txt, setup.py, package.xml) makes a second
# run instant; edit any of those files and the next run reinstalls.

_assembler_env() {
  local root venv py stamp want log
  root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)" || return 1
  venv="$root/.venv"
  py="${PYTHON:-python3}"
  stamp="$venv/.assembler-env-stamp"
  log="$venv/pip-install.log"

  if [ ! -x "$venv/bin/python" ]; then
    echo "[env] creating .venv ($("$py" --version 2>&1))"
    "$py" -m venv "$venv" || {
      echo "[env] '$py -m venv' failed (on Debian: apt-get install python3-venv)" >&2
      return 1
    }
  fi

  # The venv's interpreter is part of the key: a rebuilt venv must reinstall.
  want="$({ cat "$root/requirements.txt" "$root/setup.py" "$root/package.xml"
            "$venv/bin/python" -VV; } | sha256sum | cut -d' ' -f1)" || return 1

  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    echo "[env] up to date"
  else
    rm -f "$stamp"
    echo "[env] installing requirements.txt (log: .venv/pip-install.log)"
    : >"$log"
    if ! "$venv/bin/python" -m pip install --progress-bar off \
          -r "$root/requirements.txt" >>"$log" 2>&1; then
      echo "[env] pip install -r requirements.txt FAILED; last lines of $log:" >&2
      tail -n 40 "$log" >&2
      return 1
    fi
    echo "[env] installing assembler_ros (editable)"
    # --no-build-isolation: build with the venv's setuptools instead of
    # fetching the newest one into a throw-away build env on every change.
    if ! "$venv/bin/python" -m pip install --progress-bar off --no-deps \
          --no-build-isolation -e "$root" >>"$log" 2>&1; then
      echo "[env] pip install -e . FAILED; last lines of $log:" >&2
      tail -n 40 "$log" >&2
      return 1
    fi
    echo "$want" >"$stamp"
    echo "[env] done"
  fi

  # Activate without bin/activate (no prompt changes, works in scripts).
  export VIRTUAL_ENV="$venv"
  case ":$PATH:" in
    *":$venv/bin:"*) ;;
    *) export PATH="$venv/bin:$PATH" ;;
  esac
  unset PYTHONHOME
  hash -r
}

if [ "${BASH_SOURCE[0]}" != "$0" ]; then
  # sourced: hand the status back to the caller, leave its shell options alone
  _assembler_env
  _assembler_env_rc=$?
  unset -f _assembler_env
  return "$_assembler_env_rc"
else
  set -u
  _assembler_env
  exit $?
fi

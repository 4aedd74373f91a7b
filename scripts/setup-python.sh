#!/usr/bin/env bash
# Installs the tests' Python packages (tests/requirements.txt, every version
# pinned) into .venv/ of this checkout, for `make test`, which hands
# .venv/bin/python to the Rust tests as BATCHRL_PYTHON.
# Idempotent and offline when done: a stamp holding the hash of the
# requirements file and the interpreter's version says the venv is current,
# and then nothing is installed or downloaded.
set -euo pipefail

cd "$(dirname "$0")/.."
VENV=.venv
REQS=tests/requirements.txt
STAMP=$VENV/.requirements.sha256

PY=${PYTHON:-$(command -v python3 || command -v python || true)}
if [ -z "$PY" ]; then
  echo "setup-python: python3 (3.9 or newer, with the venv module) is needed for the tests; install it and run 'make test' again." >&2
  exit 1
fi

want="$(sha256sum "$REQS" | cut -d' ' -f1) $("$PY" -c 'import sys; print(sys.version.split()[0])')"
if [ -x "$VENV/bin/python" ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$want" ]; then
  exit 0
fi

if [ ! -x "$VENV/bin/python" ] \
   || [ "$("$VENV/bin/python" -c 'import sys; print(sys.version.split()[0])')" != "${want#* }" ]; then
  rm -rf "$VENV"
  if ! "$PY" -m venv "$VENV"; then
    echo "setup-python: '$PY -m venv $VENV' failed; install Python's venv module (Debian: python3-venv) and run 'make test' again." >&2
    exit 1
  fi
fi

# Already installed at the pinned versions (say, the stamp was lost): no network needed.
pinned=$(grep -Ev '^[[:space:]]*(#|$)' "$REQS" | tr 'A-Z_' 'a-z-' | sort)
have=$("$VENV/bin/python" -m pip freeze --all 2>/dev/null | tr 'A-Z_' 'a-z-' | sort)
if [ -n "$pinned" ] && [ -z "$(comm -23 <(echo "$pinned") <(echo "$have"))" ]; then
  echo "$want" >"$STAMP"
  exit 0
fi

echo "setup-python: installing $REQS into $PWD/$VENV ..." >&2
# The MuJoCo wheel `make setup` downloaded serves here too.
if ! "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
     --find-links .mujoco/cache -r "$REQS" >"$VENV/pip.log" 2>&1; then
  echo "setup-python: pip could not install $REQS (its output is in $PWD/$VENV/pip.log)." >&2
  echo "setup-python: check the network or pip's index settings, then run 'make test' again." >&2
  exit 1
fi
echo "$want" >"$STAMP"

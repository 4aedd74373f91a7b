#!/usr/bin/env bash
# Installs MuJoCo 3.17.0 for this checkout, with no system package: downloads the
# PyPI wheel mujoco==3.17.0 with pip, checks its sha256, and extracts
# libmujoco.so.3.17.0 (plus a libmujoco.so link) into .mujoco/lib/.
# Idempotent: when the library is already there with the right hash it returns at once.
set -euo pipefail

cd "$(dirname "$0")/.."
LIB_DIR=.mujoco/lib
CACHE_DIR=.mujoco/cache
LIB=libmujoco.so.3.17.0
WHEEL=mujoco-3.17.0-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl
WHEEL_SHA256=d66928d86a2d1b601bbaa4dc11db50214d17d5301bb8afd84721313b67ff0874
LIB_SHA256=23496b023ee80fb61ab71167e94bc649f9941710fde96b18bb8204fb332523ad

sha_of() { sha256sum "$1" | cut -d' ' -f1; }

if [ -f "$LIB_DIR/$LIB" ] && [ -L "$LIB_DIR/libmujoco.so" ] \
   && [ "$(sha_of "$LIB_DIR/$LIB")" = "$LIB_SHA256" ]; then
  exit 0
fi

if [ "$(uname -s)-$(uname -m)" != "Linux-x86_64" ]; then
  echo "setup: MuJoCo is installed from the manylinux x86_64 wheel; this is $(uname -s)-$(uname -m)." >&2
  echo "setup: install MuJoCo 3.17.0 yourself and put libmujoco.so into $PWD/$LIB_DIR." >&2
  exit 1
fi

PY=$(command -v python3 || command -v python || true)
if [ -z "$PY" ] || ! "$PY" -m pip --version >/dev/null 2>&1; then
  echo "setup: python3 with pip is needed to download the MuJoCo wheel; install python3-pip and run 'make setup' again." >&2
  exit 1
fi

mkdir -p "$LIB_DIR" "$CACHE_DIR"
if [ ! -f "$CACHE_DIR/$WHEEL" ] || [ "$(sha_of "$CACHE_DIR/$WHEEL")" != "$WHEEL_SHA256" ]; then
  rm -f "$CACHE_DIR/$WHEEL"
  echo "setup: downloading the PyPI wheel mujoco==3.17.0 (26 MB) ..." >&2
  if ! "$PY" -m pip download --quiet --no-deps --only-binary=:all: \
       --python-version 3.11 --platform manylinux_2_28_x86_64 \
       --dest "$CACHE_DIR" mujoco==3.17.0 >"$CACHE_DIR/pip.log" 2>&1; then
    echo "setup: could not download mujoco==3.17.0 from PyPI (pip's output is in $PWD/$CACHE_DIR/pip.log)." >&2
    echo "setup: check the network or pip's index settings, or put $WHEEL into $PWD/$CACHE_DIR by hand, then run 'make setup' again." >&2
    exit 1
  fi
fi

got=$(sha_of "$CACHE_DIR/$WHEEL")
if [ "$got" != "$WHEEL_SHA256" ]; then
  echo "setup: $CACHE_DIR/$WHEEL has sha256 $got, expected $WHEEL_SHA256; deleted it. Run 'make setup' again." >&2
  rm -f "$CACHE_DIR/$WHEEL"
  exit 1
fi

"$PY" - "$CACHE_DIR/$WHEEL" "$LIB_DIR/$LIB.tmp" <<'PYEOF'
import shutil, sys, zipfile
with zipfile.ZipFile(sys.argv[1]) as wheel, wheel.open("mujoco/libmujoco.so.3.17.0") as src, open(sys.argv[2], "wb") as dst:
    shutil.copyfileobj(src, dst)
PYEOF

got=$(sha_of "$LIB_DIR/$LIB.tmp")
if [ "$got" != "$LIB_SHA256" ]; then
  echo "setup: the extracted $LIB has sha256 $got, expected $LIB_SHA256." >&2
  rm -f "$LIB_DIR/$LIB.tmp"
  exit 1
fi
chmod 755 "$LIB_DIR/$LIB.tmp"
mv "$LIB_DIR/$LIB.tmp" "$LIB_DIR/$LIB"
ln -sfn "$LIB" "$LIB_DIR/libmujoco.so"
echo "setup: MuJoCo 3.17.0 is in $PWD/$LIB_DIR" >&2

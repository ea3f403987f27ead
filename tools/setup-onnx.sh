#!/usr/bin/env bash
# Sets up what the ONNX perception needs on this machine, from PyPI only:
#   .cache/onnxruntime/libonnxruntime.so  ONNX Runtime's CPU library, from the pinned `onnxruntime`
#                                         wheel (sha256 checked); `ort` loads it at run time
#   .cache/test-models/                   the project's stand-in models (tools/test-models/), made
#                                         with the pinned `onnx` package in .cache/onnx-venv
# Idempotent: what is there and right is kept. The robot's own models are the user's (docs/models.md).
set -euo pipefail
cd "$(dirname "$0")/.."
ORT_VERSION=1.32.0
ORT_WHEEL="onnxruntime-${ORT_VERSION}-cp311-cp311-manylinux_2_28_x86_64.whl"
ORT_SHA256=5a34fc4dfeb5a7b4a74c95dcba1e773d722abda720b474edf1b0c419dc6d163d
CACHE=.cache
PY=${PYTHON:-python3}

lib="$CACHE/onnxruntime/libonnxruntime.so"
if [[ ! -f "$lib" || "$(cat "$CACHE/onnxruntime/VERSION" 2>/dev/null)" != "$ORT_VERSION" ]]; then
  echo "setup-onnx: fetching ONNX Runtime $ORT_VERSION (the onnxruntime wheel from PyPI)"
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  # The library inside does not depend on the Python version: the wheel is only its carrier.
  "$PY" -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.11 \
    --platform manylinux_2_28_x86_64 -d "$tmp" "onnxruntime==$ORT_VERSION"
  echo "$ORT_SHA256  $tmp/$ORT_WHEEL" | sha256sum --check --quiet
  "$PY" - "$tmp/$ORT_WHEEL" "$tmp/lib" "$ORT_VERSION" <<'PYEOF'
import sys, zipfile
wheel, out, version = sys.argv[1:]
name = f"onnxruntime/capi/libonnxruntime.so.{version}"
with zipfile.ZipFile(wheel) as z:
    z.extract(name, out)
PYEOF
  mkdir -p "$CACHE/onnxruntime"
  mv "$tmp/lib/onnxruntime/capi/libonnxruntime.so.$ORT_VERSION" "$lib"
  echo "$ORT_VERSION" >"$CACHE/onnxruntime/VERSION"
fi

venv="$CACHE/onnx-venv"
req=tools/test-models/requirements.txt
if ! cmp -s "$req" "$venv/requirements.txt"; then
  echo "setup-onnx: installing the model generator's Python packages into $venv"
  rm -rf "$venv"
  "$PY" -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req"
  cp "$req" "$venv/requirements.txt"
fi

models="$CACHE/test-models"
stamp=$(cat tools/test-models/make_test_models.py "$req" | sha256sum | cut -d' ' -f1)
if [[ "$(cat "$models/STAMP" 2>/dev/null)" != "$stamp" ]]; then
  rm -rf "$models"
  "$venv/bin/python" tools/test-models/make_test_models.py "$models"
  echo "$stamp" >"$models/STAMP"
fi
echo "setup-onnx: ONNX Runtime $ORT_VERSION at $lib, stand-in models in $models"

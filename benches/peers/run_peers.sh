#!/bin/sh
# Runs benches/peers/run_peers.py in its own venv, created on first use (not a CI requirement):
#   benches/peers/run_peers.sh [run_peers.py options, e.g. --write-doc docs/PERFORMANCE.md]
# The venv lives in benches/peers/.venv-peers (override with PEERS_VENV=/path). It gets the CPU
# wheels of PyTorch (from download.pytorch.org/whl/cpu: no CUDA libraries) plus numpy,
# safetensors, onnx, onnxscript (the dynamo exporter) and onnxruntime from PyPI.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
venv=${PEERS_VENV:-$here/.venv-peers}
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --upgrade pip
    "$venv/bin/pip" install --index-url https://download.pytorch.org/whl/cpu torch
    "$venv/bin/pip" install numpy safetensors onnx onnxscript onnxruntime
fi
cd "$repo"
[ -f target/release/libdsnet.so ] || [ -f target/release/libdsnet.dylib ] || cargo build --release --lib
exec "$venv/bin/python" "$here/run_peers.py" "$@"

#!/bin/sh
# Regenerates docs/PERFORMANCE.md in one go: release library, criterion benches (pipeline, network
# and batch), then one run of the peers script, which writes the doc from its own timings and the
# criterion medians under target/criterion.
#   benches/peers/regenerate.sh                     # Python from PYTHON, else the self-installing venv
#   PYTHON=/tmp/peers-venv/bin/python benches/peers/regenerate.sh
# Extra arguments go to run_peers.py (e.g. --frames 1000). Keep the machine otherwise idle.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
cd "$repo"
cargo build --release --lib
# Drop earlier results of the benches the doc reads, so that it shows this run only (an id a
# bench no longer produces would otherwise linger).
for group in demo_z8 demo_z100 smpl slides_network batch_demo_z8 fma_peak; do
    rm -rf "target/criterion/$group"
done
cargo bench --bench pipeline --bench network --bench batch
# The FMA peak the fraction-of-peak tables divide by (a few seconds).
cargo bench --bench kernels -- fma_peak
if [ -n "${PYTHON:-}" ]; then
    "$PYTHON" "$here/run_peers.py" --write-doc docs/PERFORMANCE.md "$@"
else
    "$here/run_peers.sh" --write-doc docs/PERFORMANCE.md "$@"
fi

#!/usr/bin/env bash
# Packages the Blender extension: builds the dsnet wheel (the binding with libdsnet inside) into
# bindings/blender/wheels/, then validates and builds the extension zip with Blender's own
# extension tool (`blender --command extension ...`, or, without a `blender` on PATH, the same
# tool's script inside the `bpy` module: bl_pkg/cli/blender_ext.py).
# Usage: bindings/blender/build.sh [OUT_DIR]   (default: target/blender)
# Environment: DSNET_WHEEL_LIBRARY (a built libdsnet.so to bundle; default target/release's if it
# exists, else the wheel build runs cargo), PYTHON (for pip; default python3), BLENDER (a blender
# binary) or BLENDER_PYTHON (a Python with the bpy module).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../.." && pwd)
OUT=${1:-$ROOT/target/blender}
PY=${PYTHON:-python3}
fail() { echo "bindings/blender/build.sh: $*" >&2; exit 1; }
mkdir -p "$OUT"

if [ -z "${DSNET_WHEEL_LIBRARY:-}" ] && [ -f "$ROOT/target/release/libdsnet.so" ]; then
    export DSNET_WHEEL_LIBRARY="$ROOT/target/release/libdsnet.so"
fi
rm -rf "$HERE/wheels"
mkdir -p "$HERE/wheels"
"$PY" -m pip wheel -q --disable-pip-version-check --no-deps -w "$HERE/wheels" "$ROOT/bindings/python" >"$OUT/wheel.log" 2>&1 ||
    { cat "$OUT/wheel.log"; fail "pip wheel bindings/python failed"; }
# The manifest names the wheel: a version or platform change must be made there too.
listed=$(sed -n 's|^wheels = \["\./wheels/\(.*\)"\]$|\1|p' "$HERE/blender_manifest.toml")
[ -f "$HERE/wheels/$listed" ] ||
    fail "blender_manifest.toml lists wheels/$listed but the build made: $(ls "$HERE/wheels")"

if [ -n "${BLENDER:-}" ] || { [ -z "${BLENDER_PYTHON:-}" ] && command -v blender >/dev/null 2>&1; }; then
    ext=("${BLENDER:-blender}" --background --factory-startup --command extension)
else
    BP=${BLENDER_PYTHON:-$PY}
    tool=$("$BP" - <<'PYEOF'
import glob, importlib.util, os, sys
spec = importlib.util.find_spec("bpy")
if spec is None:
    sys.exit("no blender on PATH and no bpy module for " + sys.executable)
found = glob.glob(os.path.join(spec.submodule_search_locations[0], "*", "scripts", "addons_core", "bl_pkg", "cli", "blender_ext.py"))
if not found:
    sys.exit("bpy has no bl_pkg/cli/blender_ext.py")
print(found[0])
PYEOF
    ) || fail "cannot find Blender's extension tool"
    ext=("$BP" "$tool")
fi
"${ext[@]}" validate "$HERE"
"${ext[@]}" build --source-dir "$HERE" --output-dir "$OUT"
ls "$OUT"/dsnet-*.zip

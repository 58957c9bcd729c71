#!/usr/bin/env bash
# Installs libdsnet for C and C++ consumers (docs/C_API.md, "Installing"):
#
#   PREFIX/include/dsnet.h, dsnet.hpp
#   PREFIX/lib/libdsnet.so.X.Y.Z (SONAME libdsnet.so.X), libdsnet.so.X -> it, libdsnet.so -> libdsnet.so.X
#   PREFIX/lib/libdsnet.a
#   PREFIX/lib/pkgconfig/dsnet.pc                      (relocatable: prefix from ${pcfiledir})
#   PREFIX/lib/cmake/dsnet/dsnetConfig.cmake           (relocatable; dsnet::dsnet, dsnet::dsnet_static)
#   PREFIX/lib/cmake/dsnet/dsnetConfigVersion.cmake    (the SONAME policy: same major, at least as new)
#
# Usage: bindings/c/install.sh [--prefix DIR] [--destdir DIR] [--libdir NAME] [--no-build]
#   (or PREFIX=..., DESTDIR=..., LIBDIR=... in the environment). PREFIX defaults to /usr/local,
#   LIBDIR to lib; DESTDIR (staging, for packagers) is prepended to every installed path only.
#   Builds `cargo build --release --lib --features allocator-hook` first (the C library build,
#   with the allocator hook) unless --no-build; CARGO_TARGET_DIR is honoured.
# Prints each installed file. Needs cargo, install, ln, sed.
set -euo pipefail
ROOT=$(cd "$(dirname "$0")/../.." && pwd)

PREFIX=${PREFIX:-/usr/local}
DESTDIR=${DESTDIR:-}
LIBDIR=${LIBDIR:-lib}
BUILD=1
while [ $# -gt 0 ]; do
    case "$1" in
        --prefix) PREFIX=$2; shift 2 ;;
        --prefix=*) PREFIX=${1#*=}; shift ;;
        --destdir) DESTDIR=$2; shift 2 ;;
        --destdir=*) DESTDIR=${1#*=}; shift ;;
        --libdir) LIBDIR=$2; shift 2 ;;
        --libdir=*) LIBDIR=${1#*=}; shift ;;
        --no-build) BUILD=0; shift ;;
        -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
        *) echo "install.sh: unknown argument $1 (see --help)" >&2; exit 2 ;;
    esac
done
case "$PREFIX" in /*) ;; *) echo "install.sh: --prefix must be absolute, got $PREFIX" >&2; exit 2 ;; esac
case "$LIBDIR" in /*|*..*) echo "install.sh: --libdir is a name under the prefix (lib, lib64), got $LIBDIR" >&2; exit 2 ;; esac

VERSION=$(sed -n 's/^version = "\(.*\)"/\1/p' "$ROOT/Cargo.toml" | head -n1)
MAJOR=${VERSION%%.*}
TARGET=${CARGO_TARGET_DIR:-$ROOT/target}
case "$TARGET" in /*) ;; *) TARGET=$ROOT/$TARGET ;; esac
BUILT=$TARGET/release

if [ "$BUILD" = 1 ]; then
    (cd "$ROOT" && cargo build --release --lib --features allocator-hook)
fi
for f in libdsnet.so libdsnet.a; do
    [ -f "$BUILT/$f" ] || { echo "install.sh: $BUILT/$f missing (cargo build --release --lib --features allocator-hook)" >&2; exit 1; }
done

# The system libraries a static link needs: what rustc reports for a staticlib of this toolchain
# and target (`cargo rustc -- --print native-static-libs`), asked of an empty staticlib crate
# (1 s) rather than by recompiling libdsnet: libdsnet and its dependencies link no native
# library of their own (no package of the build graph has a `links` key; checked here).
if (cd "$ROOT" && cargo metadata --format-version 1 --offline 2>/dev/null || cargo metadata --format-version 1) |
    grep -q '"links":"'; then
    echo "install.sh: a dependency links a native library; extend the native-libs probe" >&2
    exit 1
fi
PROBE=$(mktemp -d)
trap 'rm -rf "$PROBE"' EXIT
mkdir -p "$PROBE/src"
printf '[package]\nname = "dsnet-native-libs-probe"\nversion = "0.0.0"\nedition = "2021"\n[lib]\ncrate-type = ["staticlib"]\n[workspace]\n' >"$PROBE/Cargo.toml"
: >"$PROBE/src/lib.rs"
NATIVE=$(cd "$PROBE" && cargo rustc --release --quiet -- --print native-static-libs 2>&1 |
    sed -n 's/.*native-static-libs: //p' | tail -n1)
[ -n "$NATIVE" ] || { echo "install.sh: rustc did not report native-static-libs" >&2; exit 1; }

DEST=$DESTDIR$PREFIX
INC=$DEST/include
LIB=$DEST/$LIBDIR
say() { echo "  $1"; }

install -d "$INC" "$LIB/pkgconfig" "$LIB/cmake/dsnet"
install -m 644 "$ROOT/include/dsnet.h" "$ROOT/include/dsnet.hpp" "$INC/"
say "$INC/dsnet.h"; say "$INC/dsnet.hpp"
install -m 755 "$BUILT/libdsnet.so" "$LIB/libdsnet.so.$VERSION"
ln -sfn "libdsnet.so.$VERSION" "$LIB/libdsnet.so.$MAJOR"
ln -sfn "libdsnet.so.$MAJOR" "$LIB/libdsnet.so"
say "$LIB/libdsnet.so.$VERSION"; say "$LIB/libdsnet.so.$MAJOR -> libdsnet.so.$VERSION"; say "$LIB/libdsnet.so -> libdsnet.so.$MAJOR"
install -m 644 "$BUILT/libdsnet.a" "$LIB/libdsnet.a"
say "$LIB/libdsnet.a"

# pkg-config: the prefix is found from the .pc file's own place, so a staged or moved tree works.
UP=$(echo "$LIBDIR/pkgconfig" | sed 's#[^/][^/]*#..#g')
sed -e "s#@PCPREFIX@#\${pcfiledir}/$UP#" -e "s#@LIBDIR@#$LIBDIR#" -e "s#@VERSION@#$VERSION#" \
    -e "s#@NATIVE_LIBS@#$NATIVE#" "$ROOT/bindings/c/dsnet.pc.in" >"$LIB/pkgconfig/dsnet.pc"
say "$LIB/pkgconfig/dsnet.pc"

# CMake: the native libraries as a list of names (-lgcc_s -> gcc_s).
CMAKE_NATIVE=$(for l in $NATIVE; do printf '%s;' "${l#-l}"; done | sed 's/;$//')
UP=$(echo "$LIBDIR/cmake/dsnet" | sed 's#[^/][^/]*#..#g')
for f in dsnetConfig.cmake dsnetConfigVersion.cmake; do
    sed -e "s#@UP@#$UP#g" -e "s#@LIBDIR@#$LIBDIR#g" -e "s#@VERSION@#$VERSION#g" -e "s#@MAJOR@#$MAJOR#g" \
        -e "s#@NATIVE_LIBS@#$CMAKE_NATIVE#g" "$ROOT/bindings/c/$f.in" >"$LIB/cmake/dsnet/$f"
    say "$LIB/cmake/dsnet/$f"
done
echo "installed libdsnet $VERSION into $DEST (static links also need: $NATIVE)"

#!/bin/sh
# Build libMtsCsiCom.so, vcontroller's MTS CSI library for Linux (docs/mtscsi.md), into OUT:
#   sh tools/build_mtscsi.sh OUT   ->  OUT/lib/libMtsCsiCom.so and OUT/include/MtsCsi.h
# Only g++ (C++17) and the C library are needed.  CXX and CXXFLAGS override the compiler
# and its flags.
set -e
if [ $# -ne 1 ] || [ -z "$1" ]; then
    echo "usage: sh tools/build_mtscsi.sh OUT   (builds OUT/lib/libMtsCsiCom.so, OUT/include/MtsCsi.h)" >&2
    exit 2
fi
OUT=$1
CXX=${CXX:-g++}
if ! command -v "$CXX" >/dev/null 2>&1; then
    echo "build_mtscsi: the C++ compiler '$CXX' was not found." >&2
    echo "Install it with:  sudo apt-get install g++" >&2
    exit 1
fi
SRC=$(cd "$(dirname "$0")/../mtscsi" && pwd)
CXXFLAGS=${CXXFLAGS:-"-O2 -g"}
mkdir -p "$OUT/lib" "$OUT/include"
# shellcheck disable=SC2086  # CXXFLAGS is a list of flags
"$CXX" -std=c++17 $CXXFLAGS -Wall -Wextra -fPIC -shared -DBUILDING_MTSCSI \
    -I"$SRC/include" -I"$SRC/src" \
    "$SRC/src/json.cpp" "$SRC/src/config.cpp" "$SRC/src/controller.cpp" \
    -Wl,-soname,libMtsCsiCom.so -o "$OUT/lib/libMtsCsiCom.so.tmp"
mv "$OUT/lib/libMtsCsiCom.so.tmp" "$OUT/lib/libMtsCsiCom.so"
cp "$SRC/include/MtsCsi.h" "$OUT/include/MtsCsi.h"
echo "built $OUT/lib/libMtsCsiCom.so and $OUT/include/MtsCsi.h"

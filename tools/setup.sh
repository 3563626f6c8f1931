#!/bin/sh
# Set up a fresh Debian machine (Python >= 3.11) for vcontroller: system packages the tests and
# openseespy need, a virtual environment in .venv, and the package installed into it.
# Usage: . tools/setup.sh [test]     (sourced by tools/main.sh and tools/test.sh)
set -e
ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT"

PY=${PYTHON:-python3}
if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "vcontroller needs Python 3.11 or newer (found: $("$PY" --version 2>&1))" >&2
    exit 1
fi

# openseespy needs Debian's libblas3 and liblapack3; the C-semantics tests compile with gcc.
need=""
for pkg in libblas3 liblapack3 $SETUP_EXTRA_PACKAGES; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need="$need $pkg"
done
if [ -n "$need" ] && command -v apt-get >/dev/null 2>&1; then
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    echo "installing Debian packages:$need" >&2
    $SUDO apt-get update -qq >/dev/null 2>&1 || true
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $need >/dev/null
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[test]"
# an installed package has compiled bytecode; so does this checkout (start-up time of the CLI)
.venv/bin/python -m compileall -q vcontroller >/dev/null 2>&1 || true

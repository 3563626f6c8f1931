#!/bin/sh
# Set up and run the whole test suite (what CI runs through .ci/run).
set -e
SETUP_EXTRA_PACKAGES="gcc g++ libc6-dev"
. "$(dirname "$0")/setup.sh"
exec .venv/bin/python -m pytest "$@"

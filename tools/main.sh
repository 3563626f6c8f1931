#!/bin/sh
# Set up and run the main job: check every script and station, run the 793 manual's example
# calculations, run the uniaxial station, and rehearse a hybrid simulation with OpenSees
# against the ideal and the uniaxial virtual stations (examples/rehearsal_demo.py).
set -e
. "$(dirname "$0")/setup.sh"
exec .venv/bin/python examples/rehearsal_demo.py "$@"

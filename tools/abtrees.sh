#!/bin/bash
# A/B between two checkouts, each with its own .venv: alternates N processes of each running
# TOOL (a script under tools/, e.g. kernbench.py or flybench.py) with the given cases.
# Usage: [ROUNDS=N] tools/abtrees.sh BASE_DIR NEW_DIR TOOL case...
base=$1 new=$2 tool=$3; shift 3
for round in $(seq ${ROUNDS:-4}); do
  for dir in "$base" "$new"; do
    echo "== $dir ($(cut -d' ' -f1-3 /proc/loadavg))"
    (cd "$dir" && PYTHONPATH=$PWD .venv/bin/python tools/$tool "$@")
  done
done

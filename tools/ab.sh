#!/bin/bash
# A/B of the physics-off step: base = the kernel files at $1 (a commit), new = the working tree.
# Usage: [ROUNDS=N] tools/ab.sh COMMIT case...   (alternates N (default 4) base and N new processes:
# the step's cost is bimodal per process, docs/speed.md, so one process each says little)
# It overwrites the three kernel files with COMMIT's for the base runs and puts the working
# tree's back after each; do not edit them (or run tests) while it runs.
cd "$(dirname "$0")/.." || exit 1
base=$1; shift
git rev-parse --verify --quiet "$base^{commit}" > /dev/null || { echo "ab.sh: $base is not a commit" >&2; exit 2; }
files="controllers/kernels.py controllers/motor_kernels.py controllers/predictor.py"
mkdir -p /tmp/kern_ab && cp $files /tmp/kern_ab/
for round in $(seq ${ROUNDS:-4}); do
  git show $base:controllers/kernels.py > controllers/kernels.py
  git show $base:controllers/motor_kernels.py > controllers/motor_kernels.py
  git show $base:controllers/predictor.py > controllers/predictor.py
  echo "base ($base):"; PYTHONPATH=$PWD .venv/bin/python tools/kernbench.py "$@"
  for f in $files; do cp /tmp/kern_ab/$(basename $f) $f; done
  echo "new:"; PYTHONPATH=$PWD .venv/bin/python tools/kernbench.py "$@"
done

#!/usr/bin/env bash
# The long checks that the default test suite deselects (pytest -m slow), then the benchmarks.
# Not run by CI; run it by hand before a release: bash benchmarks/run_slow_checks.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python -m pytest -q -m slow
for bench in benchmarks/bench_*.py; do
    echo "== $bench"
    extra=()  # the planners' own tables too: streamlines and the arm's configuration space
    [ "$(basename "$bench")" = bench_planners.py ] && extra=(--streamline --cspace)
    python "$bench" --quick "${extra[@]}"
done

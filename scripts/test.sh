#!/usr/bin/env bash
# Install from the lock with the test dependencies, then lint, type-check and run the suite.
#   scripts/test.sh [pytest args]           everything (what CI runs)
#   scripts/test.sh --fast [pytest args]    the daily loop: no browser, PostgreSQL, Ray or slow tests, on every core
#   scripts/test.sh --latest [pytest args]  the same checks against the newest releases pyproject allows,
#                                           in .venv-latest (the lock is not touched)
set -euo pipefail
cd "$(dirname "$0")/.."
fast=0 latest=0
while [ $# -gt 0 ]; do
  case "$1" in
    --fast) fast=1; shift ;;
    --latest) latest=1; shift ;;
    *) break ;;
  esac
done
if [ "$latest" = 1 ]; then
  venv=.venv-latest
  WILDCROSS_VENV=$venv scripts/setup.sh test  # system packages and the venv; then the newest releases:
  "$venv/bin/python" -m pip install -q --disable-pip-version-check --upgrade --upgrade-strategy eager -e ".[test]"
  rm -f "$venv/.wildcross-installed"  # it no longer holds the lock's versions
  "$venv/bin/python" -m pip freeze | grep -iE '^(numpy|scipy|open3d|opencv-python-headless|fastapi|pydantic|sqlalchemy|viser|ray|mypy|ruff)==' | tr '\n' ' '
  echo
else
  venv=.venv
  scripts/setup.sh test
fi
"$venv/bin/ruff" check .
"$venv/bin/ruff" format --check .
"$venv/bin/mypy"
# The pages' JavaScript, type-checked (// @ts-check) by the TypeScript that package-lock.json pins.
if command -v npm >/dev/null 2>&1; then
  npm ci --silent --no-audit --no-fund && npx --no-install tsc -p tsconfig.json
else
  echo "note: no npm here, so the pages' type check (tsc) is skipped" >&2
fi
# The daily loop on every core (pytest-xdist); CI runs the whole suite in one process.
if [ "$fast" = 1 ]; then set -- -m "not browser and not postgres and not ray and not slow" -n auto "$@"; fi
exec "$venv/bin/python" -m pytest "$@"

#!/usr/bin/env bash
# The browser end-to-end tests (pytest -m browser): headless Chromium driven by Playwright.
# Installs what they need when it is missing: Debian's chromium package and the Python
# "browser" extra (playwright). It never runs `playwright install` (no browser downloads):
# the tests drive /usr/bin/chromium. Screenshots and logs land in out/artifacts/.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-.venv/bin/python}"
if [ ! -x "$PY" ]; then
    make .venv/.installed
fi
if ! command -v chromium >/dev/null 2>&1; then
    SUDO=""
    if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq chromium
fi
if ! "$PY" -c "import playwright.async_api" >/dev/null 2>&1; then
    "$PY" -m pip install --quiet -e '.[browser]'
fi
export RAPTOR_CHROMIUM="$(command -v chromium)"
export RAPTOR_BROWSER_REQUIRED=1
exec "$PY" -m pytest -m browser -q "$@"

#!/usr/bin/env bash
# Brings a fresh machine to the point where `npm start` and `npm test` work:
# Debian packages (Chromium, speech engines), the Python venv for training/, npm packages.
set -euo pipefail
cd "$(dirname "$0")/.."

bash scripts/install-system.sh

if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/python -m pip install -q --upgrade pip
# Exact versions come from the lock; the project itself is installed editable on top.
.venv/bin/python -m pip install -q -r training/requirements.lock
.venv/bin/python -m pip install -q --no-deps -e training

npm ci --no-audit --no-fund

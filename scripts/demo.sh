#!/usr/bin/env bash
# Placeholder until the hybrid fleet demo exists. Expects scripts/env.sh sourced (make demo does it).
set -euo pipefail
echo "demo: the hybrid fleet demo is not built yet"
# The console script exists from set-up on; its module may not yet.
if command -v primal >/dev/null && python -c 'import primal.cli' 2>/dev/null; then
    primal --help
fi

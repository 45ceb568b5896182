#!/usr/bin/env bash
# The whole suite, in float64 then float32: in each, every test but the real-time ones
# on two workers, then the real-time ones (a 1 kHz loop against a robot process, a
# measured viewer rate) alone, so that no other test competes with them for the cores.
set -euo pipefail
cd "$(dirname "$0")/.."
for x64 in 1 0; do
    JAXCOLLAB_TEST_X64=$x64 python -m pytest -q -n 2 -m "not realtime" "$@"
    JAXCOLLAB_TEST_X64=$x64 python -m pytest -q -m realtime "$@"
done

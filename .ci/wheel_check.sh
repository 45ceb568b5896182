#!/usr/bin/env bash
# The package as a user installs it: build the wheel, install it into a fresh virtual
# environment, check that the models are read from the wheel's copy (not a checkout),
# run the main job from an unrelated directory, and check that the output has no MJX
# optional-backend notice.
set -euo pipefail
cd "$(dirname "$0")/.."
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
python3 -m venv "$work/venv"
"$work/venv/bin/python" -m pip install -q --upgrade pip
"$work/venv/bin/pip" wheel -q --no-deps . -w "$work/dist"
"$work/venv/bin/pip" install -q "$work"/dist/*.whl
cd "$work"
root=$("$work/venv/bin/python" -c "from jaxcollab import models; print(models.root())")
case "$root" in
"$work"/venv/*/jaxcollab/_models) ;;
*) echo "wheel check: models read from $root, not the wheel's copy"; exit 1 ;;
esac
"$work/venv/bin/jaxcollab" experiment singularity --out "$work/results" 2>&1 | tee "$work/log"
test -s "$work/results/singularity.json" || { echo "wheel check: no singularity.json"; exit 1; }
test -s "$work/results/singularity.png" || { echo "wheel check: no singularity.png"; exit 1; }
if grep -q "Failed to import" "$work/log"; then echo "wheel check: MJX notice printed"; exit 1; fi
echo "wheel check: the installed wheel ran the main job from $work"

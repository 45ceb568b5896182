"""A plain checkout runs: ``jaxcollab`` imported from a bare ``PYTHONPATH=.`` with the
project not installed, and every bundled model found and loaded (the GPU machine runs
the benchmarks that way; ``.ci/wheel_check.sh`` covers the installed wheel)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Run in `python -I` (no PYTHONPATH, no user site, no script folder) from a copy of the
# tree. The interpreter's site-packages may hold this project installed (editable: a
# meta-path finder pointing at the worktree); those finders are dropped, so the import
# can only come from the copy's folder, as it does with PYTHONPATH=. and no install.
CHILD = r"""
import json, sys
sys.meta_path = [f for f in sys.meta_path if "editable" not in type(f).__module__ + repr(f)]
sys.path_hooks = [h for h in sys.path_hooks if "editable" not in repr(h)]
sys.path.insert(0, ".")
sys.path_importer_cache.clear()
import mujoco
import jaxcollab as jc
from jaxcollab import models
loaded = {}
for name in models.ROBOTS:
    robot = jc.load_robot(name)
    loaded[name] = robot.nj
for name in models.ARMS:
    loaded[name] = mujoco.MjModel.from_xml_path(str(models.path(name))).nbody
print(json.dumps({"package": jc.__file__, "models": str(models.root()), "loaded": loaded}))
"""


@pytest.mark.once  # imports and model files: dtype-independent
def test_imports_and_loads_every_model_from_a_bare_checkout(tmp_path):
    for folder in ("jaxcollab", "models"):
        shutil.copytree(
            ROOT / folder, tmp_path / folder, ignore=shutil.ignore_patterns("__pycache__")
        )
    run = subprocess.run(
        [sys.executable, "-I", "-c", CHILD],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert Path(out["package"]).resolve() == (tmp_path / "jaxcollab" / "__init__.py").resolve()
    assert Path(out["models"]).resolve() == (tmp_path / "models").resolve()
    from jaxcollab import models

    assert sorted(out["loaded"]) == sorted(models.ROBOTS + models.ARMS)
    assert out["loaded"]["mobile_lwr4"] == 7 and out["loaded"]["ur_offset6"] == 6

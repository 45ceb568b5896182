"""MuJoCo MJX, imported without the notices of its optional Warp backend.

``mujoco.mjx`` prints ``Failed to import warp: ...`` and ``Failed to import
mujoco_warp: ...`` on every import where the optional ``warp`` package is absent (we
use MJX's JAX backend, which needs neither). Only those two lines are dropped: anything
else MJX prints, and every warning, passes through.
"""

import contextlib
import io
import sys

NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def _import_mjx():
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        from mujoco import mjx
    for line in printed.getvalue().splitlines(keepends=True):
        if not line.startswith(NOTICES):
            sys.stdout.write(line)
    return mjx


mjx = _import_mjx()

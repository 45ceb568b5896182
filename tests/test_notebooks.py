"""Every notebook in notebooks/ is committed with its outputs (a reader sees the figures
without running anything); re-executed here, its text outputs (numbers, tables) must
match the committed ones beyond round-off (float64 pass only)."""

import os
import re
from pathlib import Path

import pytest
from conftest import FAST_COMPILE

from helpers import X64

NOTEBOOKS = sorted((Path(__file__).resolve().parent.parent / "notebooks").glob("*.ipynb"))
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def texts(nb):
    """Per code cell, its text outputs (streams and text/plain results) joined."""
    out = []
    for c in nb.cells:
        if c.cell_type != "code":
            continue
        parts = []
        for o in c.get("outputs", []):
            if o.output_type == "stream" and o.get("name") == "stdout":
                parts.append(o.text)
            elif o.output_type in ("execute_result", "display_data"):
                parts.append(
                    o.get("data", {}).get("text/plain", "")
                    if "image/png" not in o.get("data", {})
                    else ""
                )
        out.append("".join(parts))
    return out


def same_beyond_round_off(want, got):
    """The same text, numbers within one unit of their last printed digit (or 1e-6
    relative); temporary paths are not compared."""
    clean = lambda s: re.sub(
        r"\bin \d+(\.\d+)? s\b", "in <wall> s", re.sub(r"/tmp/\S+", "<tmp>", s)
    )
    want, got = clean(want), clean(got)
    if NUMBER.sub("#", want) != NUMBER.sub("#", got):
        return False
    for a, b in zip(NUMBER.findall(want), NUMBER.findall(got)):
        digits = len(a.split(".")[1].split("e")[0].split("E")[0]) if "." in a else 0
        unit = 10.0**-digits * (10.0 ** int(a.lower().split("e")[1]) if "e" in a.lower() else 1)
        if abs(float(a) - float(b)) > max(1.01 * unit, 1e-6 * abs(float(a))):
            return False
    return True


def test_round_off_rule():
    assert same_beyond_round_off("loss 0.1436 at 2 s", "loss 0.1437 at 2 s")
    assert not same_beyond_round_off("loss 0.1436 at 2 s", "loss 0.1439 at 2 s")
    assert not same_beyond_round_off("activation 6.71 s", "deactivation 6.71 s")
    assert same_beyond_round_off("32 rollouts in 80 s", "32 rollouts in 95 s"), "wall time"


@pytest.mark.skipif(not X64, reason="notebooks run once, in the float64 pass")
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_reproduces_its_committed_outputs(path, monkeypatch):
    # The kernel runs the optimized code a user's does: two of the notebooks compute in
    # float32, whose closed loops carry the machine code's round-off (conftest.FAST_COMPILE).
    flags = os.environ.get("XLA_FLAGS", "").replace(FAST_COMPILE, "").strip()
    monkeypatch.setenv("XLA_FLAGS", flags)
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    committed = nbformat.read(path, as_version=4)
    outputs = [o for c in committed.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert any("image/png" in o.get("data", {}) for o in outputs), (
        "commit the notebook with its outputs (figures included): jupyter nbconvert --execute --inplace"
    )
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    client.execute()  # raises CellExecutionError with the failing cell
    assert not [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"
    ]
    for i, (want, got) in enumerate(zip(texts(committed), texts(nb))):
        assert same_beyond_round_off(want, got), f"cell {i}: committed\n{want}\nnow\n{got}"

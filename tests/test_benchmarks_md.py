"""BENCHMARKS.md is what ``benchmarks/tables.py`` writes from the committed results,
never a hand edit; and it covers what the GPU machine returned."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _tables():
    spec = importlib.util.spec_from_file_location("tables", ROOT / "benchmarks" / "tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_benchmarks_md_is_generated_from_the_results():
    tables = _tables()
    want = tables.render()
    got = (ROOT / "BENCHMARKS.md").read_text()
    assert got == want, "BENCHMARKS.md differs from the results: run python benchmarks/tables.py"


def test_every_gpu_result_has_a_gpu_device_and_a_table():
    tables = _tables()
    text = tables.render()
    import json

    for path in sorted(tables.GPU.glob("*.json")):
        data = json.loads(path.read_text())
        assert str(data["device"]).startswith("gpu:"), f"{path.name}: {data['device']}"
        assert data["device"] in text, f"{path.name} is in no table"

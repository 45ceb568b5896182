"""Run the paper's experiments on one or both plants (as ``jaxcollab experiment all``)
and commit what they measured: ``benchmarks/results/experiments_PLANT.json`` (each
experiment's summary: events, instants beside the paper's, rule, parameters) and the
figures under ``media/experiments/PLANT/``. Then ``python benchmarks/instants_table.py``
rewrites the README's table of instants from those files.

    python benchmarks/experiments.py --plant kinematic mjx
"""

import argparse
import json
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
MEDIA = ROOT / "media" / "experiments"


def run(plant, names=None):
    import jax

    from jaxcollab import cli, presets

    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        names = names or presets.NAMES
        for name in names:
            if cli.main(["experiment", name, "--plant", plant, "--out", tmp]) != 0:
                raise SystemExit(f"jaxcollab experiment {name} --plant {plant} failed")
        seconds = time.perf_counter() - start
        path = RESULTS / f"experiments_{plant}.json"
        old = json.loads(path.read_text())["experiments"] if path.exists() else {}
        new = {name: json.loads((Path(tmp) / f"{name}.json").read_text()) for name in names}
        out = {name: new.get(name, old.get(name)) for name in presets.NAMES}
        (MEDIA / plant).mkdir(parents=True, exist_ok=True)
        for name in names:
            shutil.copy(Path(tmp) / f"{name}.png", MEDIA / plant / f"{name}.png")
    data = {
        "command": f"jaxcollab experiment all --plant {plant}",
        "plant": plant,
        "dtype": str(jax.numpy.result_type(float)),
        "machine": f"{platform.processor() or platform.machine()}, {jax.default_backend()}",
        "seconds": round(seconds, 1),  # of the last (re)run
        "experiments": out,
    }
    path.write_text(json.dumps(data, indent=1) + "\n")
    print(f"wrote {path} and {MEDIA / plant}/*.png ({seconds:.0f} s)")


def main(argv=None):
    from jaxcollab.studies.experiments import PLANTS

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", nargs="+", choices=list(PLANTS), default=["kinematic"])
    parser.add_argument("--names", nargs="+", default=None, help="rerun only these")
    args = parser.parse_args(argv)
    for plant in args.plant:
        run(plant, args.names)
    return 0


if __name__ == "__main__":
    sys.exit(main())

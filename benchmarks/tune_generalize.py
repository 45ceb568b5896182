"""The tuning study at scale (``jaxcollab tune``'s run, ``study_file.run_tune``), with
its progress in a JSON file rewritten after every optimizer step (a run cut short by
its time limit keeps them) and, at the end, the study's summary (its ``evaluation``:
paper and tuned parameters on the training and held-out scenarios and the Sec. IV-C
experiment) under ``summary``.

    python benchmarks/tune_generalize.py --set problem.scenarios=1024 --json $OUT/tuning_generalize.json --out DIR
"""

# isort: off
import jaxcollab  # noqa: F401  (first: it sets the CPU XLA flag before jax is imported)
# isort: on

import argparse
import time
from pathlib import Path

import _common

from jaxcollab.studies import study_file

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", type=Path, default=ROOT / "tuning" / "mth_dth.toml")
    ap.add_argument("--set", action="append", default=[], help="SECTION.KEY=VALUE overrides")
    ap.add_argument("--out", type=Path, required=True, help="the study's output folder")
    ap.add_argument("--json", type=Path, required=True)
    args = ap.parse_args()
    cfg = study_file.override(study_file.load(args.config), args.set)
    study_file.use_dtype(cfg)
    results = _common.Results(args.json, config=str(args.config), settings=args.set)
    t0 = time.perf_counter()

    def progress(line):
        print(line, flush=True)
        results.add({"seconds": time.perf_counter() - t0, "line": line})

    _, summary = study_file.run_tune(cfg, args.out, progress=progress)
    summary.pop("config", None)  # in settings above, and in the output folder
    results.done(summary=summary, seconds=time.perf_counter() - t0)


if __name__ == "__main__":
    main()

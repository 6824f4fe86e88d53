"""Run time of ``fgcalib run`` on the demo with the held-out self-check (k fold solves) and with --no-check.

    python bench/selfcheck.py [--repeat 3]

Each run is a fresh ``python -m fg_calib.cli run configs/demo.yaml --no-report --quiet`` process (import,
read, solve, covariance, write); the fastest of ``--repeat`` is printed, with the self-check's own time
(calibration.yaml's timings_s.self_check) and the full solve's time and LM iterations for comparison.
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.yaml"


def timed_run(out: Path, *extra: str) -> tuple[float, dict]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "fg_calib.cli", "run", str(DEMO), "--out", str(out), "--no-report",
                    "--quiet", *extra], check=True, env=env)
    return time.perf_counter() - t, yaml.safe_load((out / "calibration.yaml").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="fgcalib-bench-selfcheck-"))
    best: dict[str, tuple[float, dict]] = {}
    for i in range(args.repeat):
        for label, extra in (("with the self-check", ()), ("--no-check", ("--no-check",))):
            t, doc = timed_run(work / f"{label.replace(' ', '_')}_{i}", *extra)
            if label not in best or t < best[label][0]:
                best[label] = (t, doc)
    print(f"fgcalib run configs/demo.yaml --no-report, fastest of {args.repeat} on {os.cpu_count()} cores:")
    for label, (t, doc) in best.items():
        print(f"  {label:20s} {t:6.2f} s end to end (solve {doc['solver']['time_s']:.2f} s, "
              f"{doc['solver']['iterations']} LM iterations)")
    t_on, doc = best["with the self-check"]
    t_off, _ = best["--no-check"]
    sc = doc["self_check"]
    print(f"  self-check: {sc['method']}, {sc['folds']} fold solves, {doc['timings_s']['self_check']:.2f} s inside "
          f"the run; end to end +{t_on - t_off:.2f} s ({t_on / t_off:.2f}x)")
    print(f"  reading: {sc['reading']}")


if __name__ == "__main__":
    main()

"""Peak memory and time of the marginal information: the old dense Hessian vs graph.marginals.

    python bench/marginals.py [--landmarks 200 2000]

A synthetic problem (tests/synth.py: the demo robot, the thesis parameter set, every object seen by
both cameras in every pose, 3 poses per scene, 10 objects per scene) with the given numbers of
landmarks. For each size and method a child process builds the problem, then runs one method:
* ``schur``: the data's information over the calibration axes with the landmarks eliminated
  (analysis.schur_information, used by observability and recalibrate);
* ``covariance``: the posterior's path when the variance factor > 1, (prior + data/vf)⁻¹ over the
  parameter keys (analysis.parameter_covariance).
``old`` is a copy of the code before graph.marginals (one dense Hessian of parameters + 3·landmarks),
``new`` is the code in fg_calib. Printed per run: seconds, the peak RSS above the RSS after building
(VmHWM reset through /proc/self/clear_refs, so it counts GTSAM's C++ allocations too), tracemalloc's
peak in a second, untimed run (Python and numpy allocations only: GTSAM's own are not traced), and
per size the max abs difference of old and new.
Nothing is asserted.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OBJECTS_PER_SCENE = 10
POSES_PER_SCENE = 3
VF = 1.04  # the demo's variance factor


def _status(field: str) -> int:
    """A /proc/self/status memory field in bytes."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    raise KeyError(field)


def _problem(landmarks: int):
    sys.path.insert(0, str(ROOT))
    from fg_calib.robot import KinematicTree
    from tests.synth import DEMO_URDF, THESIS_PARAMETERS, looking_poses, make_config, synth_problem, table_objects

    tree = KinematicTree.load(DEMO_URDF)
    rng = np.random.default_rng(0)
    cfg = make_config(THESIS_PARAMETERS)
    scenes = [(looking_poses(tree, POSES_PER_SCENE, rng), table_objects(rng, OBJECTS_PER_SCENE))
              for _ in range(max(1, landmarks // OBJECTS_PER_SCENE))]
    problem, _ = synth_problem(tree, cfg, scenes, rng=np.random.default_rng(1))
    return problem


# -- the old code (before graph.marginals), kept as the baseline ----------------------------------

def _old_key_dims(values, keys):
    zero = values.zeroVectors()
    return {k: len(zero.at(k)) for k in keys}


def _old_schur_information(problem, values, axes):
    import gtsam

    present = set()
    for i in range(problem.data_graph.size()):
        present.update(problem.data_graph.at(i).keys())
    pkeys = [k for k in dict.fromkeys(a.key for a in axes) if k in present]
    lkeys = [k for k in problem.landmark_keys if k in present]
    dims = _old_key_dims(values, pkeys)
    ordering = gtsam.Ordering()
    for k in pkeys + lkeys:
        ordering.push_back(k)
    gfg = problem.data_graph.linearize(values)
    h, _ = gfg.hessian(ordering)
    n = sum(dims.values())
    hpp, hpl, hll = h[:n, :n], h[:n, n:], h[n:, n:]
    schur = hpp
    if hll.size:
        x = np.zeros_like(hpl)
        for b in range(0, hll.shape[0], 3):
            blk = hll[b:b + 3, b:b + 3]
            x[:, b:b + 3] = np.linalg.solve(blk, hpl[:, b:b + 3].T).T
        schur = hpp - x @ hpl.T
    offset, pos = {}, 0
    for k in pkeys:
        offset[k], pos = pos, pos + dims[k]
    info = np.zeros((len(axes), len(axes)))
    idx = [(i, offset[a.key] + a.index) for i, a in enumerate(axes) if a.key in offset]
    rows = [i for i, _ in idx]
    cols = [c for _, c in idx]
    info[np.ix_(rows, rows)] = schur[np.ix_(cols, cols)]
    return 0.5 * (info + info.T), 3 * len(problem.observations)


def _old_dense_covariance(problem, values, keys, dims, data_scale=1.0):
    import gtsam

    ordering = gtsam.Ordering()
    for k in keys + list(problem.landmark_keys):
        ordering.push_back(k)
    h, _ = problem.graph.linearize(values).hessian(ordering)
    n = sum(dims.values())
    if data_scale != 1.0:
        prior_order = gtsam.Ordering()
        for k in keys:
            prior_order.push_back(k)
        hp, _ = problem.prior_graph.linearize(values).hessian(prior_order)
        h_prior = np.zeros_like(h)
        h_prior[:n, :n] = hp
        h = h_prior + data_scale * (h - h_prior)
    try:
        return np.linalg.inv(h)[:n, :n]
    except np.linalg.LinAlgError:
        return np.linalg.pinv(h, rcond=1e-15)[:n, :n]


# -- one measurement per child process --------------------------------------------------------------

def _child(landmarks: int, what: str, method: str, out: Path) -> None:
    from fg_calib import analysis

    problem = _problem(landmarks)
    values = problem.initial
    axes = analysis.calibration_axes(problem)
    keys = list(dict.fromkeys(a.key for a in axes))

    def run() -> np.ndarray:
        if what == "schur":
            fn = _old_schur_information if method == "old" else analysis.schur_information
            return fn(problem, values, axes)[0]
        if method == "old":
            return _old_dense_covariance(problem, values, keys, _old_key_dims(values, keys), 1.0 / VF)
        return analysis.parameter_covariance(problem, values, keys, 1.0 / VF)

    Path("/proc/self/clear_refs").write_text("5")  # reset the peak RSS to the current RSS
    base = _status("VmRSS")
    t0 = time.perf_counter()
    result = run()
    seconds = time.perf_counter() - t0
    peak = _status("VmHWM") - base
    # a second run under tracemalloc (which slows Python allocations down: not timed)
    tracemalloc.start()
    run()
    _, traced = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    np.save(out, result)
    print(f"{seconds:.3f} {peak} {traced} {len(problem.landmark_keys)} {result.shape[0]}")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--landmarks", type=int, nargs="+", default=[200, 2000])
    ap.add_argument("--child", nargs=4, metavar=("LANDMARKS", "WHAT", "METHOD", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(int(args.child[0]), args.child[1], args.child[2], Path(args.child[3]))
        return
    mb = 1024.0 ** 2
    print(f"{'landmarks':>9} {'what':>10} {'method':>6} {'time s':>8} {'peak RSS MB':>12} {'traced MB':>10}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.landmarks:
            for what in ("schur", "covariance"):
                results = {}
                for method in ("old", "new"):
                    out = Path(tmp) / f"{n}-{what}-{method}.npy"
                    line = subprocess.run([sys.executable, __file__, "--child", str(n), what, method, str(out)],
                                          check=True, capture_output=True, text=True, cwd=ROOT).stdout.split()
                    seconds, peak, traced, lms, size = line[-5:]
                    results[method] = np.load(out)
                    print(f"{lms:>9} {what:>10} {method:>6} {float(seconds):8.3f} {int(peak) / mb:12.1f} "
                          f"{int(traced) / mb:10.1f}")
                diff = np.abs(results["old"] - results["new"])
                scale = np.abs(results["old"]).max()
                print(f"{'':>9} {what:>10} max |old - new| {diff.max():.3g} (max |old| {scale:.3g}, "
                      f"{size}x{size})")


if __name__ == "__main__":
    main()

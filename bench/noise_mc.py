"""Honest error bars without being told the noise split: a Monte-Carlo of noise.estimate.

    python bench/noise_mc.py [--draws 30] [--shares 0.3 0.7] [--families demo data/families/*/scenario.yaml]
                             [--seed 1000] [--keep DIR] [--no-estimate] [--no-aligned]

Per family (a scenario: ``demo`` is data/demo/scenario.yaml, the OM-P) and per static share s, ``draws``
datasets are simulated (seeds seed, seed+1, ...; the scenario's stereo noise with share s drawn once per
view in the stereo shape, view_sigma 0) and calibrated with the generated config, its static share
removed and ``noise.estimate: true`` (tests/noise_draws.py). Printed per draw: the NEES over the
observable subspace (posterior sigma below 0.2 x the prior's), the variance factor, the estimated static
share per camera (along / across the ray, pooled ± se); per family and share: the mean NEES against the
95 % band of the mean of ``draws`` χ²(k) draws, and the mean estimated share against the truth. Both
NEES are printed: against the truth, and against the truth aligned along the unobservable manifold (a
noiseless twin of each draw solved from its estimate, tests/noise_draws.py: where the data leave a
direction free its curvature otherwise leaks into the sharpest directions); --no-aligned skips the
twin (half the time).
With --no-estimate the same draws are calibrated under the config as it is (the baseline: nothing
static, the per-frame noise averaging down as 1/n). Nothing is asserted.
"""

from __future__ import annotations

import argparse
import glob
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.noise_draws import DEMO_SCENARIO, draw, nees_band  # noqa: E402


def families(names: list[str]) -> list[Path]:
    out = []
    for n in names:
        if n == "demo":
            out.append(DEMO_SCENARIO)
        else:
            out += [Path(p) for p in sorted(glob.glob(n))]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--draws", type=int, default=30)
    ap.add_argument("--shares", type=float, nargs="+", default=[0.3, 0.7])
    ap.add_argument("--families", nargs="+", default=["demo", str(ROOT / "data" / "families" / "*" / "scenario.yaml")])
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--keep", type=Path, help="keep the simulated datasets here")
    ap.add_argument("--no-aligned", action="store_true", help="only the NEES against the truth (no noiseless twin)")
    ap.add_argument("--no-estimate", action="store_true",
                    help="the baseline: calibrate under the config's noise as it is (nothing static), no estimate")
    args = ap.parse_args()
    for fam in families(args.families):
        name = fam.parent.name if fam != DEMO_SCENARIO else "demo (OM-P)"
        for share in args.shares:
            print(f"\n== {name}, static share {share}: {args.draws} draws", flush=True)
            rows = []
            for k in range(args.draws):
                tmp = Path(tempfile.mkdtemp(prefix="noise_mc_"))
                start = time.perf_counter()
                try:
                    d = draw(fam, tmp, share, args.seed + k, estimate=not args.no_estimate, aligned=not args.no_aligned)
                except Exception as err:  # a draw the pipeline refuses is reported, not fatal
                    print(f"  seed {args.seed + k}: failed: {type(err).__name__}: {err}", flush=True)
                    continue
                finally:
                    if args.keep is not None:
                        keep = args.keep / f"{name.split()[0]}_{share}_{args.seed + k}"
                        shutil.copytree(tmp, keep, dirs_exist_ok=True)
                    shutil.rmtree(tmp, ignore_errors=True)
                rows.append(d)
                shares = "; ".join(f"{c} {a:.2f}/{x:.2f} pooled {p:.2f}±{se:.2f}"
                                   for c, (a, x, p, se) in d.shares.items())
                print(f"  seed {d.seed}: NEES {d.nees:6.2f} (aligned {d.nees_aligned:6.2f}; k={d.dof}), "
                      f"variance factor {d.variance_factor:.3f}, "
                      f"{d.rounds} estimates{'' if d.converged else ' (NOT converged)'}; static share along/across: "
                      f"{shares}  [{time.perf_counter() - start:.0f} s]", flush=True)
            if not rows:
                continue
            dofs = {d.dof for d in rows}
            for what, nees in (("NEES", np.array([d.nees for d in rows])),
                               ("aligned NEES", np.array([d.nees_aligned for d in rows]))):
                if np.isnan(nees).all():
                    continue
                if len(dofs) == 1:
                    k = next(iter(dofs))
                    lo, hi = nees_band(len(rows), k)
                    verdict = "inside" if lo <= nees.mean() <= hi else "OUTSIDE"
                    print(f"  mean {what} {nees.mean():.2f} over {len(rows)} draws, k = {k}: 95 % band "
                          f"[{lo:.2f}, {hi:.2f}] -> {verdict}")
                else:  # normalised: each draw's NEES / k, band from the pooled degrees of freedom
                    total = sum(d.dof for d in rows)
                    lo, hi = nees_band(1, total)
                    s = float(np.sum(nees))
                    print(f"  summed {what} {s:.1f} over {len(rows)} draws (Σk = {total}): 95 % band "
                          f"[{lo:.1f}, {hi:.1f}] -> {'inside' if lo <= s <= hi else 'OUTSIDE'}")
            for cam in rows[0].shares:  # none without the estimate
                got = np.array([d.shares[cam] for d in rows if cam in d.shares])
                print(f"  {cam}: estimated static share (mean over draws) along {got[:, 0].mean():.3f}, across "
                      f"{got[:, 1].mean():.3f}, pooled {got[:, 2].mean():.3f} (truth {share}; mean |pooled - truth| "
                      f"{np.mean(np.abs(got[:, 2] - share)):.3f}, mean se {got[:, 3].mean():.3f})")
            vf = np.array([d.variance_factor for d in rows])
            print(f"  variance factor {vf.mean():.3f} (min {vf.min():.3f}, max {vf.max():.3f})", flush=True)


if __name__ == "__main__":
    main()

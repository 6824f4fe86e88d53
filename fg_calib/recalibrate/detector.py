"""Check mode (``--check``): the change detector. The earlier parameters fixed, is the new data
consistent with them (a χ² test)? If not, which link, freed alone, explains it best (see the package
doc)? Writes ``check.yaml`` and prints the table."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from fg_calib import __version__, analysis, export, interrupts, manifest, se3
from fg_calib.config import Config
from fg_calib.graph import ParamSpec, Problem, Values, build_problem
from fg_calib.graph.marginals import marginal_information
from fg_calib.graph.params import axis_names, with_zero
from fg_calib.observations import DataError
from fg_calib.recalibrate.session import RecalibrationError, Session, held_prep, specs_of
from fg_calib.solve import solve

DEFAULT_ALPHA = 0.01  # significance of the --check chi-square test


@dataclass(frozen=True)
class NullDistribution:
    """χ² of the fixed-parameter fit under "nothing changed", with the earlier estimates' own error.

    The earlier estimates are off by δ ~ N(0, Σ_old), which adds J·δ to the new residuals: the
    statistic is Σ wᵢ χ²₁ with weights 1 (dof − n times) and 1 + λᵢ, λ = eig(Σ_old^½ I_new Σ_old^½),
    I_new the new data's information on the held parameters (landmarks and radii marginalised).
    Its p-value uses the moment-matched c·χ²_ν (Satterthwaite). With λ = 0 it is the plain χ²_dof.
    """

    dof: int
    eigenvalues: np.ndarray  # λ

    @property
    def excess(self) -> float:
        """Expected χ² above dof because the earlier estimates are not exact: tr(Σ_old I_new)."""
        return float(np.sum(self.eigenvalues))

    def moments(self) -> tuple[float, float]:
        lam = np.clip(self.eigenvalues, 0.0, None)
        plain = max(self.dof - len(lam), 0)
        mean = plain + float(np.sum(1.0 + lam))
        var = 2.0 * (plain + float(np.sum((1.0 + lam) ** 2)))
        return mean, var

    def sf(self, statistic: float) -> float:
        from scipy.stats import chi2

        if self.dof <= 0:
            return float("nan")
        mean, var = self.moments()
        c, nu = var / (2.0 * mean), 2.0 * mean * mean / var
        return float(chi2.sf(statistic / c, nu))


@dataclass(frozen=True)
class LinkTest:
    joint: str
    parameters: list[str]
    axes: int
    statistic: float  # χ² (scaled) with this joint freed alone
    dof: int
    drop: float  # statistic with everything fixed minus with this joint freed
    p_value: float
    consistent: bool  # freeing this joint alone makes the data consistent
    change: dict[str, Any]  # spec name -> estimated change (xyz/rpy or δ)


@dataclass(frozen=True)
class CheckResult:
    parent: dict[str, Any]
    alpha: float
    observations: int
    landmarks: int
    chi2: float  # sum of squared whitened residuals, earlier parameters fixed
    dof: int
    scale: float  # the parent's variance factor when > 1, else 1
    excess: float  # expected χ² above dof from the earlier estimates' uncertainty
    p_value: float  # with the earlier uncertainty (the verdict's p)
    p_plain: float  # χ²_dof, as if the earlier estimates were exact
    consistent: bool
    links: list[LinkTest] = field(default_factory=list)
    most_likely: str | None = None

    @property
    def statistic(self) -> float:
        return self.chi2 / self.scale

    @property
    def verdict(self) -> str:
        return "consistent" if self.consistent else "inconsistent"

    def document(self) -> dict[str, Any]:
        doc: dict[str, Any] = {
            "fg_calib_version": __version__,
            "parent": self.parent,
            "test": {"verdict": self.verdict, "p_value": self.p_value, "alpha": self.alpha,
                     "chi2": self.chi2, "scale": self.scale, "statistic": self.statistic, "dof": self.dof,
                     "statistic_per_dof": self.statistic / self.dof if self.dof > 0 else float("nan"),
                     "expected_excess": self.excess, "p_value_plain": self.p_plain,
                     "observations": self.observations, "landmarks": self.landmarks,
                     "method": "earlier parameters fixed, landmarks (and class radii) solved by least squares on "
                               "the new data; statistic = chi2 of the whitened residuals / max(1, earlier variance "
                               "factor), dof = residual rows (3 per free object's 3-D view; 3, 2 or 6 per point, "
                               "pixel or pose view of a fixed or attached landmark) - 3 landmarks - radii - the "
                               "fixed landmarks' estimated axes; p_value accounts for the earlier "
                               "estimates' covariance (expected_excess = tr(Sigma_old I_new)), p_value_plain "
                               "treats them as exact"},
        }
        if self.links:
            doc["links"] = [{"joint": t.joint, "parameters": t.parameters, "axes": t.axes,
                             "statistic": t.statistic, "dof": t.dof, "drop": t.drop, "p_value": t.p_value,
                             "consistent_when_freed": t.consistent, "change": t.change} for t in self.links]
        if self.most_likely is not None:
            best = next(t for t in self.links if t.joint == self.most_likely)
            doc["most_likely_moved"] = {"joint": best.joint, "drop": best.drop,
                                        "explains_the_data": best.consistent}
        return doc


def _plain_problem(session: Session, specs: Sequence[ParamSpec]) -> tuple[Config, Problem]:
    """The new data on the earlier model with only ``specs`` free, and the config without robust kernel."""
    # plain least squares: the test statistic is the minimum of the sum of squares over the free
    # variables (a robust kernel's minimiser would overstate it, and converges slowly when misfit)
    cfg = replace(session.cfg, solver=replace(session.cfg.solver, robust="none"))
    prep = held_prep(session, specs)
    return cfg, build_problem(cfg, prep.tree, prep.data, prep.assoc, list(specs))


def _fit(session: Session, specs: Sequence[ParamSpec]) -> tuple[float, int, Problem, Values]:
    """Solve the new data with only ``specs`` free (on the earlier model); chi2 and dof of the data."""
    cfg, problem = _plain_problem(session, specs)
    result = solve(problem.graph, problem.initial, cfg.solver, prepare=problem.prepare)  # graph/batch.py: same numbers
    r = analysis.data_residuals(problem, result.values)
    # the views of fixed and attached landmarks count too (a marker rig has nothing else): their whitened
    # residuals, less the fixed landmarks' estimated axes, which the fit solves like the free landmarks
    targets = [t.sqrt_info @ e for t, e in zip(problem.targets, problem.target_residuals(result.values))]
    chi2 = float(np.sum(r**2)) + float(sum(np.sum(w**2) for w in targets))
    rows = r.size + sum(w.size for w in targets)
    free_axes = sum(len(s.free) for s in specs) + len(problem.radius_keys) + problem.target_unknowns
    return chi2, rows - 3 * len(problem.landmark_keys) - free_axes, problem, result.values


def _new_information(session: Session, values: Values) -> tuple[list[str], np.ndarray]:
    """The new data's information on every parameter axis at the fixed-parameter fit (landmarks
    marginalised, class radii marginalised with their priors), in axis_names(specs) order."""
    _, problem = _plain_problem(session, session.specs)
    axes = [(s.key, int(i)) for s in session.specs for i in s.tangent]
    info = marginal_information([problem.data_graph, problem.radius_priors], with_zero(values, session.specs),
                                [s.key for s in session.specs]).block(axes)
    return axis_names(session.specs), 0.5 * (info + info.T)


def _null(dof: int, info: np.ndarray | None, cov: np.ndarray | None, free: Sequence[int], scale: float
          ) -> NullDistribution:
    """Null distribution with the axes ``free`` re-estimated (they become nuisance: Schur them out)."""
    if info is None or cov is None:
        return NullDistribution(dof, np.zeros(0))
    held = [i for i in range(len(info)) if i not in set(free)]
    i_h = info[np.ix_(held, held)]
    if free:
        f = list(free)
        i_ff = info[np.ix_(f, f)]
        i_h = i_h - info[np.ix_(held, f)] @ np.linalg.pinv(i_ff) @ info[np.ix_(f, held)]
    c = cov[np.ix_(held, held)] / scale  # the statistic is divided by the scale, so is the excess
    w, v = np.linalg.eigh(0.5 * (c + c.T))
    root = v * np.sqrt(np.clip(w, 0.0, None))
    lam = np.linalg.eigvalsh(root.T @ i_h @ root)
    return NullDistribution(dof, np.clip(lam, 0.0, None))


def check(session: Session, alpha: float = DEFAULT_ALPHA, candidates: Sequence[str] = ()) -> CheckResult:
    if not 0.0 < alpha < 1.0:
        raise RecalibrationError(f"--alpha: expected a significance level in (0, 1), got {alpha}")
    chi2, dof, problem, values = _fit(session, [])
    if dof <= 0:
        raise DataError(f"the new data has {len(problem.observations)} observations of "
                        f"{len(problem.landmark_keys)} landmarks and {len(problem.targets)} of fixed or attached "
                        f"landmarks: too few to test (dof {dof}); record more scenes")
    scale = max(1.0, session.parent.variance_factor)
    names = axis_names(session.specs)
    try:
        cov: np.ndarray | None = session.parent.covariance(names)
        _, info = _new_information(session, values)
    except RecalibrationError:
        cov, info = None, None  # no usable earlier covariance: the plain test
    stat = chi2 / scale
    null = _null(dof, info, cov, [], scale)
    p = null.sf(stat)
    res = CheckResult(session.parent.reference(), alpha, len(problem.observations) + len(problem.targets),
                      len(problem.landmark_keys),
                      chi2, dof, scale, null.excess, p, NullDistribution(dof, np.zeros(0)).sf(stat), p >= alpha)
    if res.consistent:
        return res
    joints = list(candidates) or list(dict.fromkeys(s.joint for s in session.specs))
    links = []
    for j in joints:
        specs = specs_of(session.specs, [j])
        c2, d2, _, fitted = _fit(session, specs)
        change: dict[str, Any] = {}
        for s in specs:
            if s.kind == "origin":
                est = se3.xyz_rpy_dict(s.value(fitted))
                change[s.name] = {a: est[a] for a in s.free}
            else:
                change[s.name] = float(s.value(fitted)[0])
        free = [i for i, n in enumerate(names) if n in set(axis_names(specs))]
        pj = _null(d2, info, cov, free, scale).sf(c2 / scale)
        links.append(LinkTest(j, [s.name for s in specs], sum(len(s.free) for s in specs), c2 / scale, d2,
                              (chi2 - c2) / scale, pj, pj >= alpha, change))
    best = max(links, key=lambda t: t.drop) if links else None
    return replace(res, links=links, most_likely=best.joint if best else None)


CHECK_FILE = "check.yaml"


def write_check(result: CheckResult, out_dir: Path, inputs: Sequence[Path], folders: Sequence[Path] = ()) -> Path:
    """Write ``check.yaml`` into ``out_dir`` (created if needed; other files there are left alone).

    An existing check.yaml is replaced only if fg_calib wrote it (the folder's manifest lists it, or it
    is an older fg_calib's); the manifest gains check.yaml (docs/outputs.md, "The manifest")."""
    shown, out_dir = Path(out_dir), export.resolve_target(Path(out_dir))
    export.check_not_input(out_dir, inputs, folders)
    header = f"# fg_calib {__version__} recalibrate --check: is the new data consistent with the earlier calibration?\n"
    if not out_dir.exists() or (out_dir.is_dir() and not any(out_dir.iterdir())):
        with export.atomic_dir(shown, "check") as tmp:
            export.write_yaml(tmp / CHECK_FILE, result.document(), header)
        return shown / CHECK_FILE
    if not out_dir.is_dir():
        raise export.OutputError(f"--out {shown} is an existing file: give a folder for check.yaml")
    found = manifest.read(out_dir)
    legacy = manifest.legacy_kind(out_dir) if found is None else None
    target = out_dir / CHECK_FILE
    if target.exists() or target.is_symlink():
        ours = (CHECK_FILE in found.files if found is not None
                else target.is_file() and not target.is_symlink() and manifest.is_legacy_check(target))
        if not ours:
            raise export.OutputError(f"{shown / CHECK_FILE} was not written by fg_calib (it is not in {manifest.NAME}) "
                                     "and would be overwritten: move it away or give another --out")
    listed = (found.files if found is not None
              else frozenset(manifest.files_in(out_dir)) if legacy is not None else frozenset())
    kind = found.kind if found is not None else legacy or "check"
    for stale in out_dir.glob(f".{CHECK_FILE}.tmp-*"):  # left by a killed --check
        if stale.name.rsplit("-", 1)[-1].isdigit() and not export.alive(int(stale.name.rsplit("-", 1)[-1])):
            stale.unlink(missing_ok=True)
    tmp = out_dir / f".{CHECK_FILE}.tmp-{os.getpid()}"
    try:
        export.write_yaml(tmp, result.document(), header)
        with interrupts.shielded():
            os.replace(tmp, target)
            manifest.write(out_dir, kind, listed | {CHECK_FILE})
    except OSError as err:
        raise export.OutputError(f"cannot write {CHECK_FILE} into {shown}: {export.os_reason(err)}") from err
    finally:
        with interrupts.shielded():
            tmp.unlink(missing_ok=True)
    return shown / CHECK_FILE


def _p(p: float) -> str:
    return "<1e-300" if p == 0.0 else f"{p:.3g}"


def print_check(result: CheckResult, console) -> None:
    from rich.table import Table

    per = result.statistic / result.dof
    scale = f" (scaled by the earlier variance factor {result.scale:.2f})" if result.scale > 1 else ""
    console.print(f"new data vs the earlier calibration {result.parent['result']}: {result.observations} observations "
                  f"of {result.landmarks} landmarks")
    console.print(f"chi-square {result.statistic:.1f} on {result.dof} dof{scale}, {per:.2f} per dof "
                  f"(expected excess from the earlier estimates' uncertainty {result.excess:.1f}): "
                  f"p = {_p(result.p_value)} (alpha {result.alpha:g}): {result.verdict}")
    if not result.links:
        return
    table = Table(title="freeing one link at a time (earlier estimates for all others)")
    for col in ("link", "axes", "chi-square", "drop", "p", "consistent", "change (m, rad)"):
        table.add_column(col, justify="left" if col in ("link", "change (m, rad)") else "right")
    for t in sorted(result.links, key=lambda t: -t.drop):
        parts = []
        for name, c in t.change.items():
            if isinstance(c, dict):
                parts.append(" ".join(f"{a} {v:+.4f}" for a, v in c.items()))
            else:
                parts.append(f"{name} {c:+.4f}")
        table.add_row(t.joint, str(t.axes), f"{t.statistic:.1f}", f"{t.drop:.1f}", _p(t.p_value),
                      "yes" if t.consistent else "no", "; ".join(parts))
    console.print(table)
    best = next(t for t in result.links if t.joint == result.most_likely)
    console.print(f"most likely moved: {best.joint} (chi-square drop {best.drop:.1f}; "
                  + ("freeing it alone makes the data consistent)" if best.consistent
                     else "freeing it alone does not make the data consistent: more than one link may have "
                          "moved, try --free with several)"))

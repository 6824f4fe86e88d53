"""The verdict: the one line a person reads first (terminal summary, report.html, calibration.yaml's
``verdict``), built from calibration.yaml's document alone, so that ``inspect RESULT_DIR`` of an
older result folder gives one too (every key is optional: what is missing is left out or said).

Four parts, in this order (docs/outputs.md, "verdict"):

* accuracy: the held-out self-check's median against the nominal URDF's (``self_check``), or, without
  a self-check, the in-sample cross-camera medians (which any over-fitted model makes small: said so);
* the fixed and attached landmarks (``self_check.targets``): per measure the nominal -> held-out RMS, or
  why they do not generalise;
* directions the data leave to the prior (``unobservable``, ``weakly_observable``): harmless or not for
  the objects when the direction carries its effect (``effect_mm``), otherwise structural or not;
* noise settings per camera (``residuals.per_camera``'s whitened RMS: ≈ 1 when they fit);
* what to look at: outlier scenes of the self-check, views far beyond the noise, a robust kernel that
  down-weighted more than noise explains, ``warnings``.

Stage order: before calibration_file, which writes the verdict into the document it builds; it reads
plain mappings and imports nothing of fg_calib.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

# whitened RMS inside this band: the camera's noise settings fit its residuals (a factor 1.5 either way
# is within what a few hundred residuals and a per-view systematic part make of a right setting)
NOISE_FITS = (0.67, 1.5)
# a direction moving the objects by less than this (mm) cannot matter to a grasp
HARMLESS_MM = 0.1
# a view this many noise sigmas off is worth looking at whatever the kernel did with it
VIEW_SIGMAS = 5.0
NOISE_KEYS = "noise.sigma_lateral / range_a / view_sigma (noise.sigma for the isotropic model)"


@dataclass(frozen=True)
class Verdict:
    headline: str  # one line, the parts joined by "; "
    details: tuple[str, ...]  # one line per finding, in the headline's order
    ok: bool  # nothing to act on: improved, generalises, no harmful direction, noise fits, nothing to look at

    def as_dict(self) -> dict[str, Any]:
        """calibration.yaml's ``verdict`` block."""
        return {"headline": self.headline, "details": list(self.details), "ok": self.ok}


@dataclass(frozen=True)
class Part:
    headline: str
    details: tuple[str, ...] = ()
    ok: bool = True


def verdict(doc: Mapping[str, Any]) -> Verdict:
    parts = [p for p in (accuracy(doc), targets(doc), directions(doc), noise(doc)) if p is not None]
    if not parts:
        return Verdict("no figures to judge this calibration by (calibration.yaml lacks cross_camera, "
                       "unobservable and residuals)", (), False)
    parts.append(look_at(doc))
    return Verdict("; ".join(p.headline for p in parts), tuple(d for p in parts for d in p.details),
                   all(p.ok for p in parts))


# -- reading the document defensively (older files lack keys; a NaN median is no figure) -------------

def mapping(doc: Any, *keys: str) -> Mapping[str, Any]:
    """doc[k1][k2]…, or {} when a key is missing or not a mapping."""
    for k in keys:
        doc = doc.get(k) if isinstance(doc, Mapping) else None
    return doc if isinstance(doc, Mapping) else {}


def number(doc: Any, *keys: str) -> float | None:
    """doc[k1][k2]… as a finite float, or None."""
    v = mapping(doc, *keys[:-1]).get(keys[-1]) if keys else doc
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return float(v)


def entries(doc: Any, key: str) -> list[Mapping[str, Any]]:
    v = doc.get(key) if isinstance(doc, Mapping) else None
    return [e for e in v if isinstance(e, Mapping)] if isinstance(v, Sequence) and not isinstance(v, str) else []


def mm(metres: float) -> str:
    v = metres * 1000
    return f"{v:.2f}" if abs(v) < 0.95 else f"{v:.1f}"


def plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


# -- the parts -------------------------------------------------------------------------------------

def accuracy(doc: Mapping[str, Any]) -> Part | None:
    """Held-out against the nominal URDF when the self-check ran, else in-sample before/after."""
    sc = mapping(doc, "self_check")
    held, nominal, inside = (number(sc, k, "median") for k in ("held_out", "nominal", "in_sample"))
    if inside is None:
        inside = number(doc, "cross_camera", "after", "median")
    reading = sc.get("reading")
    details = (f"self-check: {reading}",) if isinstance(reading, str) and reading else ()
    if held is not None and nominal is not None:
        vs = f" vs {mm(inside)} mm in-sample" if inside is not None else ""
        if sc.get("generalises") is False:
            # a scene that disagrees with the others is not an over-fit: say which it is
            outliers = [str(s) for s in sc.get("outlier_scenes") or [] if isinstance(s, int)]
            cause = (f"scene{'s' if len(outliers) > 1 else ''} {', '.join(outliers)} "
                     f"disagree{'' if len(outliers) > 1 else 's'} with the others" if outliers else "over-fitted")
            return Part(f"does not generalise: held-out {mm(held)} mm{vs} (nominal URDF {mm(nominal)} mm): {cause}",
                        details, ok=False)
        if held < nominal:
            return Part(f"improved from {mm(nominal)} to {mm(held)} mm held-out"
                        + (f" ({mm(inside)} mm in-sample)" if inside is not None else ""), details)
        return Part(f"no better than the nominal URDF held out: {mm(nominal)} -> {mm(held)} mm", details, ok=False)
    before, after = (number(doc, "cross_camera", k, "median") for k in ("before", "after"))
    if before is None or after is None:
        return None
    # 3 scenes: selfcheck.MIN_SCENES (not imported: the verdict reads calibration.yaml's document alone)
    why = ("in-sample only: no held-out self-check in this result (it needs 3 or more scenes with landmarks "
           "and no --no-check); an over-fitted model looks as good in-sample",)
    if after < before:
        return Part(f"improved from {mm(before)} to {mm(after)} mm in-sample", why)
    return Part(f"not improved: {mm(before)} -> {mm(after)} mm in-sample", why, ok=False)


MEASURE_NAMES = {"point_mm": "points", "pixel_px": "pixels", "position_mm": "position",
                 "orientation_deg": "orientation"}


def targets(doc: Mapping[str, Any]) -> Part | None:
    """The fixed and attached landmarks' held-out self-check (``self_check.targets``): per measure its nominal
    -> held-out RMS, or why it does not generalise (an outlier scene, over-fitted, or held-out residuals beyond
    what the noise and the covariance predict)."""
    t = mapping(doc, "self_check", "targets")
    measures = mapping(t, "measures")
    if not measures:
        return None
    reading = t.get("reading")
    details = (f"self-check of the landmarks: {reading}",) if isinstance(reading, str) and reading else ()
    shown, bad = [], []
    for name, m in measures.items():
        held, inside, nominal = (number(m, k, "rms") for k in ("held_out", "in_sample", "nominal"))
        expected = number(m, "expected_rms")
        if held is None or inside is None:
            continue
        unit = str(m.get("unit", ""))
        label = MEASURE_NAMES.get(str(name), str(name))
        shown.append(f"{label} {f'{nominal:.3g} -> ' if nominal is not None else ''}{held:.3g} {unit}")
        outliers = [str(s) for s in m.get("outlier_scenes") or [] if isinstance(s, int)]
        if outliers:
            bad.append(f"{label}: scene{'s' if len(outliers) > 1 else ''} {', '.join(outliers)} "
                       f"disagree{'' if len(outliers) > 1 else 's'} with the others")
        elif m.get("overfits") is True:
            bad.append(f"{label}: over-fitted ({held:.3g} {unit} held-out vs {inside:.3g} in-sample)")
        elif m.get("fits") is False and expected:
            bad.append(f"{label}: held-out {held:.3g} {unit} is {held / expected:.1f}× what the noise and the "
                       "covariance predict (the model does not fit)")
    if not shown:
        return None
    if bad:
        return Part("landmarks do not generalise: " + "; ".join(bad), details, ok=False)
    return Part("landmarks held out (RMS, nominal -> calibrated): " + ", ".join(shown), details)


def direction_kind(d: Mapping[str, Any]) -> str:
    """harmless | harmful (by its effect on the objects), else structural | undetermined (by its note)."""
    effect = number(d, "effect_mm")
    if effect is not None:
        return "harmless" if effect < HARMLESS_MM else "harmful"
    note = d.get("note")
    return "structural" if isinstance(note, str) and note.startswith("structural") else "undetermined"


def directions(doc: Mapping[str, Any]) -> Part | None:
    if "unobservable" not in doc and "weakly_observable" not in doc:
        return None
    found = [("unobservable", d) for d in entries(doc, "unobservable")]
    found += [("weak", d) for d in entries(doc, "weakly_observable")]
    if not found:
        return Part("the data determine every direction")
    n_unobs = sum(1 for k, _ in found if k == "unobservable")
    n_weak = len(found) - n_unobs
    noun = "direction" if len(found) == 1 else "directions"
    count = (f"{n_unobs} unobservable and {n_weak} weak {noun}" if n_unobs and n_weak else
             f"{n_unobs} unobservable {noun}" if n_unobs else f"{n_weak} weak {noun}")
    kinds = [direction_kind(d) for _, d in found]
    harmful = [number(d, "effect_mm") or 0.0 for (_, d), k in zip(found, kinds) if k == "harmful"]
    words = {"harmless": "harmless for the objects", "structural": "structural",
             "harmful": f"moving the objects by up to {max(harmful, default=0.0):.1f} mm"}
    if len(set(kinds)) == 1 and kinds[0] != "undetermined":
        qualifier = ", " + ("all " if len(found) > 1 and kinds[0] != "harmful" else "") + words[kinds[0]]
        if kinds[0] == "structural":
            qualifier += " (the prior decides it)" if len(found) == 1 else " (the prior decides them)"
    else:
        named = [f"{kinds.count(k)} {words[k]}" for k in ("harmful", "harmless", "structural") if k in kinds]
        qualifier = f" ({', '.join(named)})" if named else ""
    details = []
    for (kind, d), k in zip(found, kinds):
        ratio = number(d, "sigma_ratio")
        head = f"{kind} direction {d.get('direction', '?')}" + (f" (σ ratio {ratio:.2f})" if ratio is not None else "")
        effect = d.get("effect") if isinstance(d.get("effect"), str) else None
        if k == "harmless":
            e = number(d, "effect_mm") or 0.0
            why = f"harmless for the objects ({f'{e:.2f} mm' if e >= 0.01 else 'below 0.01 mm'})"
        elif k == "harmful":
            why = effect or f"moves the objects by {number(d, 'effect_mm'):.1f} mm"
        else:
            why = str(d.get("note") or "the prior decides it")
        fix = d.get("suggestion")
        details.append(f"{head}: {why}" + (f"; fix: {fix}" if isinstance(fix, str) and fix else ""))
    return Part(count + qualifier, tuple(details), ok="harmful" not in kinds)


def noise(doc: Mapping[str, Any]) -> Part | None:
    """Per camera whitened RMS inside NOISE_FITS, or (older files) √variance factor over all cameras."""
    lo, hi = NOISE_FITS
    cams = {name: w for name, c in mapping(doc, "residuals", "per_camera").items()
            if (w := number(c, "whitened_rms")) is not None}
    targets: dict[str, tuple[float, str]] = {}  # what -> (whitened RMS, the noise key to change)
    for name, t in mapping(doc, "residuals", "targets").items():
        parts = {p: w for p in ("position_mm", "orientation_deg") if (w := number(t, p, "whitened_rms")) is not None}
        if parts:  # a pose landmark: its position and orientation noise apart
            targets.update({f"{name} {p.split('_')[0]}": (w, "noise.pose_position" if p == "position_mm" else
                                                           "noise.pose_rotation") for p, w in parts.items()})
        elif (w := number(t, "whitened_rms")) is not None:
            targets[name] = (w, "noise.pixel_sigma / pixel_view_sigma" if t.get("unit") == "px" else NOISE_KEYS)
    if not cams and targets:  # a rig of fixed or attached landmarks only: judged per landmark
        return _landmark_noise(targets)
    if not cams:
        vf = number(doc, "residuals", "variance_factor")
        if vf is None or vf < 0:
            return None
        w = math.sqrt(vf)
        if lo <= w <= hi:
            return Part(f"noise settings fit (variance factor {vf:.2f})")
        return Part(f"noise settings do not fit (variance factor {vf:.2f})",
                    (f"whitened RMS {w:.2f} σ over all cameras: {'raise' if w > hi else 'lower'} {NOISE_KEYS} "
                     f"about ×{w:.2g}",), ok=False)
    bad = {n: w for n, w in cams.items() if not lo <= w <= hi}
    details = []
    for name, w in cams.items() if bad else ():  # all fit: the headline says it all
        if name not in bad:
            details.append(f"camera {name}: whitened RMS {w:.2f} σ: its noise settings fit")
        else:
            change, why = (("raise", "its residuals are larger than its noise settings say") if w > hi else
                           ("lower", "its noise settings are more pessimistic than its residuals"))
            details.append(f"camera {name}: whitened RMS {w:.2f} σ, outside {lo:g}–{hi:g}: {why}; {change} "
                           f"{NOISE_KEYS} for this camera (its cameras: entry's noise:) about ×{w:.2g}, "
                           "or look at its worst views")
    if not bad:
        which = ("the camera" if len(cams) == 1 else "both cameras" if len(cams) == 2 else
                 f"all {len(cams)} cameras")
        return Part(f"noise settings fit {which}", tuple(details))
    named = ", ".join(f"{n} ({w:.2f} σ: {'raise' if w > hi else 'lower'} its noise)" for n, w in bad.items())
    return Part(f"noise settings do not fit camera{'s' if len(bad) > 1 else ''} {named}", tuple(details), ok=False)


def _landmark_noise(targets: Mapping[str, tuple[float, str]]) -> Part:
    """NOISE_FITS on each fixed or attached landmark's whitened RMS (residuals.targets; a pose landmark's
    position and orientation apart), with the noise key to change."""
    lo, hi = NOISE_FITS
    shown = ", ".join(f"{n} {w:.2f} σ" for n, (w, _) in targets.items())
    bad = {n: (w, key) for n, (w, key) in targets.items() if not lo <= w <= hi}
    if not bad:
        return Part(f"noise settings fit the landmark views (whitened RMS {shown})")
    details = tuple(f"landmark {n}: whitened RMS {w:.2f} σ, outside {lo:g}–{hi:g}: {'raise' if w > hi else 'lower'} "
                    f"{key} of the cameras that see it about ×{w:.2g}, or set noise: {{estimate: true}}"
                    for n, (w, key) in bad.items())
    return Part(f"noise settings do not fit the views of landmark{'s' if len(bad) > 1 else ''} "
                f"{', '.join(f'{n} ({w:.2f} σ)' for n, (w, _) in bad.items())}", details, ok=False)


def chi3_tail(k: float) -> float:
    """P(|x| > k) for a 3-D standard normal x: the share of sound views a kernel of width k down-weights."""
    return math.erfc(k / math.sqrt(2)) + math.sqrt(2 / math.pi) * k * math.exp(-k * k / 2)


def look_at(doc: Mapping[str, Any]) -> Part:
    """Outlier scenes, views beyond VIEW_SIGMAS, an unexpectedly busy robust kernel, warnings."""
    items: list[str] = []
    details: list[str] = []
    outliers = [s for s in mapping(doc, "self_check").get("outlier_scenes") or [] if isinstance(s, int)]
    marked = [s for s in mapping(doc, "self_check", "targets").get("outlier_scenes") or []
              if isinstance(s, int) and s not in outliers]
    if marked:
        items.append(f"scene{'s' if len(marked) > 1 else ''} {', '.join(map(str, marked))}")
        details.append(f"look at scene{'s' if len(marked) > 1 else ''} {', '.join(map(str, marked))}: left out, its "
                       "landmark residuals are far above the other scenes' (a moved camera or landmark, a wrong "
                       "bag?)")
    if outliers:
        items.append(f"scene{'s' if len(outliers) > 1 else ''} {', '.join(map(str, outliers))}")
        details.append(f"look at scene{'s' if len(outliers) > 1 else ''} {', '.join(map(str, outliers))}: "
                       "left out, its cross-camera distance is far above the other scenes' (a moved camera, a "
                       "bumped object, a wrong bag?)")
    res = mapping(doc, "residuals")
    far = [w for w in entries(res, "worst_views") if (number(w, "whitened_norm") or 0.0) > VIEW_SIGMAS]
    if far:
        items.append(f"{plural(len(far), 'view')} beyond {VIEW_SIGMAS:g} σ")
        for w in far:
            r = number(w, "residual")
            details.append(f"look at the view of scene {w.get('scene', '?')}, landmark {w.get('landmark', '?')} "
                           f"({w.get('label', '?')}) by the {w.get('camera', '?')} camera: "
                           f"{number(w, 'whitened_norm'):.1f} σ" + (f", {mm(r)} mm" if r is not None else ""))
    down = mapping(res, "downweighted")
    count, of, k = number(down, "count"), number(down, "of"), number(down, "threshold")
    if count and of and k is not None:
        expected = of * chi3_tail(k)
        busy = count > max(2 * expected, expected + 3)
        if busy:
            items.append(f"{int(count)} down-weighted views")
        details.append(f"the robust kernel down-weighted {int(count)} of {int(of)} views (beyond {k:g} σ; about "
                       f"{expected:.0f} expected from the noise alone)"
                       + (": more than noise explains, see the worst views" if busy else ""))
    warnings = [w for w in doc.get("warnings") or [] if isinstance(w, str)]
    if warnings:
        items.append(plural(len(warnings), "warning"))
        details += [f"warning: {w}" for w in warnings]
    if not items:
        return Part("no scene or view stands out", tuple(details))
    return Part("look at " + ", ".join(items), tuple(details), ok=False)

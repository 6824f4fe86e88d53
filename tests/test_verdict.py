"""verdict(doc) on hand-built calibration.yaml documents: each part says what the document shows, and
an older document (keys missing) still gets a verdict."""

from __future__ import annotations

import pytest
import yaml

from fg_calib.cli import main
from fg_calib.verdict import chi3_tail, verdict

STRUCTURAL = {"direction": "0.66·joint6.angle − 0.66·arm_camera_joint.roll", "sigma_ratio": 1.0, "eigenvalue": 0.0,
              "components": {"joint6.angle": 0.66, "arm_camera_joint.roll": -0.66},
              "note": "structural: the mount's roll absorbs joint6's angle", "suggestion": "lock joint6.angle"}
WEAK = {"direction": "0.72·head_camera.y − 0.54·head_pan", "sigma_ratio": 0.26, "eigenvalue": 2e-5,
        "components": {"head_camera.y": 0.72, "head_pan.angle": -0.54},
        "note": "weakly determined: the data leave it mostly to the prior", "suggestion": "add head poses"}


def base() -> dict:
    """A sound run without a self-check: improved in-sample, one structural direction, noise fits."""
    return {
        "unobservable": [dict(STRUCTURAL)], "weakly_observable": [],
        "residuals": {"variance_factor": 1.04,
                      "per_camera": {"chest": {"observations": 50, "rms": 0.0027, "whitened_rms": 0.94},
                                     "arm": {"observations": 110, "rms": 0.0031, "whitened_rms": 1.05}},
                      "worst_views": [{"scene": 7, "landmark": 33, "camera": "arm", "label": "apple",
                                       "whitened_norm": 4.4, "residual": 0.0091}],
                      "downweighted": {"count": 2, "of": 160, "threshold": 2.8}},
        "cross_camera": {"before": {"median": 0.0197}, "after": {"median": 0.0033}},
    }


def self_check(held: float, inside: float, nominal: float, generalises: bool, outliers=()) -> dict:
    return {"method": "k-fold", "folds": 4, "held_out": {"median": held, "p90": 2 * held},
            "in_sample": {"median": inside, "p90": 2 * inside}, "nominal": {"median": nominal, "p90": 2 * nominal},
            "generalises": generalises, "reading": f"held-out {held * 1000:.1f} mm", "outlier_scenes": list(outliers),
            "scenes": []}


def test_a_sound_run_without_self_check_says_in_sample():
    v = verdict(base())
    assert v.ok
    assert v.headline.startswith("improved from 19.7 to 3.3 mm in-sample")
    assert "1 unobservable direction, structural" in v.headline
    assert "noise settings fit both cameras" in v.headline
    assert v.headline.endswith("no scene or view stands out")
    assert any("no held-out self-check" in d for d in v.details)
    assert any("lock joint6.angle" in d for d in v.details)  # the fix travels with the direction
    assert v.as_dict() == {"headline": v.headline, "details": list(v.details), "ok": True}


def test_held_out_improvement_and_generalising():
    doc = {**base(), "self_check": self_check(0.0036, 0.0033, 0.0197, True)}
    v = verdict(doc)
    assert v.ok and v.headline.startswith("improved from 19.7 to 3.6 mm held-out (3.3 mm in-sample)")
    assert "self-check: held-out 3.6 mm" in v.details


def test_over_fitted_does_not_generalise():
    doc = {**base(), "self_check": self_check(0.009, 0.003, 0.0197, False)}
    v = verdict(doc)
    assert not v.ok
    assert v.headline.startswith("does not generalise: held-out 9.0 mm vs 3.0 mm in-sample (nominal URDF 19.7 mm): "
                                 "over-fitted;")


def test_a_scene_that_disagrees_is_named():
    doc = {**base(), "self_check": self_check(0.0041, 0.0033, 0.0197, False, outliers=[4])}
    v = verdict(doc)
    assert not v.ok
    assert v.headline.startswith("does not generalise: held-out 4.1 mm vs 3.3 mm in-sample (nominal URDF 19.7 mm): "
                                 "scene 4 disagrees with the others;")
    assert v.headline.endswith("look at scene 4")
    assert any(d.startswith("look at scene 4: left out") for d in v.details)


def test_not_improved():
    doc = base()
    doc["cross_camera"]["after"]["median"] = 0.025
    assert verdict(doc).headline.startswith("not improved: 19.7 -> 25.0 mm in-sample")
    doc = {**base(), "self_check": self_check(0.021, 0.003, 0.0197, True)}
    v = verdict(doc)
    assert not v.ok and v.headline.startswith("no better than the nominal URDF held out: 19.7 -> 21.0 mm")


def test_directions_harmless_or_not_by_their_effect():
    doc = base()
    doc["unobservable"][0].update(effect_mm=0.02, effect="moves the objects by 0.02 mm")
    v = verdict(doc)
    assert "1 unobservable direction, harmless for the objects" in v.headline and v.ok
    doc["weakly_observable"] = [dict(WEAK, effect_mm=2.3, effect="grasp error at the objects up to 2.3 mm")]
    v = verdict(doc)
    assert not v.ok
    assert ("1 unobservable and 1 weak directions (1 moving the objects by up to 2.3 mm, 1 harmless for the objects)"
            in v.headline)
    assert any(d.startswith("weak direction 0.72·head_camera.y") and "σ ratio 0.26" in d
               and "grasp error at the objects up to 2.3 mm" in d for d in v.details)
    doc["weakly_observable"][0]["effect_mm"] = 0.05
    assert "1 unobservable and 1 weak directions, all harmless for the objects" in verdict(doc).headline


def test_directions_without_effect_structural_or_counted():
    doc = base()
    doc["unobservable"].append(dict(STRUCTURAL, direction="joint7.angle"))
    assert "2 unobservable directions, all structural (the prior decides them)" in verdict(doc).headline
    doc["weakly_observable"] = [dict(WEAK)]
    assert "2 unobservable and 1 weak directions (2 structural);" in verdict(doc).headline
    doc = base()
    doc["unobservable"] = []
    assert "the data determine every direction" in verdict(doc).headline


@pytest.mark.parametrize(("rms", "change"), [(2.1, "raise"), (0.4, "lower")])
def test_noise_does_not_fit_one_camera(rms, change):
    doc = base()
    doc["residuals"]["per_camera"]["arm"]["whitened_rms"] = rms
    v = verdict(doc)
    assert not v.ok
    assert f"noise settings do not fit camera arm ({rms:.2f} σ: {change} its noise)" in v.headline
    arm = next(d for d in v.details if d.startswith("camera arm"))
    assert change in arm and "sigma_lateral" in arm and f"×{rms:.2g}" in arm
    assert any(d.startswith("camera chest") and "fit" in d for d in v.details)


def test_views_warnings_and_a_busy_kernel_to_look_at():
    doc = base()
    doc["residuals"]["worst_views"].insert(0, {"scene": 3, "landmark": 12, "camera": "chest", "label": "orange",
                                               "whitened_norm": 8.2, "residual": 0.03})
    doc["residuals"]["downweighted"]["count"] = 40
    doc["warnings"] = ["the variance factor is 4.2", "joint2.angle sits at its bound"]
    v = verdict(doc)
    assert not v.ok
    assert "look at 1 view beyond 5 σ, 40 down-weighted views, 2 warnings" in v.headline
    assert any("scene 3, landmark 12 (orange) by the chest camera: 8.2 σ, 30.0 mm" in d for d in v.details)
    assert "warning: joint2.angle sits at its bound" in v.details
    # a kernel down-weighting what noise alone would (about 5 % at 2.8 σ) is no finding
    assert chi3_tail(2.8) == pytest.approx(0.0494, abs=1e-3)
    doc = base()
    doc["residuals"]["downweighted"]["count"] = 9
    assert verdict(doc).ok


def test_older_or_partial_documents():
    doc = base()
    del doc["residuals"]["per_camera"]
    assert "noise settings fit (variance factor 1.04)" in verdict(doc).headline
    doc["residuals"]["variance_factor"] = 4.0
    assert "noise settings do not fit (variance factor 4.00)" in verdict(doc).headline
    assert verdict({}).headline.startswith("no figures to judge")
    # NaN medians (no landmarks), wrong types: left out, never an exception
    odd = {"cross_camera": {"before": {"median": float("nan")}, "after": {"median": 0.003}},
           "self_check": {"held_out": "?", "outlier_scenes": "x"}, "unobservable": None, "warnings": [3],
           "residuals": {"per_camera": {"arm": {"whitened_rms": None}}, "worst_views": None}}
    v = verdict(odd)
    assert v.headline == "the data determine every direction; no scene or view stands out"


def test_inspect_of_an_older_result_prints_a_verdict_first(capsys, tmp_path):
    """`inspect RESULT_DIR` of a calibration.yaml written before the verdict existed still shows one, first."""
    doc = {"robot": {"name": "r", "urdf": "r.urdf", "base_frame": "base"},
           "parameters": {"joint1": {"kind": "angle", "joint": "joint1", "estimate": 0.01, "sigma": 0.001,
                                     "prior_sigma": 0.39, "shrinkage": 0.99}},
           **base()}
    (tmp_path / "calibration.yaml").write_text(yaml.safe_dump(doc, allow_unicode=True), encoding="utf-8")
    capsys.readouterr()
    assert main(["inspect", str(tmp_path)]) == 0
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("verdict: improved from 19.7 to 3.3 mm in-sample; 1 unobservable direction")
    assert lines[1].startswith("  - in-sample only")


def test_a_landmark_only_rig_is_judged_by_its_landmarks_noise_each_pose_part_apart():
    """No free objects (no per_camera): each landmark's whitened RMS, a pose landmark's position and orientation
    apart, since one noise setting too loose and the other too tight average to a 'fitting' whitened_rms."""
    doc = {"residuals": {"variance_factor": 2.14, "targets": {"board": {
        "unit": "m, rad", "whitened_rms": 1.46, "position_mm": {"rms": 0.9, "whitened_rms": 0.54},
        "orientation_deg": {"rms": 0.19, "whitened_rms": 2.0}}}}}
    v = verdict(doc)
    assert "noise settings do not fit the views of landmarks board position (0.54 σ), board orientation (2.00 σ)" \
        in v.headline and not v.ok
    assert any("lower noise.pose_position" in d and "×0.54" in d for d in v.details)
    assert any("raise noise.pose_rotation" in d and "×2" in d for d in v.details)
    doc["residuals"]["targets"]["board"]["position_mm"]["whitened_rms"] = 1.1
    doc["residuals"]["targets"]["board"]["orientation_deg"]["whitened_rms"] = 0.9
    assert "noise settings fit the landmark views (whitened RMS board position 1.10 σ, board orientation 0.90 σ)" \
        in verdict(doc).headline
    led = {"residuals": {"targets": {"led": {"unit": "px", "whitened_rms": 1.8}}}}
    assert any("raise noise.pixel_sigma / pixel_view_sigma" in d for d in verdict(led).details)

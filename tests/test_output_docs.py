"""docs/outputs.md names every key calibration.yaml holds, and every kind of terminal ``warning:`` line.

Three runs through the CLI: the demo (configs/demo.yaml with ``noise.estimate: true``: free objects, 3-D
cameras, the cross-camera self-check, the 3-D noise estimate), a simulated stand camera seeing a four-point
target on the gripper in pixels (attached landmark with estimated axes, ``intrinsics.free``, the 2-D noise
estimate, the landmarks' self-check) and a wrist camera measuring a fixed board's 6-DOF poses (plain-file
samples; ``residuals.pose``, ``fixed_landmarks``, the pose noise estimate, ``--pose-folds interleaved``), and
``recalibrate``'s hold mode on the board's data (its extra keys, held and freed parameter entries).
Every key path of their calibration.yaml files is walked: nested mappings, list items by their mapping keys;
keys that are names (a parameter, camera, landmark, class label, joint, calibration axis, dropped-view reason,
intrinsics entry or distortion coefficient) are replaced by a stand-in name and only what lies below them is checked.
Each remaining key (its own name, wherever it sits) must be written in backticks in outputs.md's
"calibration.yaml" section (or, for the recalibration, its "recalibrate" section).

Not walked (these runs make none of them; outputs.md lists them): ``warnings``' texts (checked below by kind),
``radii``, ``residuals.pixels`` (2-D views of free objects), ``solver``'s ``--incremental`` keys and
``recalibrate --check``'s check.yaml (it needs free objects).

The warnings: every kind the code can print after a run (the sentences of ``analysis.bound_warnings`` /
``fit_warnings``, ``noise_model.ray_warnings``, ``analysis.Leverage.warning`` and the console's own
``warning:`` lines) must be a row of outputs.md's warnings table; a new kind (another ``out.append`` in those
functions, another ``"warning: ...`` literal in the package) fails the test until it is listed here and there.

And ``fgcalib --help`` and every subcommand's cite only the docs that ship in the package.
"""

from __future__ import annotations

import argparse
import copy
import inspect
import re
import time
from pathlib import Path

import pytest
import yaml

from fg_calib import analysis, cli, console, noise_model
from fg_calib.sim import simulate
from tests.test_pixel_targets import CUBE, MONO
from tests.test_pose_pipeline import board_config, board_samples
from tests.test_sim_targets import STAND, write

ROOT = Path(__file__).resolve().parents[1]
OUTPUTS = ROOT / "fg_calib" / "docs" / "outputs.md"
RECALIBRATE = "`fgcalib recalibrate`: extra keys and check.yaml"

# key paths (``*`` any key) whose keys are names, not fixed words; the stand-in name outputs.md uses for them
NAMED = {
    ("parameters", "*"): "NAME",
    ("radii", "*"): "LABEL",
    ("intrinsics", "*"): "CAMERA",
    ("intrinsics", "*", "values", "*"): "COEFFICIENT",
    ("intrinsics", "*", "refined", "*"): "ENTRY",
    ("unobservable", "[]", "components", "*"): "AXIS",
    ("weakly_observable", "[]", "components", "*"): "AXIS",
    ("residuals", "per_camera", "*"): "NAME",
    ("residuals", "pixels", "*"): "NAME",
    ("residuals", "pose", "*"): "NAME",
    ("residuals", "targets", "*"): "NAME",
    ("noise_estimate", "per_camera", "*"): "NAME",
    ("fixed_landmarks", "*"): "NAME",
    ("data", "detections", "*"): "CAMERA",
    ("data", "dropped", "*"): "REASON",
    ("data", "joint_jitter", "*"): "JOINT",
    ("data", "joint_step", "*"): "JOINT",
}


def _named(path: tuple[str, ...]) -> str | None:
    for pattern, stand_in in NAMED.items():
        if len(pattern) == len(path) and all(p in ("*", k) for p, k in zip(pattern, path)):
            return stand_in
    return None


def key_paths(node: object, path: tuple[str, ...] = ()) -> set[tuple[str, ...]]:
    """Every key path below ``node`` (list items contribute their mappings' keys under ``[]``), names replaced
    by their stand_ins."""
    out: set[tuple[str, ...]] = set()
    if isinstance(node, dict):
        for k, v in node.items():
            p = path + (str(k),)
            stand_in = _named(p)
            if stand_in is not None:
                p = path + (stand_in,)
            out.add(p)
            out |= key_paths(v, p)
    elif isinstance(node, list):
        for v in node:
            out |= key_paths(v, path + ("[]",))
    return out


def section(markdown: str, heading: str) -> str:
    return markdown.split(f"\n## {heading}\n", 1)[1].split("\n## ", 1)[0]


def backticked_words(text: str) -> set[str]:
    return {w for span in re.findall(r"`([^`]+)`", text) for w in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", span)}


@pytest.fixture(scope="module")
def documents(tmp_path_factory) -> dict[str, dict]:
    tmp = tmp_path_factory.mktemp("outdocs")
    start = time.perf_counter()
    demo = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text(encoding="utf-8"))
    demo["robot"]["urdf"] = str((ROOT / "configs" / demo["robot"]["urdf"]).resolve())
    for bag in demo["bags"]:
        bag["path"] = str((ROOT / "configs").resolve() / bag["path"])
    demo["noise"] = {**demo["noise"], "estimate": True}
    runs = {"demo": (demo, tmp / "demo.yaml", [])}

    rig = copy.deepcopy(STAND)
    rig["markers"] = [{**rig["markers"][0], "xyz": [0.0, 0.0, 0.0], "points": CUBE}]
    rig["cameras"][0]["monocular"] = dict(MONO)
    sim = simulate(write(tmp, rig), tmp / "sim").config
    mono = yaml.safe_load(sim.read_text(encoding="utf-8"))
    mono["cameras"][0]["intrinsics"]["free"] = ["fx", "fy"]
    mono["landmarks"][0].update(free=["x", "y", "z"], prior_translation=0.01)
    mono["noise"] = {**mono.get("noise", {}), "estimate": True}
    runs["marker"] = (mono, sim.parent / "marker.yaml", [])

    (tmp / "samples.yaml").write_text(yaml.safe_dump(board_samples(25, 3, (0.002, 0.0005))), encoding="utf-8")
    board = {**board_config("samples.yaml", parameters=[{"joint": "arm_camera_joint", "offset": "origin"},
                                                         {"joint": "joint6", "offset": "angle"}]),
             "noise": {"estimate": True}}
    runs["board"] = (board, tmp / "board.yaml", ["--pose-folds", "interleaved"])

    docs = {}
    for name, (cfg, path, extra) in runs.items():
        path.write_text(yaml.safe_dump(cfg, sort_keys=False), encoding="utf-8")
        out = tmp / f"out_{name}"
        assert cli.main(["run", str(path), "--out", str(out), "--no-report", "--quiet", *extra]) == 0
        docs[name] = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    # recalibrate's hold mode on the board's data (mode, freed, held, parent; held and freed parameter entries)
    out = tmp / "out_hold"
    assert cli.main(["recalibrate", str(tmp / "board.yaml"), "--from", str(tmp / "out_board"), "--free",
                     "arm_camera_joint", "--out", str(out), "--no-report", "--quiet"]) == 0
    docs["hold"] = yaml.safe_load((out / "calibration.yaml").read_text(encoding="utf-8"))
    print(f"\n3 runs and a recalibration in {time.perf_counter() - start:.1f} s")
    return docs


def test_every_calibration_yaml_key_is_documented(documents):
    text = OUTPUTS.read_text(encoding="utf-8")
    words = backticked_words(section(text, "calibration.yaml") + section(text, RECALIBRATE))
    paths = set().union(*(key_paths(d) for d in documents.values()))
    stand_ins = set(NAMED.values()) | {"[]"}
    missing = sorted(".".join(p) for p in paths if p[-1] not in stand_ins and p[-1] not in words)
    assert not missing, f"calibration.yaml keys not in docs/outputs.md's calibration.yaml section: {missing}"
    # the top-level keys are the rows of its first table
    rows = set(re.findall(r"^\| `([a-z_0-9]+)` \|", section(text, "calibration.yaml") + section(text, RECALIBRATE),
                          re.M))
    assert {k for d in documents.values() for k in d} <= rows
    # the blocks these runs are meant to cover are there (a run that stopped making one would hide its keys)
    for key in ("self_check", "noise_estimate", "intrinsics", "fixed_landmarks", "pose_check", "held"):
        assert any(key in d for d in documents.values()), key
    assert all("targets" in documents[n]["self_check"] for n in ("marker", "board"))
    print(f"{len(paths)} key paths walked ({sum(len(key_paths(d)) for d in documents.values())} over the 4 files)")


# every kind of warning a run prints: (function, the words of its sentence the table quotes)
WARNINGS = [
    (analysis.bound_warnings, "the bound pins"),
    (analysis.fit_warnings, "(above "),
    (analysis.fit_warnings, "(below "),
    (analysis.fit_warnings, "the robust kernel down-weighted"),
    (noise_model.ray_warnings, "along the viewing ray and"),
    (analysis.Leverage.warning, "rests on one landmark"),
    (console.print_summary, "the solver stopped at solver.max_iterations"),
    (console.print_summary, "the data cannot determine these directions"),
    (console.print_summary, "the data leave these directions mostly to the prior"),
]
# the sentences each function can append (a new one must be added to WARNINGS and to the table)
APPENDS = {analysis.bound_warnings: 1, analysis.fit_warnings: 3, noise_model.ray_warnings: 3}
# the modules' own "warning: ..." literals that are not a run's (the experiment's notes, outputs.md's experiment part)
OTHER = {"the true "}


def test_every_warning_kind_is_in_the_warnings_table():
    text = OUTPUTS.read_text(encoding="utf-8")
    start = text.index("**Warnings**")
    table = text[start:text.index("\n\n", text.index("\n|", start) + 1)]
    assert table.count("\n| `") >= len(WARNINGS) - 2  # one row per kind (above/below share one); one table
    for fn, words in WARNINGS:
        assert words in inspect.getsource(fn), (fn.__qualname__, words)
        assert words in table, f"warning {words!r} ({fn.__qualname__}) is not in outputs.md's warnings table"
    for fn, n in APPENDS.items():
        assert inspect.getsource(fn).count("out.append(") == n, fn.__qualname__
    printed = set()
    for path in (ROOT / "fg_calib").rglob("*.py"):
        printed |= set(re.findall(r"f?\"warning: ([^{\"]+)", path.read_text(encoding="utf-8")))
    quoted = {w for _, w in WARNINGS}
    unknown = {p for p in printed if not any(w in p for w in quoted) and not any(p.startswith(o) for o in OTHER)}
    assert not unknown, f"warning: lines in fg_calib that outputs.md's warnings table does not list: {unknown}"


def test_every_commands_help_cites_only_docs_that_ship():
    """``fgcalib --help`` and each subcommand's: every file it names is a page of fg_calib/docs (what an installed
    fg_calib carries), never the repository's README."""
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]  # noqa: SLF001 - argparse's
    texts = {"fgcalib": parser.format_help(), **{n: p.format_help() for n, p in sub.choices.items()}}
    docs = ROOT / "fg_calib" / "docs"
    cited = 0
    for name, text in texts.items():
        flat = " ".join(text.split())
        # (experiment writes a README.md of its own into --out)
        assert not re.search(r"README(?!\.md into --out)", flat), f"fgcalib {name} --help cites the README, " \
            "which an installed fg_calib lacks"
        for path in re.findall(r"(/\S+?\.md)\b", flat):
            assert Path(path).is_file() and Path(path).resolve().parent == docs.resolve(), (name, path)
            cited += 1
    assert cited >= 8  # run (3), plan, fleet, export-bag, node (2), urdf-from-dh: the commands do cite their docs

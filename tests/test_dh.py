"""``fgcalib urdf-from-dh``: the URDF's forward kinematics equals an independent DH computation (plain
numpy products of the DH matrices written here, not fg_calib.dh's), for a standard-DH UR5e, a
modified-DH Panda and a table with a prismatic joint; bad tables and outputs give one error: line."""

from __future__ import annotations

import io
import math
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
import yourdfpy

from fg_calib import cli
from fg_calib.robot import KinematicTree

DATA = Path(__file__).resolve().parent / "data"
TABLES = ["dh_ur5e.yaml", "dh_panda.yaml", "dh_prismatic.yaml"]


def _rot_z(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rot_x(t: float) -> np.ndarray:
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = (x, y, z)
    return t


def _rpy(xyz: list[float], rpy: list[float]) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    t = _trans(*xyz)
    t[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    return t


def reference_fk(table: dict, q: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """base_T_(DH frame n) and base_T_tool straight from the DH definitions (the textbook matrices)."""
    t = np.eye(4)
    for row, qi in zip(table["joints"], q, strict=True):
        prismatic = row.get("type") == "prismatic"
        theta = row["theta"] + row.get("offset", 0.0) * (not prismatic) + (0.0 if prismatic else qi)
        d = row["d"] + (row.get("offset", 0.0) + qi if prismatic else 0.0)
        if table["convention"] == "standard":
            # T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)
            t = t @ _rot_z(theta) @ _trans(0, 0, d) @ _trans(row["a"], 0, 0) @ _rot_x(row["alpha"])
        else:
            # Craig: T_i = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)
            t = t @ _rot_x(row["alpha"]) @ _trans(row["a"], 0, 0) @ _rot_z(theta) @ _trans(0, 0, d)
    tool = table.get("tool")
    return t, (t @ _rpy(tool["xyz"], tool["rpy"]) if tool else t)


def _write(tmp_path: Path, name: str) -> tuple[dict, Path]:
    out = tmp_path / name.replace(".yaml", ".urdf")
    assert cli.main(["urdf-from-dh", str(DATA / name), "--out", str(out), "--quiet"]) == 0
    return yaml.safe_load((DATA / name).read_text()), out


def _random_q(table: dict, rng: np.random.Generator) -> list[float]:
    return [float(rng.uniform(*(row.get("limits") or [-math.pi, math.pi]))) for row in table["joints"]]


@pytest.mark.parametrize("name", TABLES)
def test_fk_of_the_urdf_is_the_dh_fk(tmp_path, name):
    table, out = _write(tmp_path, name)
    robot = table["robot"]
    base = table.get("base_frame", "base_link")
    flange = f"{robot}_flange"
    tool = (table.get("tool") or {}).get("name") or f"{robot}_tool"
    tree = KinematicTree.load(out, base)
    urdf = yourdfpy.URDF.load(str(out), load_meshes=False, build_collision_scene_graph=False)
    rng = np.random.default_rng(10)
    worst = 0.0
    for _ in range(12):
        q = _random_q(table, rng)
        names = [row["name"] for row in table["joints"]]
        want_flange, want_tool = reference_fk(table, q)
        ours = tree.fk(flange, dict(zip(names, q, strict=True)))
        urdf.update_cfg(dict(zip(names, q, strict=True)))
        theirs = urdf.get_transform(flange, base)
        worst = max(worst, float(np.abs(ours - want_flange).max()), float(np.abs(theirs - want_flange).max()))
        if "tool" in table:
            worst = max(worst, float(np.abs(tree.fk(tool, dict(zip(names, q, strict=True))) - want_tool).max()))
    assert worst < 1e-12, worst
    print(f"{name}: max |FK(URDF) - FK(DH)| = {worst:.3g}")


@pytest.mark.skipif(shutil.which("check_urdf") is None, reason="check_urdf (liburdfdom-tools) is not installed")
@pytest.mark.parametrize("name", TABLES)
def test_check_urdf_accepts_the_output(tmp_path, name):
    _, out = _write(tmp_path, name)
    done = subprocess.run(["check_urdf", str(out)], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "Successfully Parsed XML" in done.stdout


def test_the_urdf_names_its_table_and_writes_full_precision(tmp_path):
    table, out = _write(tmp_path, "dh_ur5e.yaml")
    text = out.read_text()
    assert "dh_ur5e.yaml (standard DH)" in text
    assert 'xyz="-0.3922 0 0.1333"' in text  # row 3's a with row 4's d: one joint origin
    assert "1.5707963267948966" in text
    yourdfpy.URDF.load(io.StringIO(text), load_meshes=False)
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed into place


def test_the_output_replaces_atomically_and_never_the_table(tmp_path, capsys):
    table = tmp_path / "t.yaml"
    shutil.copy(DATA / "dh_panda.yaml", table)
    before = table.read_bytes()
    assert cli.main(["urdf-from-dh", str(table), "--out", str(table)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "overwrite" in err[0], err
    assert table.read_bytes() == before
    out = tmp_path / "robot.urdf"
    out.write_text("old")
    assert cli.main(["urdf-from-dh", str(table), "--out", str(out), "--quiet"]) == 0
    assert out.read_text().startswith("<?xml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.urdf", "t.yaml"]
    assert cli.main(["urdf-from-dh", str(table), "--out", str(tmp_path / "no" / "r.urdf")]) == 2


@pytest.mark.parametrize(("edit", "key", "words"), [
    (lambda t: t["joints"][1].update(lenght=0.1), "joints[1].lenght", "unknown key"),
    (lambda t: t["joints"][2].pop("a"), "joints[2].a", "required key is missing"),
    (lambda t: t["joints"][0].update(type="spherical"), "joints[0].type", "'spherical' is not one of"),
    (lambda t: t["joints"][3].update(d=float("nan")), "joints[3].d", "finite"),
    (lambda t: t.update(convention="craig"), "convention", "not one of"),
    (lambda t: t["joints"][0].update(limits=[1.0, -1.0]), "joints[0].limits", "lower <= upper"),
    (lambda t: t["joints"][0].update(type="prismatic", limits=None), "joints[0].limits", "needs limits"),
    (lambda t: t["joints"][1].update(name=t["joints"][0]["name"]), "joints", "used twice"),
    (lambda t: t.update(tool={"xyz": [0, 0]}), "tool.xyz", "3 numbers"),
])
def test_a_bad_table_is_one_error_line_naming_the_key(tmp_path, capsys, edit, key, words):
    table = yaml.safe_load((DATA / "dh_ur5e.yaml").read_text())
    edit(table)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(table))
    assert cli.main(["urdf-from-dh", str(path), "--out", str(tmp_path / "r.urdf")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: {key}: ") and words in err[0], err
    assert not (tmp_path / "r.urdf").exists()


def test_a_missing_or_invalid_table_file(tmp_path, capsys):
    assert cli.main(["urdf-from-dh", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "r.urdf")]) == 2
    (tmp_path / "bad.yaml").write_text("robot: [")
    assert cli.main(["urdf-from-dh", str(tmp_path / "bad.yaml"), "--out", str(tmp_path / "r.urdf")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("error:") for line in lines)
    assert "does not exist" in lines[0] and "not valid YAML" in lines[1]


# -- a calibration on the generated URDF ----------------------------------------------------------

def test_simulate_and_run_calibrate_the_dh_panda(tmp_path, capsys):
    """Smoke test: the Panda's modified-DH URDF, with a stand and a wrist camera added by ``mount:``,
    is simulated and calibrated: the run converges and every observable axis is within 3 sigma of the truth."""
    from tests.helpers import observable_vs_truth
    from tests.test_sim import panda_scenario

    _, urdf = _write(tmp_path, "dh_panda.yaml")
    path = panda_scenario(tmp_path, urdf, base_frame="base_link", flange="panda_flange_d107")
    out, res = tmp_path / "sim", tmp_path / "res"
    assert cli.main(["simulate", str(path), "--out", str(out), "--quiet"]) == 0
    assert cli.main(["run", str(out / "config.yaml"), "--out", str(res), "--quiet", "--no-check", "--no-report"]) == 0
    capsys.readouterr()
    doc = yaml.safe_load((res / "calibration.yaml").read_text())
    assert doc["solver"]["status"] == "converged", doc["solver"]
    checked = observable_vs_truth(doc, yaml.safe_load((out / "truth.yaml").read_text())["parameters"])
    assert len(checked) >= 10
    print(f"DH Panda: {doc['solver']['status']}, {len(checked)} observable axes, worst |est - truth| / sigma = "
          f"{max(abs(e - t) / s for _, e, t, s in checked):.2f}")
    for name, est, tru, sig in checked:
        assert abs(est - tru) < 3 * sig, f"{name}: {est:.5f} vs truth {tru:.5f} (sigma {sig:.5f})"

"""Robots given as Denavit–Hartenberg tables: the table's schema and the URDF that carries its frames
(``fgcalib urdf-from-dh``; docs/config.md, "DH tables").

A URDF joint moves *after* its ``<origin>`` (about or along its axis in the joint frame), whereas a
standard-DH row moves at its start: T_i = Rz(θ_i + q_i) Tz(d_i) Tx(a_i) Rx(α_i). Since Rz(q) commutes
with Tz(d), the product T_1 ... T_n regroups as

    [Rz(θ_1) Tz(d_1)] Rz(q_1) [Tx(a_1) Rx(α_1) Rz(θ_2) Tz(d_2)] Rz(q_2) ... Rz(q_n) [Tx(a_n) Rx(α_n)]

so URDF joint i has the constant origin Tx(a_{i-1}) Rx(α_{i-1}) Rz(θ_i) Tz(d_i) (the previous row's
tail and this row's head; nothing for i = 1) and axis z, and the trailing Tx(a_n) Rx(α_n) is a fixed
joint to the flange link (DH frame n). Modified (Craig) DH, T_i = Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i + q_i)
Tz(d_i), already has that form: origin Rx(α_{i-1}) Tx(a_{i-1}) Rz(θ_i) Tz(d_i), axis z, and the flange
is DH frame n itself (an identity fixed joint, so both conventions name it the same way). A prismatic
row reads the same with Tz(d_i + q_i) in place of Rz(θ_i + q_i). Either way, a calibration's origin
offsets on these joints are corrections of the DH parameters the origin holds.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal
from xml.sax.saxutils import quoteattr

import numpy as np

from fg_calib import se3
from fg_calib.config import read_yaml
from fg_calib.errors import OutputError, RobotError, SchemaError
from fg_calib.schema import build, check

Convention = Literal["standard", "modified"]


@dataclass(frozen=True)
class DHJoint:
    """One row: for a revolute joint θ is added to the joint variable, for a prismatic one d is
    (``offset`` is added to the joint variable on top, for tables written that way)."""

    name: str
    a: float
    alpha: float
    d: float
    theta: float
    type: Literal["revolute", "prismatic"] = "revolute"
    limits: tuple[float, ...] | None = field(
        default=None, metadata=check("non-empty", message="expected [lower, upper], got {value}"))
    offset: float = 0.0
    link: str | None = None  # the child link's name (default ROBOT_link<i>)


@dataclass(frozen=True)
class Tool:
    """A fixed frame on the flange (a tool centre point): xyz in m, rpy in rad (URDF order)."""

    xyz: tuple[float, ...] = (0.0, 0.0, 0.0)
    rpy: tuple[float, ...] = (0.0, 0.0, 0.0)
    name: str | None = None  # default ROBOT_tool


@dataclass(frozen=True)
class DHTable:
    robot: str
    convention: Convention
    joints: tuple[DHJoint, ...] = field(metadata=check("non-empty", message="the list is empty: give one row a joint"))
    base_frame: str = "base_link"
    flange: str | None = None  # default ROBOT_flange
    tool: Tool | None = None

    def link_names(self) -> list[str]:
        return [j.link or f"{self.robot}_link{i}" for i, j in enumerate(self.joints, start=1)]

    @property
    def flange_name(self) -> str:
        return self.flange or f"{self.robot}_flange"

    @property
    def tool_name(self) -> str:
        return (self.tool.name if self.tool else None) or f"{self.robot}_tool"


def _validate(table: DHTable) -> None:
    """The checks across fields: limit pairs, vector lengths, unique names."""
    for i, j in enumerate(table.joints):
        if j.limits is not None and (len(j.limits) != 2 or j.limits[0] > j.limits[1]):
            raise SchemaError(f"joints[{i}].limits",
                              f"expected [lower, upper] with lower <= upper, got {list(j.limits)}")
        if j.type == "prismatic" and j.limits is None:
            raise SchemaError(f"joints[{i}].limits", "a prismatic joint needs limits: [lower, upper] in m "
                                                     "(a URDF prismatic joint must have them)")
    if table.tool is not None:
        for key in ("xyz", "rpy"):
            if len(getattr(table.tool, key)) != 3:
                raise SchemaError(f"tool.{key}", f"expected 3 numbers, got {list(getattr(table.tool, key))}")
    names = [j.name for j in table.joints] + ["flange"] + (["tool"] if table.tool else [])
    links = [table.base_frame, *table.link_names(), table.flange_name] + ([table.tool_name] if table.tool else [])
    for kind, seen in (("joint", names), ("link", links)):
        dup = sorted({n for n in seen if seen.count(n) > 1})
        if dup:
            raise SchemaError("joints", f"{kind} name {dup[0]!r} is used twice: give each {kind} its own name")


def parse(doc: Any, path: Path) -> DHTable:
    """A parsed DH table file; RobotError ``PATH: KEY: REASON`` if it does not fit the schema."""
    try:
        table: DHTable = build(doc, DHTable, "")
        _validate(table)
    except SchemaError as err:
        raise RobotError.in_file(path, err) from None
    return table


def load(path: Path) -> DHTable:
    return parse(read_yaml(Path(path), RobotError, "DH table"), Path(path))


# -- the DH frames ---------------------------------------------------------------------------------

def _rz(t: float) -> np.ndarray:
    return se3.transform(se3.rot_axis(np.array([0.0, 0.0, 1.0]), t))


def _rx(t: float) -> np.ndarray:
    return se3.transform(se3.rot_axis(np.array([1.0, 0.0, 0.0]), t))


def _tz(d: float) -> np.ndarray:
    return se3.transform(translation=np.array([0.0, 0.0, d]))


def _tx(a: float) -> np.ndarray:
    return se3.transform(translation=np.array([a, 0.0, 0.0]))


def _head(j: DHJoint) -> np.ndarray:
    """Rz(θ) Tz(d) of a row, with the joint offset folded into θ (revolute) or d (prismatic)."""
    revolute = j.type == "revolute"
    return _rz(j.theta + (j.offset if revolute else 0.0)) @ _tz(j.d + (0.0 if revolute else j.offset))


def origins(table: DHTable) -> tuple[list[np.ndarray], np.ndarray]:
    """The URDF origin of each DH joint, and the flange joint's (see the module doc)."""
    out = []
    tail = np.eye(4)  # standard DH: the previous row's Tx(a) Rx(α)
    for j in table.joints:
        if table.convention == "standard":
            out.append(tail @ _head(j))
            tail = _tx(j.a) @ _rx(j.alpha)
        else:
            out.append(_rx(j.alpha) @ _tx(j.a) @ _head(j))
    return out, (tail if table.convention == "standard" else np.eye(4))


# -- the URDF --------------------------------------------------------------------------------------

ROUNDING = 1e-15  # m or rad: what cos(pi/2) leaves in a product of DH matrices, written as 0


def _num(v: float) -> str:
    """Full precision (repr round-trips the double); -0.0 and rounding residue (|v| < ROUNDING) as 0."""
    v = float(v)
    return "0" if abs(v) < ROUNDING else repr(v)


def _origin(t: np.ndarray) -> str:
    xyz, rpy = se3.matrix_to_xyz_rpy(t)
    return (f'<origin xyz="{" ".join(_num(x) for x in xyz)}" rpy="{" ".join(_num(x) for x in rpy)}"/>')


def _comment(text: str) -> str:
    return f"<!-- {text.replace('--', '- -')} -->"  # "--" may not appear inside an XML comment


def urdf(table: DHTable, source: Path | str) -> str:
    """The URDF text of ``table``; ``source`` (the table file) is named in its comment."""
    joint_origins, flange = origins(table)
    links = table.link_names()
    lines = ['<?xml version="1.0"?>',
             _comment(f"written by fgcalib urdf-from-dh from {source} ({table.convention} DH): each DH row "
                      "is a joint with axis z whose origin holds the row's constant transform (docs/config.md, "
                      "\"DH tables\")"),
             f"<robot name={quoteattr(table.robot)}>",
             f"  <link name={quoteattr(table.base_frame)}/>"]
    parent = table.base_frame
    for j, link, origin in zip(table.joints, links, joint_origins, strict=True):
        kind = j.type if j.type == "prismatic" or j.limits is not None else "continuous"
        lines += [f"  <link name={quoteattr(link)}/>",
                  f"  <joint name={quoteattr(j.name)} type=\"{kind}\">",
                  f"    <parent link={quoteattr(parent)}/>",
                  f"    <child link={quoteattr(link)}/>",
                  f"    {_origin(origin)}",
                  '    <axis xyz="0 0 1"/>']
        if j.limits is not None:
            lo, hi = (_num(v) for v in j.limits)
            lines.append(f'    <limit lower="{lo}" upper="{hi}" effort="0" velocity="0"/>')
        lines.append("  </joint>")
        parent = link
    fixed = [("flange", table.flange_name, flange)]
    if table.tool is not None:
        tool = se3.xyz_rpy_to_matrix(np.array(table.tool.xyz), np.array(table.tool.rpy))
        fixed.append(("tool", table.tool_name, tool))
    for name, link, origin in fixed:
        lines += [f"  <link name={quoteattr(link)}/>",
                  f"  <joint name={quoteattr(name)} type=\"fixed\">",
                  f"    <parent link={quoteattr(parent)}/>",
                  f"    <child link={quoteattr(link)}/>",
                  f"    {_origin(origin)}",
                  "  </joint>"]
        parent = link
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def write_urdf(table_path: Path, out: Path) -> DHTable:
    """Write the URDF of the table at ``table_path`` to ``out`` atomically (a temporary file beside it,
    renamed into place); the table itself is never overwritten."""
    table_path, out = Path(table_path), Path(out)
    if out.exists() and os.path.realpath(out) == os.path.realpath(table_path):
        raise OutputError(f"--out {out} is the DH table itself: writing the URDF there would overwrite it; "
                          "choose another file", file=out)
    if out.is_dir():
        raise OutputError(f"--out {out} is a folder: give the URDF file to write", file=out)
    table = load(table_path)
    text = urdf(table, table_path)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"the folder of --out {out} does not exist: create it first", file=out)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=folder)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(text)
            os.replace(tmp, out)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as err:
        raise OutputError(f"--out {out} cannot be written ({err.strerror})", file=out) from err
    return table


def joint_count_text(table: DHTable) -> str:
    """``6 revolute``, ``2 revolute + 1 prismatic``: for the command's summary line."""
    counts = {k: sum(j.type == k for j in table.joints) for k in ("revolute", "prismatic")}
    return " + ".join(f"{n} {k}" for k, n in counts.items() if n)


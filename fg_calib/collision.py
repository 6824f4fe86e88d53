"""Self-collision of a URDF's ``<collision>`` geometry, tested conservatively (``fgcalib plan``;
docs/outputs.md, "Self-collision").

python-fcl is not a dependency, so each shape is replaced by a simple volume that *contains* it, and
two links count as colliding when their volumes come closer than ``padding``. A colliding pose is never
missed; a pose whose links pass within the volumes' slack of each other may be refused as well.

* ``<sphere>``: the sphere (exact).
* ``<cylinder>``: the capsule around its axis with the cylinder's radius and length (the end caps add
  up to one radius at each end).
* ``<box>``: the box (exact, an oriented box).
* ``<mesh>``: the oriented bounding box of its vertices (trimesh, the mesh's ``scale`` applied), when
  the file can be read (a path relative to the URDF, ``file://``, or ``package://NAME/...`` looked up
  beside the URDF and its parents); a mesh that cannot be read is listed as not checked.

Pair tests: sphere–sphere, sphere–capsule and capsule–capsule by the exact distance of their centres /
axis segments; sphere–box by the exact closest point of the box; box–box by the separating-axis test
(exact); capsule–box with the capsule replaced by its enclosing box (conservative).

Pairs never tested, as MoveIt's setup assistant disables them by default: a link and its parent link
(the nearest ancestor that has geometry, so links without geometry in between are bridged), plus the
pairs the user allows (``--allow-collision A,B``, an SRDF's ``<disable_collisions>``). Lengths m.
"""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fg_calib import se3
from fg_calib.errors import RobotError

Kind = Literal["sphere", "capsule", "box"]
EPS = 1e-12


@dataclass(frozen=True)
class Shape:
    """One bounding volume in its link's frame: ``origin`` = link_T_shape (a capsule's axis is its z)."""

    link: str
    kind: Kind
    origin: np.ndarray  # (4, 4)
    size: np.ndarray  # sphere: [r]; capsule: [r, half length of the axis segment]; box: half extents (3,)
    source: str  # what it bounds, for messages: "box", "cylinder", "sphere", "mesh FILE"


@dataclass(frozen=True)
class Checker:
    """The URDF's bounding volumes and the link pairs to test."""

    shapes: dict[str, list[Shape]]  # per link
    pairs: list[tuple[str, str]]
    excluded: int  # adjacent pairs skipped
    allowed: int  # user-allowed pairs skipped
    unreadable: list[str]  # meshes that could not be read (their links unchecked for them)
    padding: float = 0.0

    def collision(self, poses: Mapping[str, np.ndarray]) -> tuple[str, str] | None:
        """The first colliding link pair at these base_T_link poses (None: no collision)."""
        world = {link: [(s, poses[link] @ s.origin) for s in shapes] for link, shapes in self.shapes.items()
                 if link in poses}
        for a, b in self.pairs:
            for (sa, ta), (sb, tb) in itertools.product(world.get(a, []), world.get(b, [])):
                if overlap(sa, ta, sb, tb, self.padding):
                    return a, b
        return None

    def note(self) -> str:
        """How (whether) self-collision is checked, one line for plan.yaml and the terminal."""
        if not self.shapes:
            return "self-collision not checked (no collision geometry in the URDF)"
        kinds = sorted({s.source.split(" ")[0] for shapes in self.shapes.values() for s in shapes})
        text = (f"self-collision checked conservatively ({len(self.shapes)} links with collision geometry: "
                f"{', '.join(kinds)}; bounding spheres, capsules and boxes, see docs; {len(self.pairs)} link pairs "
                f"tested, {self.excluded} adjacent and {self.allowed} allowed pairs skipped"
                + (f", padding {self.padding:g} m" if self.padding else "") + ")")
        if self.unreadable:
            text += (f"; NOT checked for the meshes that cannot be read: {', '.join(self.unreadable[:3])}"
                     + (f" and {len(self.unreadable) - 3} more" if len(self.unreadable) > 3 else ""))
        return text


def _floats(text: str | None, n: int, default: float, where: str, path: Path) -> np.ndarray:
    if text is None:
        return np.full(n, default)
    try:
        v = np.array([float(x) for x in text.split()])
    except ValueError:
        v = np.array([])
    if v.shape != (n,) or not np.isfinite(v).all():
        raise RobotError(f"URDF {path}: {where}: expected {n} numbers, got {text!r}", file=path)
    return v


def _number(el: ET.Element, key: str, where: str, path: Path) -> float:
    v = float(_floats(el.get(key), 1, math.nan, f"{where} {key}", path)[0])
    if not v >= 0.0:
        raise RobotError(f"URDF {path}: {where}: '{key}' must be a length >= 0, got {el.get(key)!r}", file=path)
    return v


def resolve_mesh(filename: str, urdf: Path) -> Path | None:
    """A mesh file named in the URDF, or None if it is not found."""
    base = urdf.resolve().parent
    if filename.startswith("file://"):
        p = Path(filename[len("file://"):])
        return p if p.is_file() else None
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg, _, rel = rest.partition("/")
        for folder in (base, *base.parents):
            for cand in (folder / pkg / rel, folder / rel):
                if cand.is_file():
                    return cand
        return None
    p = Path(filename)
    p = p if p.is_absolute() else base / p
    return p if p.is_file() else None


def mesh_box(path: Path, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """mesh_T_box and the half extents of the oriented bounding box of a mesh's scaled vertices."""
    try:
        import trimesh  # comes with yourdfpy; only needed for meshes

        mesh: Any = trimesh.load(str(path), force="mesh")
        vertices = np.array(mesh.vertices, dtype=np.float64) * scale
    except Exception:  # trimesh raises many types for unreadable files
        return None
    if vertices.ndim != 2 or len(vertices) == 0 or not np.isfinite(vertices).all():
        return None
    to_origin, extents = trimesh.bounds.oriented_bounds(vertices)
    return se3.inverse(np.asarray(to_origin, dtype=float)), np.asarray(extents, dtype=float) / 2.0


def shapes_of(urdf: Path) -> tuple[dict[str, list[Shape]], list[str]]:
    """Every link's bounding volumes (link frame) and the mesh files that could not be read."""
    path = Path(urdf)
    root = ET.parse(path).getroot()
    out: dict[str, list[Shape]] = {}
    unreadable: list[str] = []
    for link in root.iter("link"):
        name = link.get("name", "")
        for k, col in enumerate(link.findall("collision")):
            where = f"link {name!r} <collision> {k}"
            o = col.find("origin")
            xyz, rpy = (o.get("xyz"), o.get("rpy")) if o is not None else (None, None)
            origin = se3.xyz_rpy_to_matrix(_floats(xyz, 3, 0.0, f"{where} xyz", path),
                                           _floats(rpy, 3, 0.0, f"{where} rpy", path))
            geo = col.find("geometry")
            shape = next(iter(geo), None) if geo is not None else None
            if shape is None:
                raise RobotError(f"URDF {path}: {where} has no <geometry> shape: give it a box, cylinder, "
                                 "sphere or mesh, or remove the <collision>", file=path)
            if shape.tag == "sphere":
                s = Shape(name, "sphere", origin, np.array([_number(shape, "radius", where, path)]), "sphere")
            elif shape.tag == "cylinder":
                r, length = _number(shape, "radius", where, path), _number(shape, "length", where, path)
                s = Shape(name, "capsule", origin, np.array([r, length / 2.0]), "cylinder")
            elif shape.tag == "box":
                size = _floats(shape.get("size"), 3, math.nan, f"{where} box size", path)
                if (size < 0).any():
                    raise RobotError(f"URDF {path}: {where}: box size must be >= 0, got {shape.get('size')!r}",
                                     file=path)
                s = Shape(name, "box", origin, size / 2.0, "box")
            elif shape.tag == "mesh":
                filename = shape.get("filename", "")
                scale = _floats(shape.get("scale"), 3, 1.0, f"{where} mesh scale", path)
                file = resolve_mesh(filename, path)
                box = mesh_box(file, scale) if file is not None else None
                if box is None:
                    unreadable.append(f"{filename} ({name})")
                    continue
                s = Shape(name, "box", origin @ box[0], box[1], f"mesh {filename}")
            else:
                raise RobotError(f"URDF {path}: {where}: unknown geometry <{shape.tag}> (expected box, cylinder, "
                                 "sphere or mesh)", file=path)
            out.setdefault(name, []).append(s)
    return out, unreadable


def srdf_pairs(path: Path) -> list[tuple[str, str]]:
    """The ``<disable_collisions link1= link2=>`` pairs of a MoveIt SRDF."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise RobotError(f"--srdf {path}: cannot be read as XML ({err}): give a MoveIt .srdf file", file=path) from None
    return [(str(d.get("link1")), str(d.get("link2"))) for d in root.iter("disable_collisions")]


def adjacent_pairs(parent_of: Mapping[str, str], with_geometry: Iterable[str]) -> set[frozenset[str]]:
    """Each link with geometry and its nearest ancestor with geometry (links without it are bridged)."""
    geo = set(with_geometry)
    out = set()
    for link in geo:
        up = parent_of.get(link)
        while up is not None and up not in geo:
            up = parent_of.get(up)
        if up is not None:
            out.add(frozenset((link, up)))
    return out


def checker(urdf: Path, parent_of: Mapping[str, str], allowed: Sequence[tuple[str, str]] = (),
            padding: float = 0.0) -> Checker:
    """The self-collision test of a URDF; ``parent_of`` maps each link to its parent link (the tree's
    joints); ``allowed`` pairs are never tested (each link must be a link of the URDF)."""
    shapes, unreadable = shapes_of(urdf)
    links = set(parent_of) | set(parent_of.values())
    for a, b in allowed:
        for n in (a, b):
            if n not in links:
                raise RobotError(f"allowed collision pair ({a}, {b}): {n!r} is not a link of the URDF {urdf}",
                                 file=Path(urdf))
    adjacent = adjacent_pairs(parent_of, shapes)
    allow = {frozenset(p) for p in allowed}
    pairs, excluded, skipped = [], 0, 0
    for a, b in itertools.combinations(sorted(shapes), 2):
        key = frozenset((a, b))
        if key in adjacent:
            excluded += 1
        elif key in allow:
            skipped += 1
        else:
            pairs.append((a, b))
    return Checker(shapes, pairs, excluded, skipped, unreadable, padding)


# -- pair tests (world frame) ----------------------------------------------------------------------

def _segment(kind: Kind, t: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A sphere or capsule as (segment start, end, radius)."""
    c = t[:3, 3]
    if kind == "sphere":
        return c, c, float(size[0])
    half = float(size[1]) * t[:3, 2]
    return c - half, c + half, float(size[0])


def segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Shortest distance between segments p1q1 and p2q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    if a <= EPS and e <= EPS:
        return float(np.linalg.norm(r))
    if a <= EPS:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = float(d1 @ r)
        if e <= EPS:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = float(d1 @ d2)
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > EPS else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = min(max(-c / a, 0.0), 1.0), 0.0
            elif t > 1.0:
                s, t = min(max((b - c) / a, 0.0), 1.0), 1.0
    return float(np.linalg.norm((p1 + d1 * s) - (p2 + d2 * t)))


def box_of(kind: Kind, size: np.ndarray) -> np.ndarray:
    """Half extents of the box (the shape's own axes) that contains the shape."""
    if kind == "box":
        return size
    r = float(size[0])
    return np.array([r, r, r + (float(size[1]) if kind == "capsule" else 0.0)])


def boxes_overlap(ta: np.ndarray, ha: np.ndarray, tb: np.ndarray, hb: np.ndarray, padding: float) -> bool:
    """Separating-axis test of two oriented boxes (centres and axes from ``t``, half extents ``h``), each
    grown by ``padding``/2 (so that boxes closer than ``padding`` overlap along every axis tested)."""
    ra, rb = ta[:3, :3], tb[:3, :3]
    ha, hb = ha + padding / 2.0, hb + padding / 2.0
    d = tb[:3, 3] - ta[:3, 3]
    axes = [ra[:, i] for i in range(3)] + [rb[:, i] for i in range(3)]
    for i in range(3):
        for j in range(3):
            c = np.cross(ra[:, i], rb[:, j])
            n = float(np.linalg.norm(c))
            if n > 1e-9:  # parallel edges: the face axes already separate
                axes.append(c / n)
    for ax in axes:
        pa = float(np.abs(ra.T @ ax) @ ha)
        pb = float(np.abs(rb.T @ ax) @ hb)
        if abs(float(d @ ax)) > pa + pb:
            return False
    return True


def overlap(sa: Shape, ta: np.ndarray, sb: Shape, tb: np.ndarray, padding: float = 0.0) -> bool:
    """Do two bounding volumes at world poses ``ta``, ``tb`` come closer than ``padding`` (m)?"""
    if sa.kind != "box" and sb.kind != "box":
        p1, q1, r1 = _segment(sa.kind, ta, sa.size)
        p2, q2, r2 = _segment(sb.kind, tb, sb.size)
        return segment_distance(p1, q1, p2, q2) <= r1 + r2 + padding
    if sa.kind == "sphere" or sb.kind == "sphere":
        # one is a box (the first branch took the rest): the exact distance to its closest point
        (box, tbox), (sph, tsph) = ((sa, ta), (sb, tb)) if sa.kind == "box" else ((sb, tb), (sa, ta))
        local = tbox[:3, :3].T @ (tsph[:3, 3] - tbox[:3, 3])
        closest = np.clip(local, -box.size, box.size)
        return float(np.linalg.norm(local - closest)) <= float(sph.size[0]) + padding
    return boxes_overlap(ta, box_of(sa.kind, sa.size), tb, box_of(sb.kind, sb.size), padding)

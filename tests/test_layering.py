"""Data flows one way, and modules talk through public names (README, 'Layout'), checked on the syntax
tree of every module (``ast``: imports inside functions and under TYPE_CHECKING count too).

* A stage imports only from the stages before it (ORDER), and inside a package a module imports only
  from the modules before it (PACKAGE_ORDER; the package's ``__init__`` comes last: it re-exports).
* No private name (leading underscore) is used across modules, by the package or by the tests:
  ``from m import _x`` and ``m._x`` on an imported fg_calib module.
* gtsam only where the graph is built, solved or analysed; rosbags only in bags/; yourdfpy only in robot.py;
  dask (dask.distributed) only in sweep.py.

The checkers take ``{module name: source}`` so that the tests at the end can plant a violation.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "fg_calib"

# each entry a stage; alternatives name the same stage;
# errors.py (the one error hierarchy, every layer's base) comes first
ORDER: list[tuple[str, ...]] = [
    ("errors",), ("interrupts",), ("se3",), ("camera_model",), ("schema",), ("config",), ("urdf_text",), ("robot",),
    ("dh",), ("bags",), ("intrinsics",), ("collision",),
    ("stillness",), ("observations",), ("rays",), ("association",), ("graph",), ("solve",), ("analysis",),
    ("noise_model",), ("results",),
    ("reassociate",), ("manifest",), ("export",), ("verdict",), ("calibration_file",), ("svgplot",), ("pngplot",),
    ("report",), ("report_png",), ("ros_outputs",), ("result_folder",),
    ("pipeline",), ("heldout",), ("selfcheck",), ("pose_check",), ("inspect",), ("recalibrate",), ("incremental",),
    ("node",),
    ("baseline",), ("sim",),
    ("sweep",), ("experiment",), ("fleet",), ("plan",), ("placements",), ("plancheck",), ("console",), ("cli",),
]
PACKAGE_ORDER: dict[str, list[str]] = {
    "bags": ["records", "plainfile", "ros1defs", "msgtypes", "decoder", "reader", "writer", "merge"],
    "graph": ["keys", "marginals", "params", "priors", "factors", "segment", "batch", "targets", "poses", "pixels",
              "build"],
    "recalibrate": ["session", "held", "keep_covariance", "detector", "output"],
    "sim": ["scenario", "model", "plan", "render", "outputs"],
    "experiment": ["common", "output", "groups", "solvers", "spread", "perturbation", "driver"],
}
# where the factor graph is built, solved or analysed
GTSAM_STAGES = {"graph", "solve", "analysis", "incremental"}
ONLY_IN = {"rosbags": {"bags"}, "yourdfpy": {"robot"}, "dask": {"sweep"}, "distributed": {"sweep"}}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def sources(*folders: Path) -> dict[str, str]:
    """{dotted module name: source} of every .py file under ``folders``."""
    return {_module_name(p): p.read_text(encoding="utf-8") for f in folders for p in sorted(f.rglob("*.py"))}


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


@dataclass(frozen=True)
class Import:
    line: int
    module: str  # the imported module (a submodule when ``from package import submodule``)
    name: str | None  # the imported name, for ``from module import name`` (None when it is a module)


def imports(module: str, source: str, known: Mapping[str, str]) -> Iterator[Import]:
    """Every import in ``source``; ``known`` tells a submodule from a name."""
    is_package = any(k.startswith(module + ".") for k in known)
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield Import(node.lineno, a.name, None)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                anchor = module.split(".")[: len(module.split(".")) - node.level + (1 if is_package else 0)]
                base = ".".join(anchor + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                yield Import(node.lineno, sub, None) if sub in known else Import(node.lineno, base, a.name)


def _rank(module: str) -> tuple[int, int] | None:
    """(stage, position inside its package) of an fg_calib module; None if the order does not name it."""
    parts = module.split(".")
    if parts[0] != "fg_calib":
        return None
    if len(parts) == 1:
        return (-1, 0)  # the root package holds only __version__
    stage = next((i for i, names in enumerate(ORDER) if parts[1] in names), None)
    if stage is None:
        return None
    inner = PACKAGE_ORDER.get(parts[1], [])
    if len(parts) == 2:
        return (stage, len(inner))  # a package's __init__ comes after its modules (it re-exports them)
    return (stage, inner.index(parts[2])) if parts[2] in inner else None


def unordered(code: Mapping[str, str]) -> list[str]:
    return sorted(m for m in code if m.startswith("fg_calib") and _rank(m) is None)


def back_imports(code: Mapping[str, str]) -> list[str]:
    """Imports of a later stage, or of a later module of the same package."""
    out = []
    for module, source in code.items():
        here = _rank(module)
        if here is None:
            continue
        for imp in imports(module, source, code):
            there = _rank(imp.module)
            if there is None or imp.module == module:
                continue
            same_stage = there[0] == here[0]
            if there > here:
                out.append(f"{module} (line {imp.line}) imports {imp.module}, a later "
                           f"{'module of its package' if same_stage else 'stage'}")
    return out


def _dotted(node: ast.expr) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return None if base is None else f"{base}.{node.attr}"
    return None


def private_uses(code: Mapping[str, str], known: Mapping[str, str] | None = None) -> list[str]:
    """Private names of fg_calib modules used in another module: imported, or read off an imported module."""
    known = code if known is None else known
    out = []
    for module, source in code.items():
        bound: dict[str, str] = {}  # local name -> the fg_calib module it is bound to
        for imp in imports(module, source, known):
            if not imp.module.startswith("fg_calib"):
                continue
            if imp.name is not None and _private(imp.name):
                out.append(f"{module} (line {imp.line}) imports {imp.module}.{imp.name}")
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Import):
                for a in node.names:
                    bound[a.asname or a.name.split(".")[0]] = a.name if a.asname else a.name.split(".")[0]
            elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fg_calib"):
                for a in node.names:
                    if f"{node.module}.{a.name}" in known:
                        bound[a.asname or a.name] = f"{node.module}.{a.name}"
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.Attribute) and _private(node.attr):
                base = _dotted(node.value)
                head, _, rest = (base or "").partition(".")
                target = bound.get(head)
                target = f"{target}.{rest}" if target and rest else target
                if target in known and target != module:
                    out.append(f"{module} (line {node.lineno}) uses {target}.{node.attr}")
    return out


def foreign_imports(code: Mapping[str, str]) -> list[str]:
    """gtsam outside GTSAM_STAGES, rosbags / yourdfpy outside their one stage."""
    allowed = {"gtsam": GTSAM_STAGES, **ONLY_IN}
    out = []
    for module, source in code.items():
        parts = module.split(".")
        if parts[0] != "fg_calib" or len(parts) == 1:
            continue
        stage = next((names[0] for names in ORDER if parts[1] in names), parts[1])
        for imp in imports(module, source, code):
            lib = imp.module.split(".")[0]
            if lib in allowed and stage not in allowed[lib]:
                out.append(f"{module} (line {imp.line}) imports {lib} (allowed in: {', '.join(sorted(allowed[lib]))})")
    return out


# -- the rules on the real code -------------------------------------------------------------------

def test_every_module_is_in_the_stage_order():
    missing = unordered(sources(PACKAGE))
    assert not missing, f"add these to ORDER / PACKAGE_ORDER: {missing}"


def test_no_module_imports_a_later_one():
    found = back_imports(sources(PACKAGE))
    assert not found, "\n".join(found)


def test_no_private_name_is_used_across_modules():
    package = sources(PACKAGE)
    found = private_uses({**package, **sources(ROOT / "tests", ROOT / "bench")}, package)
    assert not found, "\n".join(found)


def test_gtsam_rosbags_and_yourdfpy_only_where_they_belong():
    found = foreign_imports(sources(PACKAGE))
    assert not found, "\n".join(found)


# -- the checkers catch what they claim to (planted violations) ---------------------------------------

def _planted(module: str, source: str) -> dict[str, str]:
    code = sources(PACKAGE)
    return {**code, module: code.get(module, "") + "\n" + source + "\n"}


def test_a_planted_back_import_is_reported():
    top = back_imports(_planted("fg_calib.se3", "from fg_calib import cli"))
    assert any(f.startswith("fg_calib.se3 ") and f.endswith("imports fg_calib.cli, a later stage") for f in top), top
    # inside a function, and inside a package
    lazy = back_imports(_planted("fg_calib.robot", "def f():\n    import fg_calib.pipeline"))
    assert any("fg_calib.robot" in f and "imports fg_calib.pipeline" in f for f in lazy), lazy
    inner = back_imports(_planted("fg_calib.graph.keys", "from fg_calib.graph.build import Problem"))
    assert any("fg_calib.graph.keys" in f and "later module of its package" in f for f in inner), inner
    # a module importing its own package's __init__ (which re-exports it) is a back-import too
    init = back_imports(_planted("fg_calib.graph.params", "from fg_calib.graph import build_problem"))
    assert any("fg_calib.graph.params" in f and "imports fg_calib.graph," in f for f in init), init


def test_a_planted_private_import_is_reported():
    code = {"fg_calib.robot": "def _fmt(x):\n    return x\n",
            "fg_calib.export": "from fg_calib.robot import _fmt\n",
            "fg_calib.bags": "from fg_calib.bags.reader import _stamp as stamp\n",
            "fg_calib.bags.reader": "def _stamp():\n    pass\n",
            "tests.test_x": "from fg_calib import robot\nimport fg_calib.bags.reader as r\n"
                            "robot._fmt(1)\nr._stamp()\nrobot.__name__\n"}
    found = private_uses(code)
    assert found == ["fg_calib.export (line 1) imports fg_calib.robot._fmt",
                     "fg_calib.bags (line 1) imports fg_calib.bags.reader._stamp",
                     "tests.test_x (line 3) uses fg_calib.robot._fmt",
                     "tests.test_x (line 4) uses fg_calib.bags.reader._stamp"], found


def test_a_planted_gtsam_import_is_reported():
    found = foreign_imports(_planted("fg_calib.report", "import gtsam"))
    assert any(f.startswith("fg_calib.report") and "imports gtsam" in f for f in found), found
    found = foreign_imports(_planted("fg_calib.association", "from rosbags.highlevel import AnyReader"))
    assert any(f.startswith("fg_calib.association") and "imports rosbags" in f for f in found), found

"""Data flows one way: a stage imports only from the stages before it (README, 'Layout')."""

import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "fg_calib"
ORDER = ["errors", "se3", "schema", "config", "robot", "bags", "observations", "association", "graph", "solve",
         "analysis", "results", "export", "report", "pipeline", "diagnose", "recalibrate", "incremental", "baseline",
         "sim", "experiment", "console", "cli"]
IMPORT = re.compile(r"^\s*(?:from|import) fg_calib\.?(\w*)(?: import ([\w, ]+))?", re.M)


def _stage(path: Path) -> str:
    first = path.relative_to(PACKAGE).parts[0]
    return first.removesuffix(".py")


def test_every_module_is_in_the_stage_order():
    stages = {_stage(p) for p in PACKAGE.rglob("*.py")} - {"__init__"}
    assert stages <= set(ORDER), f"add new stages to ORDER: {sorted(stages - set(ORDER))}"


def test_no_stage_imports_a_later_one():
    rank = {name: i for i, name in enumerate(ORDER)}
    backwards = []
    for path in PACKAGE.rglob("*.py"):
        stage = _stage(path)
        if stage not in rank:
            continue
        for module, names in IMPORT.findall(path.read_text(encoding="utf-8")):
            for target in [module] if module else [n.strip() for n in names.split(",")]:
                if target in rank and rank[target] > rank[stage]:
                    backwards.append(f"{path.relative_to(PACKAGE)} imports {target}")
    assert not backwards


def test_only_bags_imports_rosbags_and_only_robot_imports_yourdfpy():
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        if re.search(r"^\s*(from|import) rosbags", text, re.M):
            assert _stage(path) == "bags", path
        if re.search(r"^\s*(from|import) yourdfpy", text, re.M):
            assert _stage(path) == "robot", path

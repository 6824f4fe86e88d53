"""The documentation ships with the package, says what the code does, and is what the code cites."""

from __future__ import annotations

import dataclasses
import re
import tomllib
from pathlib import Path

import yaml

from fg_calib import cli, config

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "fg_calib" / "docs"


def _yaml_blocks(markdown: str, after_heading: str) -> list[str]:
    section = markdown.split(f"## {after_heading}", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```yaml\n(.*?)```", section, re.S)


def test_the_complete_example_is_the_demo_config():
    """docs/config.md's complete example loads to exactly configs/demo.yaml's config (every default
    it spells out is the code's default)."""
    block = _yaml_blocks((DOCS / "config.md").read_text(encoding="utf-8"), "A complete example")[0]
    demo = ROOT / "configs" / "demo.yaml"
    documented = config.parse(yaml.safe_load(block), demo)
    assert dataclasses.replace(documented, source=None) == dataclasses.replace(config.load(demo), source=None)


def test_the_minimal_example_parses():
    blocks = _yaml_blocks((DOCS / "config.md").read_text(encoding="utf-8"), "A complete example")
    cfg = config.parse(yaml.safe_load(blocks[1]), ROOT / "configs" / "minimal.yaml")
    assert [c.name for c in cfg.cameras] == ["stand", "wrist"]
    assert cfg.parameters[0].free == config.AXES


def test_run_help_names_files_that_ship(capsys):
    try:
        cli.main(["run", "--help"])
    except SystemExit as done:
        assert done.code == 0
    named = re.findall(r"(/\S+?\.md)", capsys.readouterr().out.replace("\n", " "))
    assert any(n.endswith("config.md") for n in named), named
    for n in named:
        assert Path(n).is_file(), n
        assert Path(n).resolve().parent == DOCS.resolve()


def test_every_cited_doc_exists_and_ships():
    cited = set()
    for path in [*(ROOT / "fg_calib").rglob("*.py"), *(ROOT / "tests").glob("*.py"), ROOT / "README.md"]:
        cited |= set(re.findall(r"docs/([\w-]+\.md)", path.read_text(encoding="utf-8")))
    assert cited, "the code cites its docs"
    missing = sorted(c for c in cited if not (DOCS / c).is_file())
    assert not missing, missing
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "docs/*.md" in package_data["fg_calib"]
    assert not [p for p in ROOT.joinpath("fg_calib").rglob("*.py") if "DESIGN.md" in p.read_text(encoding="utf-8")]

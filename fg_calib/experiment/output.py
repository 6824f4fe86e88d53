"""How the experiments present their numbers: cells (mm, %, axis values), result rows for
experiment.yaml, the tables (README.md and console) and the PNG plots."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, field, fields
from pathlib import Path
from typing import Any, Protocol

from fg_calib.experiment.common import is_rotation
from fg_calib.report import pyplot, save  # the project's one headless-matplotlib switch

Table = tuple[list[str], list[list[str]]]  # header, rows


def mm(x: float | None) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x * 1000:.2f}"


def pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f}%"


def fmt_axis(name: str, v: float | None) -> str:
    """A signed axis value: rotations in rad, translations in mm."""
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:+.4f}" if is_rotation(name) else f"{v * 1000:+.2f}"


# -- rows ----------------------------------------------------------------------------------------

def plot_only() -> Any:
    """A row field (per-landmark values) that the plot uses and experiment.yaml leaves out."""
    return field(default=(), repr=False, metadata={"plot_only": True})


class Record:
    """Mixin of the result-row dataclasses: ``as_dict`` is the row in experiment.yaml."""

    def as_dict(self) -> dict[str, Any]:
        row: Any = self  # a dataclass (the subclasses are)
        d = asdict(row)
        for f in fields(row):
            if f.metadata.get("plot_only"):
                del d[f.name]
        return d


class Grasps(Protocol):
    @property
    def grasp_before(self) -> float | None: ...

    @property
    def grasp_after(self) -> float | None: ...


def with_grasp(truth: str | None, header: list[str], rows: list[list[str]], results: Sequence[Grasps]) -> Table:
    """The table with the simulated grasp success before/after appended, when the data has a truth."""
    if not truth:
        return header, rows
    return (header + ["grasp before", "grasp after"],
            [row + [pct(r.grasp_before), pct(r.grasp_after)] for row, r in zip(rows, results)])


# -- tables and README.md ------------------------------------------------------------------------

def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def bullets(items: Sequence[str]) -> str:
    return "".join(f"* {n}\n" for n in items)


def write_readme(out: Path, title: str, intro: str, table: Table, notes: Sequence[str], extra: str = "") -> None:
    """README.md: the title, an intro paragraph, the table, ``extra`` and the notes as bullets."""
    (out / "README.md").write_text(f"# {title}\n\n{intro}\n\n" + md_table(*table) + "\n" + extra + bullets(notes),
                                   encoding="utf-8")


def print_table(console: Any, title: str, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    if console is None:
        return
    from rich.table import Table as RichTable

    t = RichTable(title=title)
    for i, h in enumerate(header):
        t.add_column(h, justify="left" if i == 0 else "right")
    for r in rows:
        t.add_row(*r)
    console.print(t)


# -- plots ---------------------------------------------------------------------------------------

def save_figure(fig: Any, path: Path) -> None:
    save(pyplot(), fig, path)

"""fg_calib.sweep: a tiny sweep on a Dask LocalCluster (2 worker processes) gives the serial results bit for
bit, in input order; task errors come back as the project's errors (the first in input order); the CLI's
--workers / --scheduler. One cluster serves the whole module (it starts in ~1-2 s)."""

from __future__ import annotations

import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fg_calib import sweep
from fg_calib.cli import main
from fg_calib.errors import ConfigError, SweepError
from fg_calib.experiment.common import load, prepared
from fg_calib.experiment.spread import spread_task

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.yaml"


def seeded_draw(scale: float, seed: int) -> np.ndarray:
    """A task whose randomness is its own (its seed): the same bits in any process."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(40, 40))
    return np.linalg.eigvalsh(a @ a.T) * scale


def fails_at(bad: frozenset[int], i: int) -> int:
    if i in bad:
        raise ConfigError(f"task {i} cannot run", key=f"tasks[{i}]")
    return i


@pytest.fixture(scope="module")
def pool():
    # started at once, its workers importing the spread experiment meanwhile (what `experiment spread` does)
    with sweep.session(sweep.Engine(2), warm=("fg_calib.experiment.spread",)) as p:
        assert p.client is not None and len(p.warming) == 2
        yield p


def test_a_tiny_spread_sweep_on_a_local_cluster_equals_serial_bit_for_bit(pool):
    base = load(DEMO)
    prep = prepared(base, base.cfg)
    tasks = [None, 0, 3, 7]  # the all-scenes solve and three scenes alone
    seen: list[tuple[int, int]] = []
    on_cluster = pool.map(spread_task, tasks, prep, progress=lambda d, n: seen.append((d, n)))
    assert pool.client is not None and len(pool.client.scheduler_info()["workers"]) == 2  # it did run on Dask
    serial = sweep.run(spread_task, tasks, prep)
    # pickled, floats are their bits: equal bytes = equal to the last bit (and in the same order)
    assert pickle.dumps(on_cluster) == pickle.dumps(serial)
    assert seen[0] == (0, 4) and seen[-1] == (4, 4) and [d for d, _ in seen] == sorted(d for d, _ in seen)


def test_seeded_tasks_give_the_same_bits_in_input_order(pool):
    seeds = list(range(12, 0, -1))
    on_cluster = pool.map(seeded_draw, seeds, 2.0)
    serial = sweep.Pool(sweep.Engine(1)).map(seeded_draw, seeds, 2.0)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(on_cluster, serial))
    assert on_cluster[0].tobytes() == seeded_draw(2.0, 12).tobytes()


def test_a_task_error_is_the_projects_error_the_first_in_input_order(pool):
    bad = frozenset({1, 3})
    for p in (pool, sweep.Pool(sweep.Engine(1))):
        with pytest.raises(ConfigError) as err:
            p.map(fails_at, [0, 1, 2, 3], bad)
        assert str(err.value) == "task 1 cannot run" and err.value.key == "tasks[1]"
    assert pool.map(fails_at, [5, 4], bad) == [5, 4]  # the pool still works after a failed map


def test_workers_option():
    assert sweep.parse_workers("auto") == 0 and sweep.parse_workers("3") == 3
    assert sweep.Engine(0).local_workers() == sweep.cores() and sweep.Engine(8).local_workers(tasks=2) == 2
    assert sweep.Engine(1).serial and not sweep.Engine(2).serial and not sweep.Engine(1, "tcp://x:1").serial
    for bad in ("x", "-1", "1.5"):
        with pytest.raises(SweepError, match="--workers"):
            sweep.parse_workers(bad)


def test_cli_bad_engine_options_are_one_error_line(tmp_path, capsys, monkeypatch):
    assert main(["experiment", "spread", str(DEMO), "--out", str(tmp_path / "x"), "--workers", "many"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --workers 'many'") and len(err.splitlines()) == 1
    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT_S", 0.5)
    assert main(["experiment", "spread", str(DEMO), "--out", str(tmp_path / "x"), "--scheduler",
                 "tcp://127.0.0.1:9", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --scheduler tcp://127.0.0.1:9: cannot connect") and len(err.splitlines()) == 1
    assert not (tmp_path / "x").exists()


def small_config(tmp_path: Path, scenes: str = "[0-2]") -> Path:
    """The demo's config on some of its bags (paths absolute, so that it can live in ``tmp_path``)."""
    data = yaml.safe_load(DEMO.read_text())
    data["robot"]["urdf"] = str((DEMO.parent / data["robot"]["urdf"]).resolve())
    data["bags"] = [{"path": str(ROOT / f"data/demo/sim/scenes/scene_00{scenes}.bag"), "scene_gap": 1.0}]
    data["output"] = {"dir": str(tmp_path / "unused")}
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_experiment_spread_on_an_existing_scheduler_writes_what_serial_writes(pool, tmp_path):
    address = pool.client.scheduler.address
    cfg = str(small_config(tmp_path))
    assert main(["experiment", "spread", cfg, "--out", str(tmp_path / "dask"), "--scheduler", address, "--quiet"]) == 0
    assert main(["experiment", "spread", cfg, "--out", str(tmp_path / "serial"), "--quiet"]) == 0
    for name in ("experiment.yaml", "README.md"):
        assert (tmp_path / "dask" / name).read_bytes() == (tmp_path / "serial" / name).read_bytes(), name


def test_help_does_not_import_dask():
    code = "import sys; from fg_calib.cli import build_parser; build_parser(); print('dask' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"

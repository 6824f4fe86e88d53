"""Stage timings and peak memory of ``fgcalib run`` on the demo and on a scaled simulated scenario.

    python bench/run_stages.py [--scenes 50] [--keep DIR]

Prints, per dataset: detections, views, landmarks; seconds per stage (read, associate, build, solve,
covariance) and end to end; peak RSS. Baselines measured in the same run:
* read: a bare rosbags pass over the same bags (open + deserialise every message) — our read stage
  as a ratio of it shows what sync/segmenting/tracking costs on top of reading;
* memory: the same scenario with 4x longer holds per pose — peak RSS should grow only by the kept
  observations (views are averaged, so it should barely grow).
Nothing is asserted: this prints figures for the closing note and for regressions.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _scaled_scenario(dst: Path, scenes: int, duration: float) -> Path:
    sc = yaml.safe_load((ROOT / "data" / "demo" / "scenario.yaml").read_text())
    sc["robot"]["urdf"] = str(ROOT / "data" / "demo" / "robot.urdf")
    sc["scenes"]["sample"]["count"] = scenes
    sc["scenes"]["duration"] = duration
    sc["output"]["dir"] = str(dst / "sim")
    path = dst / "scenario.yaml"
    path.write_text(yaml.safe_dump(sc))
    return path


def _child(config: str) -> None:
    """Run the stages in this (fresh) process and print one JSON line."""
    from fg_calib import config as config_mod
    from fg_calib import pipeline, result_folder

    t0 = time.perf_counter()
    cfg = config_mod.load(Path(config))
    prep = pipeline.prepare(cfg)
    run = pipeline.calibrate(prep)
    t1 = time.perf_counter()
    out = Path(tempfile.mkdtemp()) / "out"
    result_folder.write_result(run, out, report=False)
    t2 = time.perf_counter()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB -> MiB (Linux)
    print(json.dumps({
        "detections": sum(prep.data.detections_per_camera.values()), "views": len(prep.data.views),
        "landmarks": len(prep.assoc.landmarks), "scenes": len(prep.data.scenes),
        "observations": len(run.problem.observations), "iterations": run.solution.iterations,
        **{k: round(v, 3) for k, v in run.timings.items()}, "export": round(t2 - t1, 3),
        "end_to_end": round(t2 - t0, 3), "peak_rss_mib": round(peak, 1),
    }))


def _raw_read(config: str) -> None:
    """Baseline: open every bag and deserialise every message with rosbags, nothing else."""
    from rosbags.highlevel import AnyReader

    from fg_calib import config as config_mod

    cfg = config_mod.load(Path(config))
    t0 = time.perf_counter()
    n = 0
    for path, _ in cfg.bag_paths():
        with AnyReader([path]) as reader:
            for conn, _, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                n += 1
    print(json.dumps({"messages": n, "raw_read": round(time.perf_counter() - t0, 3)}))


def _read_memory(config: str) -> None:
    """Peak Python allocation (tracemalloc) of the whole read stage; and the bytes per detection and
    per joint sample of the buffers a bag is read into, against the same items as Python tuples (how
    they were held before: the representation's baseline)."""
    import tracemalloc
    from array import array

    import numpy as np

    from fg_calib import config as config_mod
    from fg_calib.bags import bag_info
    from fg_calib.observations import DetectionBuffer, camera_chains, load_dataset
    from fg_calib.robot import KinematicTree

    cfg = config_mod.load(Path(config))
    tree = KinematicTree.load(cfg.robot.urdf, cfg.robot.base_frame)
    joints = {j for c in camera_chains(cfg, tree) for j in c.joints}
    tracemalloc.start()
    data = load_dataset(cfg, tree)
    ours = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    detections = sum(data.detections_per_camera.values())
    samples = sum(bag_info(p).topics[cfg.kinematics.topic].count for p, _ in cfg.bag_paths()) * len(joints)

    def allocated(build) -> float:
        tracemalloc.start()
        kept = build()
        size = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        del kept
        return size

    n = 100_000
    z = [0.1, 0.2, 0.3]
    buffer = DetectionBuffer()
    per_det = allocated(lambda: [buffer.add(i % 2, float(i), "apple", z) for i in range(n)] and buffer) / n
    per_det_tuple = allocated(lambda: [(i % 2, float(i), "apple", np.array(z)) for i in range(n)]) / n
    per_sample = allocated(lambda: array("d", [float(i) for i in range(2 * n)])) / n
    per_sample_tuple = allocated(lambda: [(float(i), float(i)) for i in range(n)]) / n
    print(json.dumps({"read_peak_mib": round(ours / 2**20, 2), "detections": detections, "joint_samples": samples,
                      "bytes_per_detection": round(per_det), "bytes_per_detection_tuple": round(per_det_tuple),
                      "bytes_per_sample": round(per_sample), "bytes_per_sample_tuple": round(per_sample_tuple)}))


def _measure(mode: str, config: Path) -> dict:
    res = subprocess.run([sys.executable, __file__, mode, str(config)], capture_output=True, text=True,
                         check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _simulate(scenario: Path) -> Path:
    from fg_calib import sim

    return sim.simulate(scenario).config


def _row(name: str, m: dict, raw: dict) -> None:
    print(f"\n== {name}: {m['scenes']} scenes, {m['detections']} detections -> {m['views']} views, "
          f"{m['landmarks']} landmarks, {m['observations']} factors; {raw['messages']} messages")
    stages = ["robot", "read", "associate", "build", "solve", "covariance", "export"]
    print("   " + "  ".join(f"{s} {m[s]:.2f}s" for s in stages) + f"   end-to-end {m['end_to_end']:.2f}s "
          f"(LM iterations {m['iterations']})")
    print(f"   read / bare rosbags pass = {m['read']:.2f} / {raw['raw_read']:.2f} = "
          f"{m['read'] / raw['raw_read']:.2f}x;  solve+covariance {m['solve'] + m['covariance']:.2f}s;  "
          f"peak RSS {m['peak_rss_mib']:.0f} MiB")


def main() -> None:
    modes = {"--child": _child, "--raw": _raw_read, "--read-memory": _read_memory}
    if len(sys.argv) == 3 and sys.argv[1] in modes:
        modes[sys.argv[1]](sys.argv[2])
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=50)
    ap.add_argument("--keep", type=Path, help="keep the generated data here")
    args = ap.parse_args()
    print(f"fg_calib stage benchmark on {os.cpu_count()} cores, python {sys.version.split()[0]}")
    demo = ROOT / "configs" / "demo.yaml"
    _row("demo", _measure("--child", demo), _measure("--raw", demo))
    work = args.keep or Path(tempfile.mkdtemp(prefix="fgcalib-bench-"))
    results, memory = {}, {}
    for label, duration in (("scaled", 2.0), ("scaled, 4x longer holds", 8.0)):
        d = work / label.replace(" ", "_").replace(",", "")
        d.mkdir(parents=True, exist_ok=True)
        t = time.perf_counter()
        cfg = _simulate(_scaled_scenario(d, args.scenes, duration))
        print(f"\n(simulated {label} in {time.perf_counter() - t:.1f} s)")
        results[label] = m = _measure("--child", cfg)
        _row(label, m, _measure("--raw", cfg))
        memory[label] = _measure("--read-memory", cfg)
    a, b = results["scaled"], results["scaled, 4x longer holds"]
    print(f"\nmemory vs bag length: {b['detections'] / a['detections']:.1f}x detections -> peak RSS "
          f"{a['peak_rss_mib']:.0f} -> {b['peak_rss_mib']:.0f} MiB ({b['peak_rss_mib'] / a['peak_rss_mib']:.2f}x)")
    for label, r in memory.items():
        print(f"read stage, {label}: peak Python allocation {r['read_peak_mib']:.2f} MiB for {r['detections']} "
              f"detections + {r['joint_samples']} joint samples (bags are read one at a time)")
    r = next(iter(memory.values()))
    print(f"buffers a bag is read into: {r['bytes_per_detection']} B a detection, {r['bytes_per_sample']} B a joint "
          f"sample; as Python tuples: {r['bytes_per_detection_tuple']} B and {r['bytes_per_sample_tuple']} B "
          f"({r['bytes_per_detection_tuple'] / r['bytes_per_detection']:.1f}x and "
          f"{r['bytes_per_sample_tuple'] / r['bytes_per_sample']:.1f}x ours)")

if __name__ == "__main__":
    main()

"""CLI vs bare propagation: ``eskf propagate`` file -> TUM + covariance diagonal.

Generates (or reuses) 1 min and 1 h 200 Hz EuRoC recordings with ``eskf simulate``, then measures

(a) bare propagation: ``Propagator.propagate(state, P0, t, w, a, return_history="diag")`` on
    in-memory arrays with the configuration's defaults (median of 3, after a warm-up call);
(b) the CLI ``eskf propagate IMU --config C --init INIT --out x.tum --covariance x.npz
    --covariance-kind diag --quiet``: wall time (median of 3) and peak RSS of the subprocess.

Usage: ``python scripts/bench_cli.py [--dir DIR] [--config configs/sim_figure8.yaml]``.
Prints a markdown table.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("eskf")


def ensure(dirp: Path, name: str, seconds: int, config: str) -> Path:
    out = dirp / name
    if not (out / "imu0.csv").exists():
        subprocess.run([str(EXE), "simulate", "--config", config, "--duration", str(seconds), "--out", str(out)],
                       check=True, stdout=subprocess.DEVNULL)
    init = out / "init.csv"
    if not init.exists():
        with open(out / "groundtruth.csv") as fh, open(init, "w") as o:
            for _ in range(3):
                o.write(fh.readline())
    return out


def bare(config: str, rec: Path) -> float:
    import numpy as np

    from eskf.config import load_config
    from eskf.io import open_imu
    from eskf.io.initial_state import interpolate_state, read_pose_or_state
    from eskf.state import NominalState

    cfg = load_config(config)
    prop = cfg.propagator()
    ch = open_imu(rec / "imu0.csv", "euroc").read_all()
    t0 = int(ch.t_ns[0])
    t = (ch.t_ns - t0).astype(np.float64) * 1e-9
    ini = interpolate_state(read_pose_or_state(rec / "init.csv", near_ns=t0), t0)
    ic = cfg.initial_state
    st = NominalState(q=ini.q_IG, bg=ini.bg if ini.bg is not None else np.array(ic.gyro_bias, float), v=ini.v_G,
                      ba=ini.ba if ini.ba is not None else np.array(ic.accel_bias, float), p=ini.p_G, t=0.0)
    P0 = cfg.initial_covariance()
    prop.propagate(st, P0, t[:1000], ch.omega[:1000], ch.accel[:1000], return_history="diag")  # warm-up/compile
    times = []
    for _ in range(3):
        w0 = time.perf_counter()
        prop.propagate(st, P0, t, ch.omega, ch.accel, return_history="diag")
        times.append(time.perf_counter() - w0)
    return statistics.median(times)


def cli(config: str, rec: Path, out: Path) -> tuple[float, float]:
    cmd = [str(EXE), "propagate", str(rec / "imu0.csv"), "--config", config, "--init", str(rec / "init.csv"),
           "--out", str(out / "x.tum"), "--covariance", str(out / "x.npz"), "--covariance-kind", "diag", "--quiet"]
    subprocess.run(cmd, check=True)  # warm (numba cache, page cache)
    walls, rss = [], []
    for _ in range(3):
        w0 = time.perf_counter()
        # a fresh grandchild per run so that ru_maxrss is that run's peak
        r = subprocess.run([sys.executable, "-c", _RSS_CHILD, *cmd], check=True, capture_output=True, text=True)
        walls.append(time.perf_counter() - w0)
        rss.append(int(r.stdout.split()[-1]))
    return statistics.median(walls), max(rss) / 1024.0


_RSS_CHILD = """
import resource, subprocess, sys
subprocess.run(sys.argv[1:], check=True)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=os.environ.get("ESKF_BENCH_DIR", "/tmp/eskf_bench_cli"))
    ap.add_argument("--config", default=str(ROOT / "configs" / "sim_figure8.yaml"))
    a = ap.parse_args()
    d = Path(a.dir)
    d.mkdir(parents=True, exist_ok=True)
    rows = []
    for name, secs in (("1 min", 60), ("1 h", 3600)):
        rec = ensure(d, f"sim_{secs}s", secs, a.config)
        n = sum(1 for _ in open(rec / "imu0.csv", "rb")) - 1
        b = bare(a.config, rec)
        w, r = cli(a.config, rec, d)
        rows.append((name, n, (rec / "imu0.csv").stat().st_size / 1e6, b, w, r))
    print("| recording | IMU rows | file MB | bare propagate [s] | CLI wall [s] | CLI / bare | CLI peak RSS [MB] |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name, n, mb, b, w, r in rows:
        print(f"| {name} | {n} | {mb:.1f} | {b:.3f} | {w:.2f} | {w / b:.2f} | {r:.0f} |")
    _ = resource  # (ru_maxrss is read in the child helper)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""CLI vs bare propagation: ``eskf propagate`` file -> TUM + covariance diagonal.

Generates (or reuses) 1 min and 1 h 200 Hz EuRoC recordings with ``eskf simulate``, then measures

(a) bare propagation: ``Propagator.propagate(state, P0, t, w, a, return_history="diag")`` on
    in-memory arrays with the configuration's defaults (after a warm-up call);
(b) the CLI ``eskf propagate IMU --config C --init INIT --out x.tum --covariance x.npz
    --covariance-kind diag --quiet``: wall time and peak RSS of the process (its own rusage).

(a) and (b) alternate ``--repeat`` times (default 7); the table gives the medians, their ratio and
the *paired* ratio (median over repeats of CLI / bare of the same repeat: steadier on a machine
whose speed drifts). eskf's bytecode is compiled first (``compileall``, what pip does for a
regular install) when the environment disables writing it (``PYTHONDONTWRITEBYTECODE``, set on the
development machine): otherwise every CLI start would compile eskf's modules from source.

With ``--rrd`` also (c) the same CLI command with ``--rrd x.rrd`` (a rerun recording written while
propagating), in the same interleaved repeats: a second table gives its wall time, what ``--rrd``
adds (paired: median over repeats of (c) - (b)) and its peak RSS. What it adds to the 1-minute run
is mostly fixed (importing rerun-sdk); the 1-hour figure minus the 1-minute one is the cost of
logging the hour.

Usage: ``python scripts/bench_cli.py [--dir DIR] [--config configs/sim_figure8.yaml] [--repeat N]
[--rrd]``. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import os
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


def bare_setup(config: str, rec: Path):
    """``run()`` → seconds of one bare propagation of the recording (arrays in memory, warmed up)."""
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

    def run() -> float:
        w0 = time.perf_counter()
        prop.propagate(st, P0, t, ch.omega, ch.accel, return_history="diag")
        return time.perf_counter() - w0

    return run


def cli_cmd(config: str, rec: Path, out: Path) -> list[str]:
    return [str(EXE), "propagate", str(rec / "imu0.csv"), "--config", config, "--init", str(rec / "init.csv"),
            "--out", str(out / "x.tum"), "--covariance", str(out / "x.npz"), "--covariance-kind", "diag", "--quiet"]


def cli_run(cmd: list[str]) -> tuple[float, float]:
    """(wall [s], peak RSS [MB]) of one CLI process.

    Started from a small helper interpreter that times it and reads its rusage: a child forked
    straight from this (large) process would count this process's pages in its peak RSS (the
    kernel records the old address space's peak at exec).
    """
    r = subprocess.run([sys.executable, "-c", _CHILD, *cmd], check=True, capture_output=True, text=True)
    wall, rss_kb = r.stdout.split()[-2:]
    return float(wall), int(rss_kb) / 1024.0


_CHILD = """
import resource, subprocess, sys, time
w0 = time.perf_counter()
subprocess.run(sys.argv[1:], check=True)
w = time.perf_counter() - w0
print(w, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=os.environ.get("ESKF_BENCH_DIR", "/tmp/eskf_bench_cli"))
    ap.add_argument("--config", default=str(ROOT / "configs" / "sim_figure8.yaml"))
    ap.add_argument("--repeat", type=int, default=7, help="interleaved repeats (default 7)")
    ap.add_argument("--rrd", action="store_true", help="also the CLI with --rrd (rerun recording)")
    a = ap.parse_args()
    d = Path(a.dir)
    d.mkdir(parents=True, exist_ok=True)
    if sys.flags.dont_write_bytecode:
        import compileall

        import eskf

        compileall.compile_dir(Path(eskf.__file__).parent, quiet=1)
        print("eskf bytecode compiled (PYTHONDONTWRITEBYTECODE is set here; a regular install has it)")
    rows, rrd_rows = [], []
    for name, secs in (("1 min", 60), ("1 h", 3600)):
        rec = ensure(d, f"sim_{secs}s", secs, a.config)
        n = sum(1 for _ in open(rec / "imu0.csv", "rb")) - 1
        run_bare = bare_setup(a.config, rec)
        cmd = cli_cmd(a.config, rec, d)
        cmd_rrd = [*cmd, "--rrd", str(d / "x.rrd")]
        cli_run(cmd)  # warm (numba cache, page cache)
        if a.rrd:
            cli_run(cmd_rrd)
        B, W, R, WR, RR = [], [], [], [], []
        for _ in range(a.repeat):  # interleaved: a load change hits all alike
            B.append(run_bare())
            w, r = cli_run(cmd)
            W.append(w)
            R.append(r)
            if a.rrd:
                w, r = cli_run(cmd_rrd)
                WR.append(w)
                RR.append(r)
        if a.rrd:
            adds = statistics.median(x - y for x, y in zip(WR, W, strict=True))
            rrd_rows.append((name, statistics.median(W), statistics.median(WR), adds, max(RR)))
        paired = statistics.median(w / b for w, b in zip(W, B, strict=True))
        rows.append((name, n, (rec / "imu0.csv").stat().st_size / 1e6, statistics.median(B), statistics.median(W),
                     paired, max(R)))
    print(f"medians of {a.repeat} interleaved repeats; paired = median over repeats of CLI / bare of the same repeat")
    print("| recording | IMU rows | file MB | bare propagate [s] | CLI wall [s] | CLI / bare | paired | CLI peak RSS [MB] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, n, mb, b, w, pr, r in rows:
        print(f"| {name} | {n} | {mb:.1f} | {b:.3f} | {w:.2f} | {w / b:.2f} | {pr:.2f} | {r:.0f} |")
    if rrd_rows:
        print()
        print("| recording | CLI wall [s] | CLI --rrd wall [s] | --rrd adds, paired [s] | CLI --rrd peak RSS [MB] |")
        print("|---|---:|---:|---:|---:|")
        for name, w, wr, adds, r in rrd_rows:
            print(f"| {name} | {w:.2f} | {wr:.2f} | {adds:.2f} | {r:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

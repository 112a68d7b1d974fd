"""First-run (cold numba cache) timings of the CLI: the README's main command and a first ECEF run.

Usage::

    python scripts/bench_cold_start.py [--dir DIR] [--repeat N] [--skip-ecef] [--serial]

Each repeat uses a fresh, empty numba cache directory (``NUMBA_CACHE_DIR``; the package's own
``__pycache__`` cache is not touched) and runs, as separate processes, with wall and CPU times:

1. ``eskf propagate`` of the README's main command (``data/sim_figure8``, local frame: the
   propagation kernel and the text reader/writer compile), then the same command again (warm:
   everything loaded from the cache);
2. ``eskf propagate`` of an ECEF recording (made once by ``eskf simulate`` with an ECEF / WGS-84
   copy of ``configs/sim_figure8.yaml``) on the cache left by 1. — what a first ECEF run compiles
   after the local one (the generic kernel) — then again (warm).

The machine's load (1-minute average) is printed with each run: on a shared machine the figures
are inflated, read them with it. The compile notice line (``eskf: compiling …``) of each cold run
is checked to be there (and absent from the warm runs).

The README command's cold run compiles on two cores (:mod:`eskf._warmup`: a child process compiles
the closed-form kernel ``_run_local`` while the CLI compiles the rest). The CPU is reported as the
CLI process's own and its children's (the child), whose maximum is the critical path; the cold run
is checked to load ``_run_local`` from the cache (``NUMBA_DEBUG_CACHE``), i.e. not to compile it a
second time. ``--serial`` adds, in each repeat, a cold run with ``ESKF_PARALLEL_COMPILE=0`` (the
single-process compile), paired with the two-process one.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("eskf")
SIM = ROOT / "data" / "sim_figure8"


# ``eskf ARGS`` (the console script: eskf.cli.console_main) that also reports its own CPU and its children's
_WRAP = """import resource, sys
from eskf.cli import console_main
sys.argv[0] = "eskf"
rc = console_main()
s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
sys.stderr.write(f"\\n#cpu-split {s.ru_utime + s.ru_stime} {c.ru_utime + c.ru_stime}\\n")
sys.exit(rc)
"""


def run(cmd: list[str], env: dict) -> tuple[float, float, float, str, str]:
    """(wall [s], CPU of the CLI process [s], CPU of its children [s], stdout, stderr) of one run."""
    w0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-c", _WRAP, *cmd[1:]], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - w0
    if r.returncode != 0:
        raise SystemExit(f"failed ({r.returncode}): {' '.join(cmd)}\n{r.stderr}")
    split = [ln for ln in r.stderr.splitlines() if ln.startswith("#cpu-split ")][-1].split()
    return wall, float(split[1]), float(split[2]), r.stdout, r.stderr


def ecef_recording(d: Path, env: dict) -> tuple[Path, Path]:
    cfg = d / "sim_ecef.yaml"
    text = (ROOT / "configs" / "sim_figure8.yaml").read_text()
    text = text.replace("frame: local", "frame: ecef").replace("gravity: [0.0, 0.0, -9.81]", "gravity: wgs84")
    cfg.write_text(text)
    rec = d / "sim_ecef"
    if not (rec / "imu0.csv").exists():
        subprocess.run([str(EXE), "simulate", "--config", str(cfg), "--duration", "30", "--seed", "0",
                        "--out", str(rec), "--force"], env=env, check=True, capture_output=True)
    return cfg, rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", default=None, help="work directory (default: a temporary one)")
    ap.add_argument("--repeat", type=int, default=1, help="cold runs, each on a fresh cache (default 1)")
    ap.add_argument("--skip-ecef", action="store_true")
    ap.add_argument("--serial", action="store_true",
                    help="also a cold run with ESKF_PARALLEL_COMPILE=0 (single-process compile) per repeat")
    a = ap.parse_args(argv)
    d = Path(a.dir or tempfile.mkdtemp(prefix="eskf_cold_"))
    d.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    if sys.flags.dont_write_bytecode or env.get("PYTHONDONTWRITEBYTECODE"):
        import compileall

        import eskf

        compileall.compile_dir(Path(eskf.__file__).parent, quiet=1)  # what pip does for an install
    readme = [str(EXE), "propagate", str(SIM / "imu0.csv"), "--config", str(ROOT / "configs" / "sim_figure8.yaml"),
              "--init", str(SIM / "groundtruth.csv"), "--out", str(d / "x.tum"), "--covariance",
              str(d / "x_cov.npz"), "--truth", str(SIM / "groundtruth.csv")]
    if not a.skip_ecef:
        cfg, rec = ecef_recording(d, env)
        ecef = [str(EXE), "propagate", str(rec / "imu0.csv"), "--config", str(cfg), "--init",
                str(rec / "groundtruth.csv"), "--out", str(d / "e.tum"), "--covariance", str(d / "e_cov.npz")]
    rows: dict[str, list[tuple[float, float, float, float]]] = {}

    def timed(name: str, cmd: list[str], cache: Path, cold: bool, **extra: str) -> None:
        run_env = dict(env, NUMBA_CACHE_DIR=str(cache), **extra)
        check_hit = cold and extra.get("ESKF_PARALLEL_COMPILE") != "0" and cmd is readme
        if check_hit:
            run_env["NUMBA_DEBUG_CACHE"] = "1"  # numba prints its cache loads and saves
        load = os.getloadavg()[0]
        wall, cpu, cpu_children, out, err = run(cmd, run_env)
        noticed = "eskf: compiling" in err
        if noticed != cold:
            print(f"  warning: compile notice {'missing' if cold else 'printed'} in {name}")
        if check_hit:
            runs = [ln for ln in out.splitlines() if "_run_local-" in ln]
            if not any("data loaded" in ln for ln in runs) or any("data saved" in ln for ln in runs):
                print(f"  warning: {name}: _run_local was not loaded from the child's cache entry")
        rows.setdefault(name, []).append((wall, cpu, cpu_children, load))
        print(f"  {name:<40} wall {wall:6.2f} s  CPU {cpu:6.2f} s + children {cpu_children:6.2f} s  "
              f"(load {load:.1f})", flush=True)

    for i in range(a.repeat):
        if a.serial:
            cache = Path(tempfile.mkdtemp(prefix="numba_cache_", dir=d))
            timed("README command, cold, one process", readme, cache, True, ESKF_PARALLEL_COMPILE="0")
        cache = Path(tempfile.mkdtemp(prefix="numba_cache_", dir=d))
        print(f"repeat {i + 1}: fresh NUMBA_CACHE_DIR={cache}")
        timed("README command, cold cache", readme, cache, True)
        timed("README command, warm", readme, cache, False)
        if not a.skip_ecef:
            timed("first ECEF run (after README)", ecef, cache, True)
            timed("ECEF run, warm", ecef, cache, False)
    print()
    print("| run | wall [s] (median) | CPU, CLI process [s] | CPU, child [s] | load (1-min avg) |")
    print("|---|---:|---:|---:|---:|")
    for name, xs in rows.items():
        med = [statistics.median(x[k] for x in xs) for k in range(3)]
        print(f"| {name} | {med[0]:.2f} | {med[1]:.2f} | {med[2]:.2f} | {', '.join(f'{x[3]:.1f}' for x in xs)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

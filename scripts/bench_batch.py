"""Benchmark of many filters at once: eskf.propagate_batch vs a loop over Propagator.propagate,
and ``eskf batch`` with 1 vs 2 local Dask workers.

    .venv/bin/python scripts/bench_batch.py [--repeats 5] [--skip-kernel] [--skip-overhead] [--skip-cli]

Part 1: B = 1, 10, 100, 1000 filters over N = 2000 samples (200 Hz figure-eight, per-run noisy
IMU), local frame (closed-form kernel) and, at B = 100, ECEF (generic kernel): samples/s of the
loop, of propagate_batch with threads (1 and all CPUs), ``mode="prange"`` and the default
``mode="auto"``; the median of ``--repeats`` alternating runs, the ratio batch/loop, and for the
default also the median of the per-repeat (paired) ratios.

Part 2: ``eskf batch``'s per-run overhead from 40 tiny runs (1 s at 200 Hz each), 5 paired repeats
of in-process sequential runs vs a one-worker cluster (see :func:`bench_overhead`).

Part 3: 8 simulated recordings (``eskf simulate``, 120 s at 200 Hz each) through ``eskf batch``
with one and with two local worker processes (cluster start-up excluded and reported), against
the same 8 runs of ``eskf propagate``'s function in this process; per-run overhead =
(one-worker wall - in-process wall) / 8.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import eskf
from eskf.batch import propagate_batch

ROOT = Path(__file__).resolve().parents[1]


def _inputs(frame, traj, B, N, rate=200.0, seed=0):
    rec = eskf.simulate_imu(traj, frame, rate, (N - 1) / rate)
    rng = np.random.default_rng(seed)
    W = rec.omega_m[None] + 1e-3 * rng.standard_normal((B, N, 3))
    A = rec.accel_m[None] + 1e-2 * rng.standard_normal((B, N, 3))
    return rec.t, W, A, eskf.StateBatch.repeat(traj.state_at(0.0), B)


def _loop(prop, states, P0, t, W, A):
    for b in range(states.n):
        prop.propagate(states.state(b), P0, t, W[b], A[b])


def _variants(prop, states, P0, t, W, A) -> dict:
    return {
        "loop": lambda: _loop(prop, states, P0, t, W, A),
        "t1": lambda: propagate_batch(prop, states, P0, t, W, A, workers=1),
        "threads": lambda: propagate_batch(prop, states, P0, t, W, A, mode="threads"),
        "prange": lambda: propagate_batch(prop, states, P0, t, W, A, mode="prange"),
        "auto": lambda: propagate_batch(prop, states, P0, t, W, A),
    }


def bench_kernel(repeats: int, sizes=(1, 10, 100, 1000), ecef: bool = True) -> None:
    N = 2000
    P0 = np.diag(np.repeat([0.01, 2e-3, 0.05, 0.05, 0.02], 3) ** 2)
    noise = eskf.ImuNoise(1.6968e-4, 1.9393e-5, 2.0e-3, 3.0e-3)
    cases = [("local", eskf.LocalFrame(), eskf.FigureEightTrajectory(), B) for B in sizes]
    if ecef:
        cases.append(("ecef", eskf.EcefFrame(), eskf.EcefTrajectory(eskf.FigureEightTrajectory()), 100))
    ncpu = len(os.sched_getaffinity(0))
    print(f"propagate_batch, N = {N} samples per filter, {ncpu} CPUs, load {os.getloadavg()[0]:.1f} "
          f"(1-min average at start); median of {repeats}; Msamples/s (ratio to the loop)")
    print(f"{'frame':6s}{'B':>6s}{'loop':>10s}{'threads x1':>18s}{f'threads x{ncpu}':>18s}{'prange':>18s}"
          f"{'default (auto)':>18s}")
    for name, frame, traj, B in cases:
        t, W, A, states = _inputs(frame, traj, B, N)
        prop = eskf.Propagator(frame, noise)
        variants = _variants(prop, states, P0, t, W, A)
        for f in variants.values():  # compile / load and warm up
            f()
        times = {k: [] for k in variants}
        cpu = {k: [] for k in variants}
        for _ in range(repeats):
            for k, f in variants.items():
                c0, t0 = time.process_time(), time.perf_counter()
                f()
                times[k].append(time.perf_counter() - t0)
                cpu[k].append(time.process_time() - c0)
        rate = {k: B * N / statistics.median(v) / 1e6 for k, v in times.items()}
        cells = "".join(f"{rate[k]:8.2f} ({rate[k] / rate['loop']:4.2f}x)" for k in ("t1", "threads", "prange", "auto"))
        us = {k: statistics.median(v) / (B * N) * 1e6 for k, v in cpu.items()}
        paired = statistics.median(lo / au for lo, au in zip(times["loop"], times["auto"], strict=True))
        print(f"{name:6s}{B:6d}{rate['loop']:10.2f}{cells}   default/loop paired {paired:.2f}x; CPU µs/sample: "
              f"loop {us['loop']:.3f}, threads x1 {us['t1']:.3f}, x{ncpu} {us['threads']:.3f}, "
              f"prange {us['prange']:.3f}, auto {us['auto']:.3f}")
    print(f"load at end {os.getloadavg()[0]:.1f}")


def bench_cli(n_rec: int = 8, duration: float = 120.0) -> None:
    from distributed import Client, LocalCluster

    from eskf import cli
    from eskf.cli import batch as cli_batch

    cfg = ROOT / "configs" / "sim_figure8.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        lines = ["defaults:", f"  config: {cfg}", "runs:"]
        for i in range(n_rec):
            d = tmp / f"rec{i}"
            assert cli.main(["simulate", "--config", str(cfg), "--duration", str(duration), "--seed", str(i),
                             "--out", str(d), "--quiet"]) == 0
            lines += [f"  - name: r{i}", f"    imu: {d / 'imu0.csv'}", f"    init: {d / 'groundtruth.csv'}"]
        (tmp / "m.yaml").write_text("\n".join(lines) + "\n")
        # in this process, the same function and outputs, sequentially (warm)
        man = cli_batch.load_manifest(str(tmp / "m.yaml"), str(tmp / "seq"))
        os.makedirs(tmp / "seq")
        cli_batch.run_one(man.runs[0])  # warm-up (numba import and cache)
        os.remove(man.runs[0].out)
        os.remove(man.runs[0].covariance)
        t0 = time.perf_counter()
        rows = [cli_batch.run_one(s) for s in man.runs]
        seq = time.perf_counter() - t0
        assert all(r["status"] == "ok" for r in rows), rows
        samples = sum(int(r["samples"]) for r in rows)
        walls = {}
        for nw in (1, 2, 1, 2):
            out = tmp / f"out{nw}_{len(walls.get(nw, []))}"
            man = cli_batch.load_manifest(str(tmp / "m.yaml"), str(out))
            os.makedirs(out)
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=nw, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
            client.run(cli_batch._warm_up)  # numba's import in each worker (as the first run would)
            t_up = time.perf_counter() - t0
            t0 = time.perf_counter()
            rows = cli_batch.run_manifest(man, str(out), client, progress=False)
            wall = time.perf_counter() - t0
            client.close()
            cluster.close()
            assert all(r["status"] == "ok" for r in rows), rows
            walls.setdefault(nw, []).append((wall, t_up))
    w1 = min(w for w, _ in walls[1])
    w2 = min(w for w, _ in walls[2])
    up = statistics.median([u for v in walls.values() for _, u in v])
    print(f"\neskf batch: {n_rec} recordings x {duration:.0f} s at 200 Hz ({samples} samples in all), load "
          f"{os.getloadavg()[0]:.1f}")
    print(f"  in-process sequential (cmd_propagate, warm): {seq:.2f} s ({seq / n_rec:.3f} s per run)")
    print(f"  1 worker: {w1:.2f} s, 2 workers: {w2:.2f} s (best of 2 each): ratio {w1 / w2:.2f}x")
    print(f"  per-run overhead of the cluster (1 worker vs in-process): {(w1 - seq) / n_rec * 1e3:.0f} ms; "
          f"cluster start-up incl. numba import in the workers: {up:.1f} s")


def bench_overhead(n_rec: int = 40, duration: float = 1.0, repeats: int = 5) -> None:
    """Per-run overhead of ``eskf batch``: many tiny runs, so the work per run is small and known.

    Each repeat: the ``n_rec`` runs one after another in this process (``cli_batch.run_one``, the
    function a worker runs: warm, outputs removed between repeats), then a fresh embedded cluster of
    one worker process (start-up and numba's import in the worker timed apart, one warm-up run)
    running the same manifest. Overhead per run = (cluster wall - in-process wall) / n_rec, paired
    per repeat; the median and range over the repeats.
    """
    import shutil

    from distributed import Client, LocalCluster

    from eskf import cli
    from eskf.cli import batch as cli_batch

    cfg = ROOT / "configs" / "sim_figure8.yaml"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        d = tmp / "rec"
        assert cli.main(["simulate", "--config", str(cfg), "--duration", str(duration), "--seed", "1",
                         "--out", str(d), "--quiet"]) == 0
        lines = ["defaults:", f"  config: {cfg}", f"  imu: {d / 'imu0.csv'}", f"  init: {d / 'groundtruth.csv'}",
                 "runs:"] + [f"  - name: r{i}" for i in range(n_rec)]
        (tmp / "m.yaml").write_text("\n".join(lines) + "\n")
        # the warm-up run has a name of its own: Dask keys a run's task by its name, and once a
        # same-named warm-up's held result came back instead of the timed run (not reproduced since)
        (tmp / "warm.yaml").write_text("\n".join(lines[:-n_rec] + ["  - name: warm"]) + "\n")
        per_run, inproc, cluster_wall, startup, in_worker = [], [], [], [], []
        for rep in range(repeats):
            out = tmp / f"seq{rep}"
            man = cli_batch.load_manifest(str(tmp / "m.yaml"), str(out))
            os.makedirs(out)
            row = cli_batch.run_one(man.runs[0])  # warm (numba, kernels, config)
            assert row["status"] == "ok", row
            os.remove(man.runs[0].out)
            os.remove(man.runs[0].covariance)
            t0 = time.perf_counter()
            rows = [cli_batch.run_one(spec) for spec in man.runs]
            seq = time.perf_counter() - t0
            assert all(r["status"] == "ok" for r in rows), rows
            shutil.rmtree(out)
            out = tmp / f"dask{rep}"
            os.makedirs(out)
            t0 = time.perf_counter()
            cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
            client.run(cli_batch._warm_up)
            warm_dir = tmp / f"warm{rep}"
            os.makedirs(warm_dir)
            wman = cli_batch.load_manifest(str(tmp / "warm.yaml"), str(warm_dir))
            cli_batch.run_manifest(wman, str(warm_dir), client, progress=False)
            startup.append(time.perf_counter() - t0)
            man = cli_batch.load_manifest(str(tmp / "m.yaml"), str(out))
            t0 = time.perf_counter()
            rows = cli_batch.run_manifest(man, str(out), client, progress=False)
            wall = time.perf_counter() - t0
            client.close()
            cluster.close()
            assert all(r["status"] == "ok" for r in rows), rows
            shutil.rmtree(out)
            inproc.append(seq)
            cluster_wall.append(wall)
            per_run.append((wall - seq) / n_rec)
            in_worker.append((wall - sum(float(r["wall_s"]) for r in rows)) / n_rec)
    med = statistics.median
    print(f"\neskf batch per-run overhead: {n_rec} runs of a {duration:.0f} s recording at 200 Hz, 1 worker "
          f"process, {repeats} paired repeats, load {os.getloadavg()[0]:.1f}")
    print(f"  in-process run_one, sequential: median {med(inproc):.2f} s ({med(inproc) / n_rec * 1e3:.1f} ms per run)")
    print(f"  cluster, same runs: median {med(cluster_wall):.2f} s ({med(cluster_wall) / n_rec * 1e3:.1f} ms per run)")
    print(f"  overhead per run (cluster - in-process) / runs: median {med(per_run) * 1e3:.1f} ms "
          f"(range {min(per_run) * 1e3:.1f} to {max(per_run) * 1e3:.1f} ms)")
    print(f"  overhead per run (cluster - sum of the runs' own wall_s) / runs: median {med(in_worker) * 1e3:.1f} ms "
          f"(range {min(in_worker) * 1e3:.1f} to {max(in_worker) * 1e3:.1f} ms)")
    print(f"  fixed: cluster start-up, numba import in the worker and one warm-up run: median {med(startup):.1f} s")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--skip-cli", action="store_true")
    ap.add_argument("--skip-kernel", action="store_true")
    ap.add_argument("--skip-overhead", action="store_true")
    ap.add_argument("--sizes", default="1,10,100,1000", help="batch sizes B of part 1 (comma-separated)")
    ap.add_argument("--skip-ecef", action="store_true")
    a = ap.parse_args()
    if not a.skip_kernel:
        bench_kernel(a.repeats, tuple(int(x) for x in a.sizes.split(",")), not a.skip_ecef)
    if not a.skip_overhead:
        bench_overhead()
    if not a.skip_cli:
        bench_cli()


if __name__ == "__main__":
    main()

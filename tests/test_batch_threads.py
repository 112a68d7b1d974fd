"""propagate_batch's default mode is safe under concurrent callers and forks: four Python threads
calling it at once (as Dask's threaded workers do) neither abort the process nor change a result,
on numba's workqueue threading layer, the one that aborts when two threads enter a parallel
region at once. Run in a child process, so an abort fails this test instead of killing pytest."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import eskf
from eskf import batch
from eskf.batch import propagate_batch

pytest.importorskip("numba")

NOISE = eskf.ImuNoise(2e-3, 2e-4, 2e-2, 3e-2)
P0 = np.diag(np.repeat([0.01, 2e-3, 0.05, 0.05, 0.02], 3) ** 2)

_CHILD = textwrap.dedent("""
    import sys, threading
    import numpy as np
    import eskf
    from eskf import batch

    ran = []
    _dispatch = batch._dispatch
    def spy(*a, **k):
        m = _dispatch(*a, **k)
        ran.append(m)
        return m
    batch._dispatch = spy

    frame, traj = eskf.LocalFrame(), eskf.FigureEightTrajectory()
    rec = eskf.simulate_imu(traj, frame, 100.0, 0.5)
    B = 24
    rng = np.random.default_rng(3)
    W = rec.omega_m[None] + 0.01 * rng.standard_normal((B, rec.t.size, 3))
    A = rec.accel_m[None] + 0.1 * rng.standard_normal((B, rec.t.size, 3))
    states = eskf.StateBatch.repeat(traj.state_at(0.0), B)
    P0 = np.diag(np.repeat([0.01, 2e-3, 0.05, 0.05, 0.02], 3) ** 2)
    prop = eskf.Propagator(frame, eskf.ImuNoise(2e-3, 2e-4, 2e-2, 3e-2))
    ref = [prop.propagate(states.state(b), P0, rec.t, W[b], A[b]) for b in range(B)]
    X = np.stack([r.state.to_vector() for r in ref])
    Pr = np.stack([r.P for r in ref])
    batch.propagate_batch(prop, states, P0, rec.t, W, A, workers=2)  # load the kernels once
    ran.clear()

    n_threads, repeats = 4, 6
    go = threading.Barrier(n_threads)
    errors = []
    def worker():
        go.wait()
        for _ in range(repeats):
            r = batch.propagate_batch(prop, states, P0, rec.t, W, A, workers=2)
            dx = np.max(np.abs(r.state.packed() - X) / np.maximum(np.abs(X), 1.0))
            dp = np.max(np.abs(r.P - Pr)) / np.max(np.abs(Pr))
            errors.append(max(dx, dp))
    threads = [threading.Thread(target=worker) for _ in range(n_threads)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    import numba
    print(numba.threading_layer(), len(errors), max(errors), ran.count("prange"), ran.count("threads"))
""")


def test_four_threads_at_once_on_the_workqueue_layer_do_not_abort_and_equal_the_loop():
    env = dict(os.environ, NUMBA_THREADING_LAYER="workqueue")
    proc = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    layer, n, worst, n_prange, n_threads = proc.stdout.split()
    assert layer == "workqueue"
    assert int(n) == 4 * 6
    assert float(worst) <= 1e-12
    # both paths ran: the lock holder's prange region, and the others' thread chunks meanwhile
    assert int(n_prange) >= 1 and int(n_threads) >= 1, proc.stdout


def _inputs(B):
    frame, traj = eskf.LocalFrame(), eskf.FigureEightTrajectory()
    rec = eskf.simulate_imu(traj, frame, 100.0, 0.2)
    rng = np.random.default_rng(5)
    W = rec.omega_m[None] + 0.01 * rng.standard_normal((B, rec.t.size, 3))
    A = rec.accel_m[None] + 0.1 * rng.standard_normal((B, rec.t.size, 3))
    return eskf.Propagator(frame, NOISE), eskf.StateBatch.repeat(traj.state_at(0.0), B), rec.t, W, A


def _spy(monkeypatch):
    ran = []
    dispatch = batch._dispatch

    def spy(*a, **k):
        ran.append(dispatch(*a, **k))
        return ran[-1]

    monkeypatch.setattr(batch, "_dispatch", spy)
    return ran


def test_auto_takes_prange_when_free_and_thread_chunks_while_another_thread_holds_it(monkeypatch):
    prop, states, t, W, A = _inputs(16)
    ran = _spy(monkeypatch)
    free = propagate_batch(prop, states, P0, t, W, A, workers=2)
    with batch._PRANGE_LOCK:  # as if another thread were inside its prange call
        busy = propagate_batch(prop, states, P0, t, W, A, workers=2)
    small = propagate_batch(prop, states.take(slice(0, 3)), P0, t, W[:3], A[:3], workers=2)
    assert ran == ["prange", "threads", "threads"]  # 3 runs on 2 threads: too few for a region
    np.testing.assert_array_equal(free.state.packed(), busy.state.packed())
    np.testing.assert_array_equal(free.P, busy.P)
    np.testing.assert_array_equal(small.P, free.P[:3])


def test_auto_avoids_prange_in_a_fork_child_of_an_openmp_process(monkeypatch):
    class FakeParallel:
        _is_initialized = True
        _threading_layer = "omp"

    monkeypatch.setitem(sys.modules, "numba.np.ufunc.parallel", FakeParallel)
    monkeypatch.setattr(batch, "_prange_forbidden", False)
    monkeypatch.setattr(batch, "_PRANGE_LOCK", batch._PRANGE_LOCK)
    batch._after_fork_in_child()
    assert batch._prange_forbidden
    prop, states, t, W, A = _inputs(16)
    ran = _spy(monkeypatch)
    propagate_batch(prop, states, P0, t, W, A, workers=2)
    assert ran == ["threads"]
    FakeParallel._threading_layer = "workqueue"  # fork-safe layers keep prange
    monkeypatch.setattr(batch, "_prange_forbidden", False)
    batch._after_fork_in_child()
    assert not batch._prange_forbidden


def test_unknown_mode_is_refused():
    prop, states, t, W, A = _inputs(2)
    with pytest.raises(ValueError, match="'auto', 'threads' or 'prange'"):
        propagate_batch(prop, states, P0, t, W, A, mode="fast")

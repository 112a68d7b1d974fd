"""The simulated VIO loop of scripts/vio_sim.py: consistency and accuracy over 60 s, and the CLI.

Measured (3 runs × 60 s, seeds 0, 1, 2; 1199 frames per run, 200 Hz IMU in bursts of 1–8,
20 Hz relative pose + absolute position of the new clone, window of 10 clones):
position RMSE 0.0231 m (max 0.056 m), attitude RMSE 0.262° (max 0.79°),
ANEES 13.35 (15-dof IMU error; 99 % band of the 3-run mean [8.10, 24.39]),
pose ANEES 5.21 (6-dof; band [2.09, 12.39]),
NIS relative pose 6.03 (6 dof, n = 3594; band [5.85, 6.15]),
NIS position 2.97 (3 dof, n = 3597; band [2.90, 3.11]).
"""

from __future__ import annotations

import importlib.util
import json
import pathlib
import sys

import numpy as np
import pytest

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "scripts" / "vio_sim.py"


@pytest.fixture(scope="module")
def vio():
    spec = importlib.util.spec_from_file_location("vio_sim", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["vio_sim"] = mod  # dataclasses resolve annotations through sys.modules
    try:
        spec.loader.exec_module(mod)
        yield mod
    finally:
        sys.modules.pop("vio_sim", None)


@pytest.fixture(scope="module")
def summary(vio):
    runs = [vio.run_vio(seed, vio.VioConfig(duration=60.0)) for seed in (0, 1, 2)]
    return vio.summarize(runs), runs


@pytest.mark.slow
def test_vio_loop_is_consistent_over_60_s(summary):
    s, runs = summary
    assert s["runs"] == 3 and s["frames_per_run"] == 1199
    # average NEES inside the 99 % chi-square band of the 3-run mean
    lo, hi = s["nees"]["band99"]
    assert lo == pytest.approx(8.10, abs=0.01) and hi == pytest.approx(24.39, abs=0.01)
    assert lo <= s["nees"]["average"] <= hi
    assert s["nees"]["fraction_of_frames_inside"] > 0.9
    lo, hi = s["nees_pose"]["band99"]
    assert lo <= s["nees_pose"]["average"] <= hi
    # innovations of a consistent filter are white: the tight band of the mean over all updates
    for kind, dof in (("relative_pose", 6), ("position", 3)):
        v = s["nis"][kind]
        assert v["dof"] == dof and v["count"] > 3500
        assert v["band99"][0] <= v["average"] <= v["band99"][1], (kind, v)


@pytest.mark.slow
def test_vio_loop_error_is_bounded(summary):
    s, runs = summary
    assert s["pos_rmse_m"] < 0.04
    assert s["pos_err_max_m"] < 0.15
    assert s["att_rmse_deg"] < 0.5
    assert s["att_err_max_deg"] < 2.0
    for r in runs:
        # no drift: the last 10 s are as accurate as the whole run
        late = np.sqrt(np.mean(np.sum(r.pos_err[-200:] ** 2, axis=1)))
        assert late < 0.05
        c = r.counters
        assert c["clones_added"] == 1199 and c["marginalized"] == 1189
        assert c["gated"] == 0 and c["short_stencil"] == 0 and c["extrapolations"] == 0
        assert c["out_of_order"] == 0 and c["duplicates"] == 0


def test_cli_json_smoke(vio, capsys):
    assert vio.main(["--duration", "1.5", "--runs", "2", "--seed", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["runs"] == 2 and out["seeds"] == [4, 5]
    assert out["frames_per_run"] == 29
    assert out["pos_rmse_m"] < 0.1


def test_cli_text_and_rerun(vio, capsys, tmp_path):
    pytest.importorskip("rerun")
    pytest.importorskip("eskf.viz.rerun_logger")
    rrd = tmp_path / "vio.rrd"
    assert vio.main(["--duration", "1", "--runs", "1", "--rrd", str(rrd)]) == 0
    text = capsys.readouterr().out
    assert "position RMSE" in text and "NIS relative_pose" in text
    assert rrd.exists() and rrd.stat().st_size > 1000

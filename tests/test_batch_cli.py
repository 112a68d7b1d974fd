"""``eskf batch``: a manifest run on a LocalCluster of 2 (thread) workers gives, per run, the
outputs of ``eskf propagate`` alone; a bad entry is a summary row and exit 2; a rerun skips
completed runs; invalid manifests are refused with the line and key."""

from __future__ import annotations

import csv
import zipfile
from pathlib import Path

import pytest

from eskf.cli import main

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "sim_figure8.yaml"


@pytest.fixture(scope="module")
def sims(tmp_path_factory):
    base = tmp_path_factory.mktemp("batch")
    dirs = []
    for seed in (1, 2):
        d = base / f"sim{seed}"
        assert main(["simulate", "--config", str(CONFIG), "--duration", "2", "--seed", str(seed), "--out", str(d),
                     "--quiet"]) == 0
        dirs.append(d)
    d = base / "static"
    assert main(["simulate", "--config", str(CONFIG), "--trajectory", "static", "--duration", "2", "--out", str(d),
                 "--quiet"]) == 0
    dirs.append(d)
    return base, dirs


def _npz_members(path):
    with zipfile.ZipFile(path) as z:
        return {n: z.read(n) for n in sorted(z.namelist())}


def _manifest(base, dirs, bad=True):
    lines = ["defaults:", f"  config: {CONFIG}", "  to: '+1.5'", "runs:"]
    for i, d in enumerate(dirs[:2]):
        lines += [f"  - name: run{i}", f"    imu: {d / 'imu0.csv'}", f"    init: {d / 'groundtruth.csv'}",
                  f"    truth: {d / 'groundtruth.csv'}"]
    lines += ["  - name: static_csv", f"    imu: {dirs[2] / 'imu0.csv'}", "    init_static: 0.5",
              "    format: csv", "    covariance_kind: diag"]
    if bad:  # the config file is an IMU file: a bad input, reported in the summary
        lines += ["  - name: bad", f"    imu: {dirs[1] / 'imu0.csv'}", f"    config: {dirs[1] / 'imu0.csv'}"]
    m = base / ("manifest_bad.yaml" if bad else "manifest.yaml")
    m.write_text("\n".join(lines) + "\n")
    return m


def test_batch_matches_single_runs_and_reports_the_bad_entry(sims, tmp_path, capsys):
    base, dirs = sims
    manifest = _manifest(base, dirs)
    out = tmp_path / "out"
    code = main(["batch", str(manifest), "--out-dir", str(out), "--workers", "2", "--threads", "-q"])
    err = capsys.readouterr().err
    assert code == 2, err
    rows = {r["name"]: r for r in csv.DictReader(open(out / "summary.csv"))}
    assert [rows[n]["status"] for n in ("run0", "run1", "static_csv", "bad")] == ["ok", "ok", "ok", "failed"]
    assert "bad:" in err and rows["bad"]["message"]
    assert not (out / "bad.tum").exists() and not (out / "bad_cov.npz").exists()
    assert float(rows["run0"]["span_s"]) == pytest.approx(1.5)
    assert int(rows["run0"]["samples"]) > 100 and rows["run0"]["error_vs_truth_m"] != ""
    assert rows["static_csv"]["error_vs_truth_m"] == ""
    # each output equals the single command's (the trajectory byte for byte, the npz member by member)
    single = tmp_path / "single"
    single.mkdir()
    for i, d in enumerate(dirs[:2]):
        t, c = single / f"run{i}.tum", single / f"run{i}_cov.npz"
        assert main(["propagate", str(d / "imu0.csv"), "--config", str(CONFIG), "--to", "+1.5",
                     "--init", str(d / "groundtruth.csv"), "--truth", str(d / "groundtruth.csv"),
                     "--out", str(t), "--covariance", str(c), "-q"]) == 0
        assert (out / f"run{i}.tum").read_bytes() == t.read_bytes()
        assert _npz_members(out / f"run{i}_cov.npz") == _npz_members(c)
    t, c = single / "s.csv", single / "s_cov.npz"
    assert main(["propagate", str(dirs[2] / "imu0.csv"), "--config", str(CONFIG), "--to", "+1.5", "--init-static",
                 "0.5", "--format", "csv", "--covariance-kind", "diag", "--out", str(t), "--covariance", str(c),
                 "-q"]) == 0
    assert (out / "static_csv.csv").read_bytes() == t.read_bytes()
    assert _npz_members(out / "static_csv_cov.npz") == _npz_members(c)
    # a rerun skips what is complete and retries the failed entry
    before = (out / "run0.tum").stat().st_mtime_ns
    code = main(["batch", str(manifest), "--out-dir", str(out), "--workers", "1", "--threads", "-q"])
    assert code == 2
    rows2 = {r["name"]: r for r in csv.DictReader(open(out / "summary.csv"))}
    assert rows2["run0"]["status"] == "skipped" and rows2["run0"]["samples"] == rows["run0"]["samples"]
    assert rows2["bad"]["status"] == "failed"
    assert (out / "run0.tum").stat().st_mtime_ns == before


def test_all_ok_exits_0(sims, tmp_path, capsys):
    base, dirs = sims
    manifest = _manifest(base, [dirs[0], dirs[0], dirs[2]], bad=False)
    code = main(["batch", str(manifest), "--out-dir", str(tmp_path / "o"), "--workers", "2", "--threads", "-q"])
    assert code == 0, capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("runs:\n  - name: a\n    imu: IMU\n    config: CFG\n    speed: 3\n", "line 5: unknown key 'speed'"),
        ("runs:\n  - name: a\n    imu: IMU\n    config: CFG\n  - name: a\n    imu: IMU\n    config: CFG\n",
         "line 5: duplicate name 'a'"),
        ("runs:\n  - name: a\n    imu: nope.csv\n    config: CFG\n", "line 3: key 'imu': file not found"),
        ("runs:\n  - name: a\n    imu: IMU\n    config: CFG\n    out: x.tum\n", "line 5: key 'out' is set by eskf batch"),
        ("defaults:\n  config: CFG\n  colour: red\nruns:\n  - name: a\n    imu: IMU\n", "line 3: unknown key 'colour'"),
        ("runs: [\n", "invalid YAML"),
    ],
)
def test_invalid_manifest_exit_2_names_line_and_key(sims, tmp_path, capsys, text, expect):
    base, dirs = sims
    m = tmp_path / "m.yaml"
    m.write_text(text.replace("IMU", str(dirs[0] / "imu0.csv")).replace("CFG", str(CONFIG)))
    code = main(["batch", str(m), "--out-dir", str(tmp_path / "o"), "--threads", "-q"])
    err = capsys.readouterr().err
    assert code == 2
    assert expect in err and str(m) in err, err
    assert not (tmp_path / "o").exists()


def test_manifest_keys_cover_every_propagate_option():
    """Each option of `eskf propagate` is a manifest key (or set by eskf batch itself)."""
    import argparse

    from eskf import cli
    from eskf.cli import batch as cli_batch

    sub = next(a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    dests = {a.dest for a in sub.choices["propagate"]._actions if a.dest not in ("help", "func", "_parser")}
    covered = {d for d, _ in cli_batch._KEYS.values()}
    forbidden = {"out", "covariance", "rrd", "spawn", "quiet", "debug"}
    assert dests - covered - forbidden == set()

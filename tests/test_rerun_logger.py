"""Tests of the rerun adapter: write recordings headless, read them back, compare values."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rerun")
pa = pytest.importorskip("pyarrow")
from scipy.spatial.transform import Rotation  # noqa: E402

from eskf.viz import rerun_logger as rl  # noqa: E402

T0_NS = 1_403_636_579_763_555_584  # EuRoC-like stamp; with the odd offsets below not a float64
F32 = dict(rtol=2e-6, atol=1e-6)  # rerun stores 3D data as float32
# the plots: float64 results rounded once to float32 (relative error <= 2**-24)
F32_ROUND = dict(rtol=6e-8, atol=0.0)


# --------------------------------------------------------------------------------------------
# reading a recording back
# --------------------------------------------------------------------------------------------


def _values(col) -> list[np.ndarray]:
    """One numpy array per row of a list<...> arrow column (fixed-size lists become rows)."""
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    rows = []
    for i in range(len(col)):
        item = col[i].values
        if pa.types.is_fixed_size_list(item.type):
            k = item.type.list_size
            rows.append(np.asarray(item.flatten().to_numpy(zero_copy_only=False)).reshape(-1, k))
        elif pa.types.is_list(item.type):  # LineStrips3D: list<list<fixed_size_list>>
            strips = []
            for j in range(len(item)):
                pts = item[j].values
                strips.append(np.asarray(pts.flatten().to_numpy()).reshape(-1, 3))
            rows.append(strips)
        else:
            rows.append(np.asarray(item.to_numpy(zero_copy_only=False)))
    return rows


def _struct_rows(col) -> tuple[list[str], np.ndarray]:
    """A list<struct> column with one struct per row: field names and the rows (R, k)."""
    col = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    flat = col.flatten()
    assert len(flat) == len(col), "one struct per row"
    names = [flat.type.field(j).name for j in range(flat.type.num_fields)]
    rows = np.stack([flat.field(j).to_numpy(zero_copy_only=False) for j in range(len(names))], 1)
    return names, rows


def read_rrd(path) -> dict[str, dict]:
    """``{entity: {"t": int64 (R,), "cols": {column: [row values]}, "static": {column: value}}}``.

    Temporal rows are merged over chunks and sorted by ``imu_time``. The plot components
    (``eskf.State:*``, ``eskf.Error:*``: one float32 struct per row) are also keys of their
    own: ``{"t", "cols": {"values": [row (k,)]}, "fields": names, "entity": path}``.
    """
    from rerun.chunk import RrdReader

    out: dict[str, dict] = {}
    for ch in RrdReader(str(path)).stream():
        rb = ch.to_record_batch()
        entity = ch.entity_path.lstrip("/")
        ent = out.setdefault(entity, {"t": [], "static": {}, "cols": {}})
        names = [n for n in rb.schema.names if n != "rerun.controls.RowId"]
        if "imu_time" in names:
            t = rb.column("imu_time").cast(pa.int64()).to_numpy()
            for n in names:
                if n in ("imu_time", "log_time", "log_tick"):
                    continue
                if n.startswith(("eskf.State:", "eskf.Error:")):
                    fields, rows = _struct_rows(rb.column(n))
                    comp = out.setdefault(n, {"t": [], "cols": {"values": []}, "entity": entity})
                    assert comp.setdefault("fields", fields) == fields
                    comp["t"].append(t)
                    comp["cols"]["values"].extend(rows)
                    continue
                ent["cols"].setdefault(n, []).extend(_values(rb.column(n)))
            ent["t"].append(t)
        else:
            for n in names:
                ent["static"][n] = _values(rb.column(n))[-1]
    for ent in out.values():
        if ent["t"]:
            t = np.concatenate(ent["t"])
            order = np.argsort(t, kind="stable")
            ent["t"] = t[order]
            for n, rows in ent["cols"].items():
                assert len(rows) == len(t), n
                ent["cols"][n] = [rows[i] for i in order]
        else:
            ent["t"] = np.zeros(0, np.int64)
    return out


def stacked(ent: dict, col: str) -> np.ndarray:
    """Rows of a column stacked into (R, k) (each row must hold one instance)."""
    return np.stack([np.asarray(r).reshape(-1) for r in ent["cols"][col]])


# --------------------------------------------------------------------------------------------
# test data
# --------------------------------------------------------------------------------------------


def random_spd(rng, n, scale):
    A = rng.standard_normal((n, n))
    return scale * (A @ A.T + 0.1 * np.eye(n))


def make_run(n=40, seed=0, full=True):
    rng = np.random.default_rng(seed)
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * 5_000_003 + 1
    q = Rotation.random(n, random_state=seed).as_quat()  # JPL q_IG numbers (= Hamilton R_GI)
    p = rng.standard_normal((n, 3)) * 5.0
    v = rng.standard_normal((n, 3))
    bg = 1e-3 * rng.standard_normal((n, 3))
    ba = 1e-2 * rng.standard_normal((n, 3))
    P = np.stack([random_spd(rng, 15, 1e-3 * (1 + k)) for k in range(n)])
    assert np.abs(P[:, 12, 13]).min() > 0  # a genuinely non-diagonal P_pp
    return dict(t_ns=t_ns, q=q, p=p, v=v, bg=bg, ba=ba, P=P if full else None)


def check_band(ent, value, var, scale=1.0):
    """Rows ``[c, c + 3σ, c - 3σ]`` (or ``[+3σ, -3σ]`` without a value), float32 of the float64
    results; with ``var`` None the bounds must be NaN."""
    rows = stacked(ent, "values")
    assert rows.dtype == np.float32
    k = 0
    if value is not None:
        assert ent["fields"] == ["x", "y", "z", "x_hi", "y_hi", "z_hi", "x_lo", "y_lo", "z_lo"]
        np.testing.assert_allclose(rows[:, 0:3], scale * value, **F32_ROUND)
        k = 3
    else:
        assert ent["fields"] == ["x_hi", "y_hi", "z_hi", "x_lo", "y_lo", "z_lo"]
    if var is None:
        assert np.isnan(rows[:, k:]).all()
        return
    s3 = 3.0 * scale * np.sqrt(var)
    center = 0.0 if value is None else scale * value
    np.testing.assert_allclose(rows[:, k : k + 3], center + s3, **F32_ROUND)
    np.testing.assert_allclose(rows[:, k + 3 : k + 6], center - s3, **F32_ROUND)


def assert_ellipsoids_reproduce(half, quat, P_pp):
    R = Rotation.from_quat(quat).as_matrix()
    rec = R @ (((half / 3.0) ** 2)[:, :, None] * np.swapaxes(R, 1, 2))
    scale = np.linalg.norm(P_pp, axis=(1, 2))[:, None, None]
    np.testing.assert_allclose(rec / scale, P_pp / scale, atol=2e-6)


# --------------------------------------------------------------------------------------------
# tests
# --------------------------------------------------------------------------------------------


def test_import_eskf_does_not_import_rerun():
    code = (
        "import sys, eskf, eskf.viz, eskf.viz.rerun_logger; "
        "assert 'rerun' not in sys.modules, 'rerun imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    subprocess.run(
        [sys.executable, "-c", "import eskf, sys; assert 'rerun' not in sys.modules"], check=True
    )


def test_covariance_ellipsoids_rotation_right_handed():
    rng = np.random.default_rng(3)
    P = np.stack([random_spd(rng, 3, 0.5) for _ in range(20)])
    # an eigenvector basis that numpy returns with det -1 must be made a rotation
    P[0] = np.diag([1.0, 4.0, 9.0])[[0, 2, 1]][:, [0, 2, 1]]
    P[1] = 2.0 * np.eye(3)  # isotropic: any rotation is fine
    half, quat = rl.covariance_ellipsoids(P)
    R = Rotation.from_quat(quat).as_matrix()
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sort(half, 1), np.sort(3 * np.sqrt(np.linalg.eigvalsh(P)), 1))
    rec = R @ (((half / 3.0) ** 2)[:, :, None] * np.swapaxes(R, 1, 2))
    np.testing.assert_allclose(rec, P, rtol=1e-10, atol=1e-12)
    # a single (3, 3) matrix; round-off negative eigenvalue clipped; NaN input flagged
    h1, q1 = rl.covariance_ellipsoids(np.diag([4.0, -1e-18, 1.0]))
    assert h1.shape == (3,) and q1.shape == (4,)
    np.testing.assert_allclose(np.sort(h1), [0.0, 3.0, 6.0])
    hn, qn = rl.covariance_ellipsoids(np.full((1, 3, 3), np.nan))
    assert np.isnan(hn).all() and np.allclose(qn, [0, 0, 0, 1])


def test_matrix_to_quaternion_matches_scipy():
    # the ellipsoids' quaternions: every branch of Shepperd's method (w, x, y or z largest),
    # rotations by ~180 degrees (trace near -1) and the identity, against scipy up to the sign
    rng = np.random.default_rng(21)
    R = Rotation.random(400, random_state=21)
    axes = rng.standard_normal((40, 3))
    near_pi = Rotation.from_rotvec(axes / np.linalg.norm(axes, axis=1, keepdims=True)
                                   * (np.pi - 10.0 ** rng.uniform(-12, -2, (40, 1))))  # fmt: skip
    special = Rotation.from_rotvec([[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi], [0, 0, 0]])
    rots = Rotation.concatenate([R, near_pi, special])
    got = rl._matrix_to_quat_xyzw(rots.as_matrix())
    want = rots.as_quat()
    want *= np.sign(np.sum(got * want, axis=1))[:, None]
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert (got[:, 3] >= 0).all()
    np.testing.assert_allclose(Rotation.from_quat(got).as_matrix(), rots.as_matrix(), atol=1e-12)
    k = np.argmax(np.abs(want), axis=1)
    assert set(k.tolist()) == {0, 1, 2, 3}  # all four branches taken


def test_log_trajectory_roundtrip_full_covariance(tmp_path):
    d = make_run()
    path = tmp_path / "run.rrd"
    rl.log_trajectory(
        path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], d["P"], chunk_points=16
    )
    rec = read_rrd(path)
    diag = np.einsum("nii->ni", d["P"])

    pose = rec[rl.EST_POSE]
    np.testing.assert_array_equal(pose["t"], d["t_ns"])  # exact nanoseconds
    assert pose["t"][0] == T0_NS + 1
    np.testing.assert_allclose(stacked(pose, "Transform3D:translation"), d["p"], **F32)
    # the JPL q_IG numbers unchanged = Hamilton body-to-world xyzw
    np.testing.assert_allclose(stacked(pose, "Transform3D:quaternion"), d["q"], **F32)
    assert "TransformAxes3D:axis_length" in pose["static"]

    for entity, value, sl in (
        (rl.PLOT_VELOCITY, d["v"], slice(6, 9)),
        (rl.PLOT_GYRO_BIAS, d["bg"], slice(3, 6)),
        (rl.PLOT_ACCEL_BIAS, d["ba"], slice(9, 12)),
    ):
        np.testing.assert_array_equal(rec[entity]["t"], d["t_ns"])
        assert rec[entity]["entity"] == rl.PLOT_STATE
        check_band(rec[entity], value, diag[:, sl])
    check_band(rec[rl.PLOT_ATTITUDE_SIGMA], None, diag[:, 0:3], scale=180 / np.pi)
    # rounded once: exactly the float32 of the float64 results (the same float64 operations)
    rows = stacked(rec[rl.PLOT_VELOCITY], "values")
    s3 = np.sqrt(diag[:, 6:9]) * 3.0
    want = np.concatenate([d["v"], d["v"] + s3, d["v"] - s3], axis=1).astype(np.float32)
    np.testing.assert_array_equal(rows, want)

    cov = rec[rl.EST_COV]
    np.testing.assert_array_equal(cov["t"], d["t_ns"])
    half = stacked(cov, "Ellipsoids3D:half_sizes")
    quat = stacked(cov, "Ellipsoids3D:quaternions")
    P_pp = d["P"][:, 12:15, 12:15]
    np.testing.assert_allclose(
        np.sort(half, 1), 3 * np.sqrt(np.linalg.eigvalsh(P_pp)), rtol=2e-6, atol=1e-9
    )
    assert_ellipsoids_reproduce(half, quat, P_pp)
    np.testing.assert_allclose(stacked(cov, "Ellipsoids3D:centers"), d["p"], **F32)

    # growing path in chunks of 16 points: the last strip of each chunk, joined, is the path
    chunks = sorted(e for e in rec if e.startswith(rl.EST_PATH + "/"))
    assert len(chunks) == 3  # 40 points, chunks share end points: 16 + 15 + 9
    pts = [rec[chunks[0]]["cols"]["LineStrips3D:strips"][-1][0]]
    pts += [rec[c]["cols"]["LineStrips3D:strips"][-1][0][1:] for c in chunks[1:]]
    np.testing.assert_allclose(np.concatenate(pts), d["p"], **F32)
    first = rec[chunks[0]]
    assert first["t"][0] == d["t_ns"][1]  # a strip needs two points
    for t, strip in zip(first["t"], first["cols"]["LineStrips3D:strips"], strict=True):
        k = int(np.flatnonzero(d["t_ns"] == t)[0])
        np.testing.assert_allclose(strip[0], d["p"][: k + 1], **F32)  # path up to time t

    assert rl.TRUTH_POSE not in rec and rl.PLOT_ERR_POSITION not in rec
    from rerun.chunk import RrdReader

    assert len(RrdReader(str(path)).blueprints()) == 1  # layout sent with the recording


def test_log_trajectory_diagonal_only_axis_aligned(tmp_path):
    d = make_run(n=25, seed=1)
    diag = np.einsum("nii->ni", d["P"])
    path = tmp_path / "diag.rrd"
    rl.log_trajectory(path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], P_diag=diag)
    rec = read_rrd(path)
    cov = rec[rl.EST_COV]
    np.testing.assert_allclose(
        stacked(cov, "Ellipsoids3D:half_sizes"), 3 * np.sqrt(diag[:, 12:15]), **F32
    )
    np.testing.assert_allclose(
        stacked(cov, "Ellipsoids3D:quaternions"), np.tile([0, 0, 0, 1.0], (25, 1))
    )
    check_band(rec[rl.PLOT_VELOCITY], d["v"], diag[:, 6:9])
    # the same through the positional P argument with shape (N, 15)
    path2 = tmp_path / "diag2.rrd"
    rl.log_trajectory(path2, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], diag)
    check_band(read_rrd(path2)[rl.PLOT_GYRO_BIAS], d["bg"], diag[:, 3:6])


def test_log_trajectory_decimates_geometry_keeps_series(tmp_path):
    n = 3000
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * 5_000_000
    s = np.arange(n) * 0.005
    p = np.stack([np.cos(s), np.sin(s), 0.01 * s], 1)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    z = np.zeros((n, 3))
    diag = np.full((n, 15), 1e-4)
    path = tmp_path / "dec.rrd"
    rl.log_trajectory(path, t_ns, q, p, z, z, z, diag, max_geometry_points=100)
    rec = read_rrd(path)
    assert n <= rl.DEFAULT_FULL_RATE_POSES
    assert len(rec[rl.EST_POSE]["t"]) == n  # pose complete (a short run: every pose)
    assert len(rec[rl.PLOT_VELOCITY]["t"]) == n  # series complete
    cov_t = rec[rl.EST_COV]["t"]
    assert len(cov_t) == 100 and cov_t[0] == t_ns[0] and cov_t[-1] == t_ns[-1]
    chunks = [e for e in rec if e.startswith(rl.EST_PATH + "/")]
    last = max(len(rec[c]["cols"]["LineStrips3D:strips"][-1][0]) for c in chunks)
    assert last == 100
    # the decimated path lies on the trajectory, first and last sample included
    strip = rec[chunks[0]]["cols"]["LineStrips3D:strips"][-1][0]
    np.testing.assert_allclose(strip[0], p[0], **F32)
    np.testing.assert_allclose(strip[-1], p[-1], **F32)


def chunk_rows(path, entity) -> list[int]:
    """Rows of each temporal chunk of ``entity`` in the file, in file order."""
    from rerun.chunk import RrdReader

    return [
        ch.to_record_batch().num_rows
        for ch in RrdReader(str(path)).stream()
        if ch.entity_path.lstrip("/") == entity and "imu_time" in ch.to_record_batch().schema.names
    ]


def _set_chunk_rows(monkeypatch, n: int) -> None:
    """The block size of the logger's row blocks and of its numpy passes (one constant, used by
    the arrow builders and the geometry of eskf.viz)."""
    from eskf.viz import _arrow, _geometry

    monkeypatch.setattr(_arrow, "_CHUNK_ROWS", n)
    monkeypatch.setattr(_geometry, "_CHUNK_ROWS", n)


def test_log_trajectory_in_row_blocks(tmp_path, monkeypatch):
    # full-rate series go out in blocks of _CHUNK_ROWS rows (one chunk each); with blocks of 7,
    # 40 samples make 6 chunks per entity and the rows read back joined are the same
    _set_chunk_rows(monkeypatch, 7)
    d = make_run(n=40, seed=4)
    truth = {"t_ns": d["t_ns"], "q_IG": d["q"], "p_G": d["p"] + [0.0, 0.5, 0.0], "v_G": d["v"]}
    path = tmp_path / "blocks.rrd"
    rl.log_trajectory(
        path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], d["P"], truth=truth
    )
    rec = read_rrd(path)
    diag = np.einsum("nii->ni", d["P"])
    for entity in (rl.EST_POSE, rl.TRUTH_POSE, rl.PLOT_STATE, rl.PLOT_ERROR):
        assert chunk_rows(path, entity) == [7, 7, 7, 7, 7, 5], entity
        np.testing.assert_array_equal(rec[entity]["t"], d["t_ns"])  # exact, in order
    for comp in (rl.PLOT_VELOCITY, rl.PLOT_ATTITUDE_SIGMA, rl.PLOT_ERR_POSITION):
        np.testing.assert_array_equal(rec[comp]["t"], d["t_ns"])
    np.testing.assert_allclose(stacked(rec[rl.EST_POSE], "Transform3D:translation"), d["p"], **F32)
    np.testing.assert_allclose(stacked(rec[rl.EST_POSE], "Transform3D:quaternion"), d["q"], **F32)
    check_band(rec[rl.PLOT_VELOCITY], d["v"], diag[:, 6:9])
    check_band(rec[rl.PLOT_GYRO_BIAS], d["bg"], diag[:, 3:6])
    check_band(rec[rl.PLOT_ACCEL_BIAS], d["ba"], diag[:, 9:12])
    check_band(rec[rl.PLOT_ATTITUDE_SIGMA], None, diag[:, 0:3], scale=180 / np.pi)
    check_band(rec[rl.PLOT_ERR_POSITION], np.tile([0.0, 0.5, 0.0], (40, 1)), diag[:, 12:15])
    check_band(rec[rl.PLOT_ERR_VELOCITY], np.zeros((40, 3)), diag[:, 6:9])
    ea = stacked(rec[rl.PLOT_ERR_ATTITUDE], "values")
    np.testing.assert_allclose(ea[:, :3], 0.0, atol=1e-12)
    np.testing.assert_allclose(ea[:, 3:6], 3 * np.degrees(np.sqrt(diag[:, 0:3])), rtol=1e-7)


def test_attitude_error_and_slerp_in_blocks(monkeypatch):
    # long inputs are processed in blocks of _CHUNK_ROWS: same results as scipy
    _set_chunk_rows(monkeypatch, 7)
    q_est = Rotation.random(40, random_state=11).as_quat()
    q_true = (Rotation.from_quat(q_est) * Rotation.from_rotvec(0.3 * np.ones((40, 3)))).as_quat()
    q_true[::3] *= -1.0  # the same rotations
    want = (Rotation.from_quat(q_est).inv() * Rotation.from_quat(q_true)).as_rotvec()
    np.testing.assert_allclose(rl._attitude_error(q_est, q_true), want, atol=1e-12)
    # slerp in blocks: scipy's Slerp at 40 points between 5 keys (up to the sign of q)
    from scipy.spatial.transform import Slerp

    xp = np.array([0.0, 1.0, 2.5, 3.0, 4.0])
    keys = Rotation.random(5, random_state=12)
    x = np.linspace(0.0, 4.0, 40)
    got = rl._slerp(xp, keys.as_quat(), x)
    want = Slerp(xp, keys)(x).as_quat()
    np.testing.assert_allclose(got * np.sign(np.sum(got * want, 1))[:, None], want, atol=1e-12)


def test_stored_types_match_rerun_archetypes(tmp_path):
    # columns built directly as arrow arrays (stamps, path strips) must have exactly the types of
    # rerun's own converters: the viewer rejects others (e.g. float32 in Scalars:scalars); the
    # plots are custom components (float32 structs, one per row), plotted by component mapping
    import re

    import rerun as rr
    from rerun.chunk import RrdReader

    d = make_run(n=12, seed=6)
    path = tmp_path / "types.rrd"
    rl.log_trajectory(path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], d["P"])
    types = {}
    for ch in RrdReader(str(path)).stream():
        schema = ch.to_record_batch().schema
        entity = re.sub(r"/\d{4}$", "", ch.entity_path.lstrip("/"))  # path chunks: base entity
        for name in schema.names:
            types[(entity, name)] = schema.field(name).type

    def rerun_type(columns) -> pa.DataType:
        return next(iter(columns)).as_arrow_array().type

    strips = rerun_type(rr.LineStrips3D.columns(strips=[d["p"][:2], d["p"][:3]]))
    assert types[(rl.EST_PATH, "LineStrips3D:strips")] == strips
    f32 = pa.float32()
    value_struct = pa.struct([(f, f32) for f in ("x", "y", "z", "x_hi", "y_hi", "z_hi", "x_lo",
                                                 "y_lo", "z_lo")])  # fmt: skip
    for comp in (rl.PLOT_VELOCITY, rl.PLOT_GYRO_BIAS, rl.PLOT_ACCEL_BIAS):
        assert types[(rl.PLOT_STATE, comp)] == pa.list_(value_struct)
    sigma_struct = pa.struct([(f, f32) for f in ("x_hi", "y_hi", "z_hi", "x_lo", "y_lo", "z_lo")])
    assert types[(rl.PLOT_STATE, rl.PLOT_ATTITUDE_SIGMA)] == pa.list_(sigma_struct)
    assert not any(name.startswith("Scalars:") for _, name in types)
    for entity in (rl.EST_POSE, rl.PLOT_STATE, rl.EST_PATH, rl.EST_COV):
        assert types[(entity, "imu_time")] == pa.duration("ns")
    # columns of rerun's converters copied into arrow memory keep their types
    pose = rr.Transform3D.columns(translation=d["p"][:2], quaternion=d["q"][:2])
    for col in pose:
        name = col.component_descriptor().component
        assert types[(rl.EST_POSE, name)] == col.as_arrow_array().type, name
    ell = rr.Ellipsoids3D.columns(centers=d["p"][:2], half_sizes=d["p"][:2], quaternions=d["q"][:2])
    for col in ell:
        name = col.component_descriptor().component
        assert types[(rl.EST_COV, name)] == col.as_arrow_array().type, name


def mapping_source(m: dict) -> tuple[str, str]:
    """``(component, selector)`` of a stored component mapping with one source component.

    rerun 0.41-0.44 store ``{target, source_kind, source_component, selector}``; 0.45 on
    ``{target, sources: [{kind, source, selector}, ...]}`` (several sources can be combined).
    """
    from rerun.blueprint.encodings import ComponentSourceKind

    kind = int(ComponentSourceKind.SourceComponent.value)
    if "sources" in m:
        (src,) = m["sources"]  # one field of one component per series
        assert src["kind"] == kind, src
        return src["source"], src["selector"]
    assert m["source_kind"] == kind, m
    return m["source_component"], m["selector"]


def blueprint_series(path) -> dict[tuple[str, str], dict]:
    """``{(entity, view name): {(component, selector): series name}}`` of the recording's layout."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    (bp,) = reader.blueprints()
    names, maps, views = {}, {}, {}
    for ch in reader.stream(store=bp):
        rb = ch.to_record_batch()
        path_ = ch.entity_path
        cols = rb.schema.names
        if "VisualizerInstruction:component_map" in cols:
            (m,) = rb.column("VisualizerInstruction:component_map")[0].as_py()
            assert m["target"] == "Scalars:scalars"
            assert rb.column("VisualizerInstruction:visualizer_type")[0].as_py() == ["SeriesLines"]
            maps[path_] = mapping_source(m)
        if "SeriesLines:names" in cols:
            names[path_] = rb.column("SeriesLines:names")[0].as_py()[0]
        if "ViewBlueprint:display_name" in cols:
            views[path_.split("/")[2]] = rb.column("ViewBlueprint:display_name")[0].as_py()[0]
    out: dict[tuple[str, str], dict] = {}
    for path_, key in maps.items():
        view_id = path_.split("/")[2]
        entity = path_.split("/overrides/")[1].split("/visualizers/")[0]
        out.setdefault((entity, views[view_id]), {})[key] = names[path_]
    return out


@pytest.mark.parametrize("truth_v", [None, False, True])
def test_blueprint_plots_every_logged_series(tmp_path, truth_v):
    # the plots are seen only through the layout's component mappings: every field of every
    # logged plot component is one named series of one view, and no series reads a missing field
    d = make_run(n=12, seed=13)
    truth = None
    if truth_v is not None:
        truth = {"t_ns": d["t_ns"], "q_IG": d["q"], "p_G": d["p"] + 0.1}
        if truth_v:
            truth["v_G"] = d["v"]
    path = tmp_path / "bp.rrd"
    rl.log_trajectory(path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], d["P"],
                      truth=truth)  # fmt: skip
    rec = read_rrd(path)
    logged = {(rec[c]["entity"], c, "." + f) for c in rec if c.startswith("eskf.")
              for f in rec[c]["fields"]}  # fmt: skip
    series = blueprint_series(path)
    mapped = {(entity, *key) for (entity, _), view in series.items() for key in view}
    assert mapped == logged
    n_views = 4 + (0 if truth is None else 2 + bool(truth_v))
    assert len(series) == n_views  # one view per component
    for (entity, title), view in series.items():
        (comp,) = {c for c, _ in view}  # one component per view
        assert entity == rec[comp]["entity"]
        assert title.endswith("±3σ") or title == "attitude ±3σ [deg]", title
        assert len(set(view.values())) == len(view)  # distinct series names
    vel = series[(rl.PLOT_STATE, "velocity v_G [m/s] ±3σ")]
    assert vel[(rl.PLOT_VELOCITY, ".x")] == "v_x"
    assert vel[(rl.PLOT_VELOCITY, ".z_hi")] == "v_z +3σ"
    assert vel[(rl.PLOT_VELOCITY, ".y_lo")] == "v_y -3σ"


def test_negative_variance_gives_nan_bounds(tmp_path):
    d = make_run(n=10, seed=7)
    diag = np.einsum("nii->ni", d["P"])
    diag[3, 7] = -1e-9  # v_y variance of sample 3: NaN bounds, value kept
    diag[5, 12] = -1e-9  # p_x variance of sample 5: no ellipsoid at that sample
    path = tmp_path / "neg.rrd"
    rl.log_trajectory(path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], P_diag=diag)
    rec = read_rrd(path)
    rows = stacked(rec[rl.PLOT_VELOCITY], "values")
    np.testing.assert_array_equal(rows[:, :3], d["v"].astype(np.float32))
    assert np.isnan(rows[3, [4, 7]]).all() and np.isfinite(np.delete(rows, [4, 7], 1)[3]).all()
    assert np.isfinite(np.delete(rows, 3, 0)).all()
    np.testing.assert_array_equal(rec[rl.EST_COV]["t"], np.delete(d["t_ns"], 5))


def test_without_covariance_bounds_are_nan(tmp_path):
    # no P: the values are logged, their bounds are NaN (no line), no attitude σ at all; the
    # live logger does the same for samples logged without P
    d = make_run(n=9, seed=14, full=False)
    path = tmp_path / "nop.rrd"
    rl.log_trajectory(path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"])
    rec = read_rrd(path)
    check_band(rec[rl.PLOT_VELOCITY], d["v"], None)
    check_band(rec[rl.PLOT_ACCEL_BIAS], d["ba"], None)
    assert rl.PLOT_ATTITUDE_SIGMA not in rec
    assert len(rec[rl.EST_COV]["t"]) == 0  # only the static style: no ellipsoid
    live = tmp_path / "nop_live.rrd"
    with rl.RerunLogger(path=live, flush_every=4) as log:
        for k in range(9):
            log.log_state(d["t_ns"][k], d["q"][k], d["p"][k], d["v"][k], d["bg"][k], d["ba"][k])
    rec = read_rrd(live)
    check_band(rec[rl.PLOT_GYRO_BIAS], d["bg"], None)
    assert rl.PLOT_ATTITUDE_SIGMA not in rec


def test_inputs_can_change_after_log_states(tmp_path):
    # rerun encodes after send_columns returns: the logger must not hand it the caller's arrays
    d = make_run(n=30, seed=8)
    diag = np.einsum("nii->ni", d["P"])
    args = [d["t_ns"].copy(), d["q"].copy(), d["p"].copy(), d["v"].copy(), d["bg"].copy(),
            d["ba"].copy(), diag.copy()]  # fmt: skip
    path = tmp_path / "mutate.rrd"
    log = rl.RerunLogger(path=path)
    log.log_states(*args[:6], P_diag=args[6])
    for a in args:
        a[...] = 0
    log.close()
    rec = read_rrd(path)
    np.testing.assert_array_equal(rec[rl.EST_POSE]["t"], d["t_ns"])
    np.testing.assert_allclose(stacked(rec[rl.EST_POSE], "Transform3D:translation"), d["p"], **F32)
    check_band(rec[rl.PLOT_VELOCITY], d["v"], diag[:, 6:9])
    check_band(rec[rl.PLOT_GYRO_BIAS], d["bg"], diag[:, 3:6])


def test_pending_last_pose_is_a_copy(tmp_path):
    # with decimated poses the newest sample's pose is sent on close(): from a private copy
    d = make_run(n=30, seed=10, full=False)
    t, q, p = d["t_ns"].copy(), d["q"].copy(), d["p"].copy()
    path = tmp_path / "pending.rrd"
    log = rl.RerunLogger(path=path, full_rate_poses=0, pose_rate_hz=30.0)
    log.log_states(t, q, p, d["v"], d["bg"], d["ba"])
    idx = expected_pose_indices(d["t_ns"], 30.0, 0)
    assert 29 in idx and 28 not in idx  # the last pose is the pending one
    t[...] = 0
    q[...] = 0.5
    p[...] = 0.0
    log.close()
    pose = read_rrd(path)[rl.EST_POSE]
    np.testing.assert_array_equal(pose["t"], d["t_ns"][idx])
    np.testing.assert_allclose(stacked(pose, "Transform3D:translation"), d["p"][idx], **F32)
    np.testing.assert_allclose(stacked(pose, "Transform3D:quaternion"), d["q"][idx], **F32)


def test_log_trajectory_truth_errors(tmp_path):
    # truth at 400 Hz, half a sample off the estimate grid; linear motion and constant rate,
    # so that linear interpolation and slerp are exact
    n = 60
    t_est = T0_NS + np.arange(n, dtype=np.int64) * 5_000_000 + 7
    t_truth = T0_NS + np.arange(-2, 2 * n + 4, dtype=np.int64) * 2_500_000 + 1_250_003

    def p_true(t):
        s = (t - T0_NS) * 1e-9
        return np.stack([1.0 + 2.0 * s, -3.0 * s, 0.5 + 0.25 * s], 1)

    def v_true(t):
        return np.tile([2.0, -3.0, 0.25], (len(t), 1))

    def R_true(t):
        s = (t - T0_NS) * 1e-9
        axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
        return Rotation.from_rotvec(0.7 * s[:, None] * axis) * Rotation.from_rotvec([0.1, 0.2, -1])

    dtheta = np.array([0.01, -0.02, 0.015])  # JPL left error: q_true = exp_q(δθ) ⊗ q_est
    dp = np.array([0.1, -0.2, 0.3])
    dv = np.array([0.01, 0.02, -0.03])
    # Hamilton: R_true = R_est · Exp(δθ)  =>  R_est = R_true · Exp(-δθ)  (conventions.md §4)
    q_est = (R_true(t_est) * Rotation.from_rotvec(-dtheta)).as_quat()
    p_est = p_true(t_est) - dp
    v_est = v_true(t_est) - dv
    rng = np.random.default_rng(5)
    P = np.stack([random_spd(rng, 15, 1e-4) for _ in range(n)])
    z = np.zeros((n, 3))
    truth = {
        "t_ns": t_truth,
        "q_IG": R_true(t_truth).as_quat(),
        "p_G": p_true(t_truth),
        "v_G": v_true(t_truth),
    }
    path = tmp_path / "truth.rrd"
    rl.log_trajectory(path, t_est, q_est, p_est, v_est, z, z, P, truth=truth)
    rec = read_rrd(path)
    diag = np.einsum("nii->ni", P)

    tp = rec[rl.TRUTH_POSE]
    np.testing.assert_array_equal(tp["t"], t_truth)
    np.testing.assert_allclose(stacked(tp, "Transform3D:translation"), truth["p_G"], **F32)
    np.testing.assert_allclose(stacked(tp, "Transform3D:quaternion"), truth["q_IG"], **F32)
    assert any(e.startswith(rl.TRUTH_PATH + "/") for e in rec)

    ep = rec[rl.PLOT_ERR_POSITION]
    np.testing.assert_array_equal(ep["t"], t_est)  # every estimate is inside the truth span
    rows = stacked(ep, "values")
    np.testing.assert_allclose(rows[:, :3], np.tile(dp, (n, 1)), rtol=1e-7, atol=1e-12)
    s3 = 3 * np.sqrt(diag[:, 12:15])
    np.testing.assert_allclose(rows[:, 3:6], dp + s3, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(rows[:, 6:9], dp - s3, rtol=1e-7, atol=1e-12)

    ea = stacked(rec[rl.PLOT_ERR_ATTITUDE], "values")
    np.testing.assert_allclose(ea[:, :3], np.tile(np.degrees(dtheta), (n, 1)), atol=1e-7)
    np.testing.assert_allclose(
        ea[:, 3:6] - ea[:, :3], 3 * np.degrees(np.sqrt(diag[:, 0:3])), rtol=1e-6
    )
    ev = stacked(rec[rl.PLOT_ERR_VELOCITY], "values")
    np.testing.assert_allclose(ev[:, :3], np.tile(dv, (n, 1)), rtol=1e-7, atol=1e-12)

    # estimates outside the truth's span get no error row
    path2 = tmp_path / "short.rrd"
    short = {k: v[: n // 2] for k, v in truth.items()}
    rl.log_trajectory(path2, t_est, q_est, p_est, v_est, z, z, P, truth=short)
    t_err = read_rrd(path2)[rl.PLOT_ERR_POSITION]["t"]
    assert 0 < len(t_err) < n and t_err.max() <= short["t_ns"].max()


def test_live_logger_roundtrip(tmp_path):
    d = make_run(n=30, seed=2)
    P_aug = np.zeros((30, 27, 27))  # IMU block followed by two clones
    P_aug[:, :15, :15] = d["P"]
    P_aug[:, 15:, 15:] = np.eye(12)
    path = tmp_path / "live.rrd"
    with rl.RerunLogger(
        path=path, flush_every=7, geometry_period_s=0.0, with_truth=True, chunk_points=8
    ) as log:
        for k in range(20):  # explicit arrays, exact stamps
            log.log_state(d["t_ns"][k], d["q"][k], d["p"][k], d["v"][k], d["bg"][k], d["ba"][k],
                          P_aug[k])  # fmt: skip
            if k % 4 == 0:  # truth at the same stamp, shifted by 1 m in x
                log.log_truth(d["t_ns"][k], d["q"][k], d["p"][k] + [1.0, 0, 0])
        for k in range(20, 30):  # a NominalState-like object, t in seconds
            state = SimpleNamespace(
                q=d["q"][k], bg=d["bg"][k], v=d["v"][k], ba=d["ba"][k], p=d["p"][k], t=k * 0.005
            )
            log.log_state(state, P=d["P"][k])
        log.log_state(state, np.diag(d["P"][29]) * 2.0)  # (15,) diagonal as 2nd positional
    with pytest.raises(RuntimeError, match="closed"):
        log.log_state(state)
    log.close()  # idempotent

    rec = read_rrd(path)
    pose = rec[rl.EST_POSE]
    t_state = np.array([round(k * 0.005 * 1e9) for k in range(20, 30)] + [round(29 * 0.005 * 1e9)])
    order = np.argsort(np.concatenate([d["t_ns"][:20], t_state]), kind="stable")
    expected_t = np.concatenate([d["t_ns"][:20], t_state])[order]
    np.testing.assert_array_equal(pose["t"], expected_t)
    # the state-object samples have small stamps, so they sort first
    np.testing.assert_array_equal(pose["t"][-20:], d["t_ns"][:20])
    np.testing.assert_allclose(stacked(pose, "Transform3D:translation")[-20:], d["p"][:20], **F32)
    np.testing.assert_allclose(stacked(pose, "Transform3D:quaternion")[-20:], d["q"][:20], **F32)

    diag = np.einsum("nii->ni", d["P"])
    vel = rec[rl.PLOT_VELOCITY]
    rows = stacked(vel, "values")[-20:]
    np.testing.assert_allclose(rows[:, :3], d["v"][:20])
    np.testing.assert_allclose(rows[:, 3:6], d["v"][:20] + 3 * np.sqrt(diag[:20, 6:9]))

    cov = rec[rl.EST_COV]
    assert len(cov["t"]) == 31  # geometry_period_s=0: every sample
    half = stacked(cov, "Ellipsoids3D:half_sizes")[-20:]
    quat = stacked(cov, "Ellipsoids3D:quaternions")[-20:]
    assert_ellipsoids_reproduce(half, quat, d["P"][:20, 12:15, 12:15])

    err = rec[rl.PLOT_ERR_POSITION]
    np.testing.assert_array_equal(err["t"], d["t_ns"][0:20:4])
    rows = stacked(err, "values")
    np.testing.assert_allclose(rows[:, :3], np.tile([1.0, 0, 0], (5, 1)), atol=1e-12)
    np.testing.assert_allclose(
        rows[:, 3:6] - rows[:, :3], 3 * np.sqrt(diag[0:20:4, 12:15]), rtol=1e-6
    )
    ea = stacked(rec[rl.PLOT_ERR_ATTITUDE], "values")
    np.testing.assert_allclose(ea[:, :3], 0.0, atol=1e-6)
    np.testing.assert_array_equal(rec[rl.TRUTH_POSE]["t"], d["t_ns"][0:20:4])


def expected_pose_indices(t_ns, rate_hz, full_rate):
    """Reference of the pose rule: the first ``full_rate`` samples, then the first sample of
    each ``1 / rate_hz`` interval of the time line, and the last sample."""
    period = round(1e9 / rate_hz)
    bucket = t_ns // period
    keep = np.zeros(len(t_ns), bool)
    keep[:full_rate] = True
    keep[1:] |= bucket[1:] != bucket[:-1]
    keep[0] = keep[-1] = True
    return np.flatnonzero(keep)


def test_pose_decimation_batched(tmp_path):
    # 15 s at 200 Hz (odd stamps, not a float64); poses every sample for the first 100, then
    # 30 Hz of IMU time and the last sample; the series stay complete; truth likewise
    n = 3000
    d = make_run(n=n, seed=9, full=False)
    diag = np.full((n, 15), 1e-4) * (1 + np.arange(n))[:, None]
    t_truth = d["t_ns"] + 1_250_000
    truth = {"t_ns": t_truth, "q_IG": d["q"], "p_G": d["p"] + 0.5}
    path = tmp_path / "pose.rrd"
    rl.log_trajectory(path, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], diag,
                      truth=truth, pose_rate_hz=30.0, full_rate_poses=100)  # fmt: skip
    rec = read_rrd(path)
    idx = expected_pose_indices(d["t_ns"], 30.0, 100)
    assert 100 + 0.95 * (n - 100) / 200 * 30 < len(idx) < 100 + 1.05 * (n - 100) / 200 * 30 + 2
    pose = rec[rl.EST_POSE]
    np.testing.assert_array_equal(pose["t"], d["t_ns"][idx])  # exact ns, last sample included
    np.testing.assert_allclose(stacked(pose, "Transform3D:translation"), d["p"][idx], **F32)
    np.testing.assert_allclose(stacked(pose, "Transform3D:quaternion"), d["q"][idx], **F32)
    assert np.diff(pose["t"][100:]).max() <= round(1e9 / 30) + 5_000_003
    tidx = expected_pose_indices(t_truth, 30.0, 100)
    tp = rec[rl.TRUTH_POSE]
    np.testing.assert_array_equal(tp["t"], t_truth[tidx])
    np.testing.assert_allclose(stacked(tp, "Transform3D:translation"), d["p"][tidx] + 0.5, **F32)
    for entity in (rl.PLOT_VELOCITY, rl.PLOT_GYRO_BIAS, rl.PLOT_ACCEL_BIAS, rl.PLOT_ATTITUDE_SIGMA):
        np.testing.assert_array_equal(rec[entity]["t"], d["t_ns"])  # one row per sample
    np.testing.assert_array_equal(rec[rl.PLOT_ERR_POSITION]["t"], d["t_ns"][1:])  # in truth span
    check_band(rec[rl.PLOT_VELOCITY], d["v"], diag[:, 6:9])
    # None: every pose
    path2 = tmp_path / "pose_all.rrd"
    rl.log_trajectory(path2, d["t_ns"], d["q"], d["p"], d["v"], d["bg"], d["ba"], diag,
                      pose_rate_hz=None, full_rate_poses=0)  # fmt: skip
    np.testing.assert_array_equal(read_rrd(path2)[rl.EST_POSE]["t"], d["t_ns"])


def test_pose_decimation_default_and_live(tmp_path):
    # beyond DEFAULT_FULL_RATE_POSES samples, the default keeps DEFAULT_POSE_RATE_HZ; the live
    # logger (per sample, flushed in batches) selects exactly the same poses, last one on close
    n = rl.DEFAULT_FULL_RATE_POSES + 1000
    t_ns = T0_NS + np.arange(n, dtype=np.int64) * 5_000_000 + 3
    s = np.arange(n) * 0.005
    p = np.stack([np.cos(s), np.sin(s), 0.01 * s], 1)
    q = np.stack([np.zeros(n), np.zeros(n), np.sin(s / 2), np.cos(s / 2)], 1)
    z = np.zeros((n, 3))
    path = tmp_path / "default.rrd"
    rl.log_trajectory(path, t_ns, q, p, z, z, z, np.full((n, 15), 1e-4))
    idx = expected_pose_indices(t_ns, rl.DEFAULT_POSE_RATE_HZ, rl.DEFAULT_FULL_RATE_POSES)
    pose = read_rrd(path)[rl.EST_POSE]
    np.testing.assert_array_equal(pose["t"], t_ns[idx])
    assert len(idx) == rl.DEFAULT_FULL_RATE_POSES + 150 + 1  # 5 s at 30 Hz, and the last

    m = 400  # live: the first 100 samples every pose, then 30 Hz
    live = tmp_path / "live_pose.rrd"
    with rl.RerunLogger(path=live, full_rate_poses=100, flush_every=37) as log:
        for k in range(m):
            log.log_state(t_ns[k], q[k], p[k], z[k], z[k], z[k], np.eye(15) * 1e-4)
    idx = expected_pose_indices(t_ns[:m], 30.0, 100)
    assert idx[-1] == m - 1 and (m - 2) not in idx  # the last pose comes from close()
    pose = read_rrd(live)[rl.EST_POSE]
    np.testing.assert_array_equal(pose["t"], t_ns[idx])
    np.testing.assert_allclose(stacked(pose, "Transform3D:translation"), p[idx], **F32)
    np.testing.assert_allclose(stacked(pose, "Transform3D:quaternion"), q[idx], **F32)
    with pytest.raises(ValueError, match="pose_rate_hz"):
        rl.RerunLogger(path=tmp_path / "x.rrd", pose_rate_hz=0.0)
    with pytest.raises(ValueError, match="full_rate_poses"):
        rl.RerunLogger(path=tmp_path / "x.rrd", full_rate_poses=-1)


def test_live_geometry_is_decimated_in_imu_time(tmp_path):
    path = tmp_path / "dec_live.rrd"
    n = 2000  # 10 s at 200 Hz
    t_ns = np.arange(n, dtype=np.int64) * 5_000_000
    with rl.RerunLogger(path=path, geometry_period_s=0.1, max_geometry_points=20) as log:
        for k in range(n):
            log.log_state(t_ns[k], [0, 0, 0, 1], [k * 1e-3, 0, 0], [0.2, 0, 0], [0] * 3, [0] * 3,
                          np.eye(15) * 1e-4)  # fmt: skip
    rec = read_rrd(path)
    assert len(rec[rl.EST_POSE]["t"]) == n and len(rec[rl.PLOT_VELOCITY]["t"]) == n
    cov_t = rec[rl.EST_COV]["t"]
    # 0.1 s spacing, doubling every 10 samples: 10 + 10 + 10 + (rest at 0.8 s) ≈ 36
    assert 30 <= len(cov_t) <= 40
    assert np.all(np.diff(cov_t) >= 100_000_000)


def test_input_validation(tmp_path):
    d = make_run(n=5)
    args = (d["q"], d["p"], d["v"], d["bg"], d["ba"], d["P"])
    with pytest.raises(TypeError, match="integer nanoseconds"):
        rl.log_trajectory(tmp_path / "x.rrd", d["t_ns"] * 1e-9, *args)
    with pytest.raises(ValueError, match="shape"):
        rl.log_trajectory(tmp_path / "x.rrd", d["t_ns"], d["q"][:, :3], *args[1:])
    with pytest.raises(ValueError, match="covariance"):
        rl.log_trajectory(tmp_path / "x.rrd", d["t_ns"], *args[:-1], d["P"][:, :3, :3])
    with pytest.raises(ValueError, match="nowhere to log"):
        rl.RerunLogger()
    with pytest.raises(ValueError, match="missing"):
        rl.log_trajectory(tmp_path / "x.rrd", d["t_ns"], *args, truth={"t_ns": d["t_ns"]})


def test_geometry_rate_for_block_by_block_logging(tmp_path):
    """``geometry_rate_hz``: a trajectory logged in blocks (as ``eskf propagate --rrd``) gets its
    path points and ellipsoids at the first sample of each 1/rate interval, across the blocks,
    with rotated ellipsoids from ``P_pp``; the series stay complete and equal to one whole call."""
    n = 900
    d = make_run(n=n, seed=3, full=True)
    diag = np.einsum("kii->ki", d["P"])
    pp = d["P"][:, 12:15, 12:15]
    path = tmp_path / "blocks.rrd"
    with rl.RerunLogger(path=path, geometry_rate_hz=4.0) as log:
        for lo, hi in ((0, 250), (250, 251), (251, 900)):  # uneven blocks, one of a single sample
            s = slice(lo, hi)
            log.log_states(d["t_ns"][s], d["q"][s], d["p"][s], d["v"][s], d["bg"][s], d["ba"][s],
                           P_diag=diag[s], P_pp=pp[s])  # fmt: skip
    rec = read_rrd(path)
    bucket = d["t_ns"] // 250_000_000
    want = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
    ell = rec[rl.EST_COV]
    np.testing.assert_array_equal(ell["t"], d["t_ns"][want])
    assert_ellipsoids_reproduce(stacked(ell, "Ellipsoids3D:half_sizes").astype(float),
                                stacked(ell, "Ellipsoids3D:quaternions").astype(float), pp[want])  # fmt: skip
    chunks = sorted(e for e in rec if e.startswith(rl.EST_PATH + "/"))
    pts = np.concatenate([rec[c]["cols"]["LineStrips3D:strips"][-1][0] for c in chunks])
    _, first = np.unique(pts, axis=0, return_index=True)  # chunk strips share their joint point
    np.testing.assert_allclose(pts[np.sort(first)], d["p"][want], **F32)
    for entity in (rl.PLOT_VELOCITY, rl.PLOT_GYRO_BIAS, rl.PLOT_ACCEL_BIAS, rl.PLOT_ATTITUDE_SIGMA):
        np.testing.assert_array_equal(rec[entity]["t"], d["t_ns"])
    check_band(rec[rl.PLOT_VELOCITY], d["v"], diag[:, 6:9])
    with pytest.raises(ValueError, match="geometry_rate_hz"):
        rl.RerunLogger(path=tmp_path / "x.rrd", geometry_rate_hz=0.0)

"""``eskf batch MANIFEST.yaml --out-dir DIR``: many ``eskf propagate`` runs on a Dask cluster.

The manifest (YAML)::

    defaults:              # optional: keys shared by every run (a run's own keys win)
      config: configs/euroc.yaml
      format: tum
    runs:
      - name: mh01         # required, unique; outputs DIR/mh01.tum and DIR/mh01_cov.npz
        imu: data/mh01/imu0/data.csv
        init: data/mh01/state_groundtruth_estimate0/data.csv
        to: "+20"
      - name: mh01_static
        imu: data/mh01/imu0/data.csv
        init_static: 2

Keys are ``eskf propagate``'s options without the dashes (``-`` or ``_``): ``imu`` (the IMU file),
``config``, ``init``, ``init_static`` (empty: the default span), ``biases_from_static``,
``static_from``, ``from``, ``to``, ``truth``, ``format``,
``covariance_kind``, ``every``, ``at`` and the input-format flags (``input_format``, ``columns``,
``time_unit``, ``gyro_unit``, ``accel_unit``, ``delimiter``, ``topic``). ``out``,
``covariance``, ``rrd`` and ``spawn`` are not allowed (the batch names the outputs). Relative
paths are relative to the manifest's folder.

Each run is ``eskf propagate``'s own function (:func:`eskf.cli.propagate.cmd_propagate`) called with the
argparse namespace that ``eskf propagate IMU --config … --out DIR/NAME.FMT --covariance
DIR/NAME_cov.npz`` would give, so its outputs are those of the single command (the trajectory
byte for byte; the ``.npz`` member for member — a zip stores its write time). A run that fails
(bad input) is a row of ``DIR/summary.csv`` with its message; the others go on. A rerun skips
the runs whose two outputs exist. Exit status: 0 all runs succeeded (or were skipped), 2 the
manifest is invalid (nothing runs) or some run failed.

Dask (``pip install eskf[batch]``) is imported only by this command: an embedded
``LocalCluster`` (``--workers N`` processes of one thread each; ``--threads``: threads of this
process instead) or a running scheduler (``--scheduler ADDRESS``; the workers must have eskf
installed and see the files at the same paths).
"""

from __future__ import annotations

import csv
import os
import sys
import threading
import time
from dataclasses import dataclass, field

__all__ = ["cmd_batch", "add_parser", "load_manifest", "Manifest", "RunSpec", "SUMMARY_COLUMNS"]

# manifest key -> (argparse dest, kind): "path" (a file that must exist), "value", "flag"
_KEYS = {
    "imu": ("imu_file", "path"),
    "config": ("config", "path"),
    "init": ("init", "path"),
    "init_static": ("init_static", "value"),
    "biases_from_static": ("biases_from_static", "value"),
    "static_from": ("static_from", "value"),
    "from": ("t_from", "value"),
    "to": ("to", "value"),
    "truth": ("truth", "path"),
    "format": ("format", "value"),
    "covariance_kind": ("covariance_kind", "value"),
    "every": ("every", "value"),
    "at": ("at", "path"),
    "input_format": ("input_format", "value"),
    "columns": ("columns", "value"),
    "time_unit": ("time_unit", "value"),
    "gyro_unit": ("gyro_unit", "value"),
    "accel_unit": ("accel_unit", "value"),
    "delimiter": ("delimiter", "value"),
    "topic": ("topic", "value"),
}
_FORBIDDEN = {"out", "covariance", "rrd", "spawn", "quiet", "debug"}

SUMMARY_COLUMNS = (
    "name", "status", "message", "samples", "t0_s", "t_end_s", "span_s",
    "sigma_p_x_m", "sigma_p_y_m", "sigma_p_z_m", "sigma_att_x_deg", "sigma_att_y_deg", "sigma_att_z_deg",
    "error_vs_truth_m", "wall_s", "trajectory", "covariance",
)


class ManifestError(Exception):
    """An invalid manifest: the message names the file, line and key."""


@dataclass(frozen=True)
class RunSpec:
    """One run: its name, ``eskf propagate`` argv (without ``--out``/``--covariance``) and outputs."""

    name: str
    argv: tuple
    out: str
    covariance: str
    truth: str | None
    init: str | None
    init_static: bool
    line: int


@dataclass(frozen=True)
class Manifest:
    path: str
    runs: tuple = field(default_factory=tuple)


def _key_lines(node):
    """``{key: line (1-based)}`` of a composed YAML mapping node, and its own line."""
    import yaml

    lines = {}
    if isinstance(node, yaml.MappingNode):
        for k, _v in node.value:
            lines[str(k.value)] = k.start_mark.line + 1
    return lines, node.start_mark.line + 1


def _norm_key(k) -> str:
    return str(k).strip().replace("-", "_")


def _to_argv(entry: dict, lines: dict, where: str, base: str, out_dir: str):
    """Validated ``eskf propagate`` argv of one manifest entry (keys already merged)."""
    name = entry.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ManifestError(f"{where}: key 'name': expected a non-empty string")
    if os.sep in name or (os.altsep and os.altsep in name) or name in (".", "..") or name == "summary":
        raise ManifestError(f"{where}, line {lines.get('name', '?')}: key 'name': {name!r} must be a plain file "
                            "name (no path separators, not 'summary')")
    argv_opts, imu = [], None
    paths = {}
    for key, value in entry.items():
        if key == "name":
            continue
        line = lines.get(key, "?")
        if key in _FORBIDDEN:
            raise ManifestError(f"{where}, line {line}: key {key!r} is set by eskf batch (outputs go to --out-dir)")
        if key not in _KEYS:
            raise ManifestError(f"{where}, line {line}: unknown key {key!r}; expected one of "
                                f"name, {', '.join(sorted(_KEYS))}")
        dest, kind = _KEYS[key]
        if value is None or isinstance(value, dict | list):
            if key in ("init_static", "biases_from_static") and value is None:  # the option's default S
                argv_opts.append("--" + key.replace("_", "-"))
                continue
            raise ManifestError(f"{where}, line {line}: key {key!r}: expected a single value, got {value!r}")
        text = str(value)
        if kind == "path":
            p = text if os.path.isabs(text) else os.path.join(base, text)
            if not os.path.exists(p):
                raise ManifestError(f"{where}, line {line}: key {key!r}: file not found: {p}")
            paths[key] = p
            text = p
        if key == "imu":
            imu = text
            continue
        if isinstance(value, bool):
            raise ManifestError(f"{where}, line {line}: key {key!r}: expected a value, got {value!r}")
        flag = "--from" if key == "from" else "--" + key.replace("_", "-")
        argv_opts += [flag, text]
    if imu is None:
        raise ManifestError(f"{where}: missing key 'imu'")
    if "config" not in entry:
        raise ManifestError(f"{where}: missing key 'config'")
    fmt = str(entry.get("format", "tum"))
    out = os.path.join(out_dir, f"{name}.{fmt}")
    cov = os.path.join(out_dir, f"{name}_cov.npz")
    return RunSpec(name, tuple([imu] + argv_opts), out, cov, paths.get("truth"), paths.get("init"),
                   "init_static" in entry, lines.get("name", 0))


def load_manifest(path: str, out_dir: str) -> Manifest:
    """Read and validate a manifest; raises :class:`ManifestError` naming the line and key."""
    import yaml

    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ManifestError(f"{path}: cannot read the manifest ({exc.strerror})") from None
    try:
        root = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f", line {mark.line + 1}" if mark is not None else ""
        raise ManifestError(f"{path}{where}: invalid YAML ({getattr(exc, 'problem', exc)})") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{path}: expected a mapping with 'runs' (and optionally 'defaults')")
    top, _ = _key_lines(root)
    for k in data:
        if k not in ("defaults", "runs"):
            raise ManifestError(f"{path}, line {top.get(str(k), '?')}: unknown top-level key {k!r}; "
                                "expected 'defaults' and 'runs'")
    nodes = {str(k.value): v for k, v in root.value}
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict):
        raise ManifestError(f"{path}, line {top.get('defaults', '?')}: 'defaults' must be a mapping")
    dlines, _ = _key_lines(nodes["defaults"]) if "defaults" in nodes else ({}, 0)
    defaults = {_norm_key(k): v for k, v in defaults.items()}
    dlines = {_norm_key(k): v for k, v in dlines.items()}
    if "name" in defaults:
        raise ManifestError(f"{path}, line {dlines['name']}: 'name' cannot be a default")
    runs = data.get("runs")
    if not isinstance(runs, list) or not runs:
        raise ManifestError(f"{path}, line {top.get('runs', '?')}: 'runs' must be a non-empty list")
    base = os.path.dirname(os.path.abspath(path))
    specs, seen = [], {}
    for i, (entry, node) in enumerate(zip(runs, nodes["runs"].value, strict=True)):
        klines, line = _key_lines(node)
        where = f"{path}, run {i + 1} (line {line})"
        if not isinstance(entry, dict):
            raise ManifestError(f"{where}: expected a mapping of options")
        own = {_norm_key(k): v for k, v in entry.items()}
        if len(own) != len(entry):
            raise ManifestError(f"{where}: a key is given twice (with '-' and '_')")
        klines = {_norm_key(k): v for k, v in klines.items()}
        merged = {**defaults, **own}
        lines = {**dlines, **klines}
        if "init" in merged and "init_static" in merged:
            drop = "init" if "init_static" in own and "init" not in own else (
                "init_static" if "init" in own and "init_static" not in own else None)
            if drop is None:
                raise ManifestError(f"{where}, line {lines.get('init', '?')}: 'init' and 'init_static' are "
                                    "mutually exclusive")
            merged.pop(drop)  # the run's own choice overrides the default's
        spec = _to_argv(merged, lines, where, base, out_dir)
        if spec.name in seen:
            raise ManifestError(f"{path}, line {lines.get('name', line)}: duplicate name {spec.name!r} "
                                f"(first at line {seen[spec.name]})")
        seen[spec.name] = lines.get("name", line)
        specs.append(spec)
    outs = [os.path.normcase(s.out) for s in specs]
    if len(set(outs)) != len(outs):  # e.g. names differing only in case on a case-insensitive system
        raise ManifestError(f"{path}: two runs write the same output file")
    return Manifest(path, tuple(specs))


# ----------------------------------------------------------------------------- one run
_warm_lock = threading.Lock()
_warm = False


def _warm_up():
    """Import numba the way ``eskf propagate`` does, once per process (not thread safe itself)."""
    global _warm
    with _warm_lock:
        if not _warm:
            from ._startup import _import_numba_without_blas_probe

            _import_numba_without_blas_probe()
            _warm = True


def run_one(spec: RunSpec) -> dict:
    """Run one manifest entry as ``eskf propagate``; the summary row (never raises for bad input)."""
    import numpy as np

    from eskf import cli
    from eskf.errors import EskfError

    from ._common import _format_seconds, _UsageError
    from .propagate import cmd_propagate

    t_start = time.perf_counter()
    row = dict.fromkeys(SUMMARY_COLUMNS, "")
    row.update(name=spec.name, trajectory=spec.out, covariance=spec.covariance)
    _warm_up()
    argv = ["propagate", *spec.argv, "--out", spec.out, "--covariance", spec.covariance, "--quiet"]
    sink = []
    try:
        args = cli.build_parser().parse_args(argv)
    except SystemExit:  # pragma: no cover - the manifest was validated
        row.update(status="failed", message="invalid options for eskf propagate")
        return row
    args.debug, args.quiet = False, True
    args._committed = []  # as eskf.cli.main sets it (outputs moved into place)
    args.summary_sink = sink.append
    try:
        cmd_propagate(args)
    except (EskfError, _UsageError) as exc:
        row.update(status="failed", message=str(exc), wall_s=f"{time.perf_counter() - t_start:.3f}")
        return row
    except Exception as exc:  # an internal error of one run must not stop the others
        msg = str(exc).splitlines()[0] if str(exc) else ""
        row.update(status="error", message=f"internal error: {type(exc).__name__}: {msg}",
                   wall_s=f"{time.perf_counter() - t_start:.3f}")
        return row
    row["status"] = "ok"
    if sink:
        summ = sink[0]
        P = summ.final_P
        sig_p = np.sqrt(np.maximum(np.diag(P)[12:15], 0))
        sig_th = np.degrees(np.sqrt(np.maximum(np.diag(P)[0:3], 0)))
        row.update(samples=summ.n_used, t0_s=_format_seconds(summ.t0_ns), t_end_s=_format_seconds(summ.t_end_ns),
                   span_s=f"{(summ.t_end_ns - summ.t0_ns) * 1e-9:.3f}")
        for ax, s in zip("xyz", sig_p, strict=True):
            row[f"sigma_p_{ax}_m"] = f"{s:.6g}"
        for ax, s in zip("xyz", sig_th, strict=True):
            row[f"sigma_att_{ax}_deg"] = f"{s:.6g}"
        err = _truth_error(spec, summ)
        if err is not None:
            row["error_vs_truth_m"] = f"{err:.6g}"
    row["wall_s"] = f"{time.perf_counter() - t_start:.3f}"
    return row


def _truth_error(spec: RunSpec, summ):
    """Final position error [m] vs ``truth`` (or the ``init`` ground truth) at the end of the run,
    the truth's position interpolated linearly (``None`` when the truth does not cover the end)."""
    import numpy as np

    from eskf.io.initial_state import read_pose_or_state

    try:
        if spec.truth is not None:
            truth = read_pose_or_state(spec.truth)
        elif spec.init is not None:
            truth = read_pose_or_state(spec.init, near_ns=summ.t_end_ns)
        else:
            return None
    except Exception:  # the summary is informative only; the run itself succeeded
        return None
    if truth is None or truth.p_G is None or spec.init_static:
        return None
    t = summ.t_end_ns
    if t < truth.t_ns[0] or t > truth.t_ns[-1]:
        return None
    p = np.array([np.interp(t, truth.t_ns, truth.p_G[:, i]) for i in range(3)])
    return float(np.linalg.norm(p - np.asarray(summ.final_state.p, dtype=float)))


# ----------------------------------------------------------------------------- the command
def _client(args):
    """A Dask client: the given scheduler, or an embedded LocalCluster."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as exc:
        from eskf.errors import InputError

        raise InputError(f"eskf batch needs dask.distributed: pip install 'eskf[batch]' ({exc})") from None
    from eskf.errors import InputError

    if args.scheduler:
        try:
            return Client(args.scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None
    n = args.workers or max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count())
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=not args.threads, dashboard_address=None)
    return Client(cluster), cluster


def _previous_rows(path: str) -> dict:
    if not os.path.exists(path):
        return {}
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return {r["name"]: r for r in csv.DictReader(fh)}
    except (OSError, KeyError, csv.Error):
        return {}


def _write_summary(path: str, rows: list) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=SUMMARY_COLUMNS, lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in SUMMARY_COLUMNS})
    os.replace(tmp, path)


def run_manifest(manifest: Manifest, out_dir: str, client, progress: bool = True) -> list:
    """Run the manifest's pending entries on ``client``; the summary rows in manifest order."""
    summary_path = os.path.join(out_dir, "summary.csv")
    previous = _previous_rows(summary_path)
    rows = {}
    pending = []
    for spec in manifest.runs:
        if os.path.exists(spec.out) and os.path.exists(spec.covariance):
            old = previous.get(spec.name)
            row = dict(old) if old and old.get("status") in ("ok", "skipped") else dict.fromkeys(SUMMARY_COLUMNS, "")
            row.update(name=spec.name, status="skipped", message="outputs exist (completed earlier)",
                       trajectory=spec.out, covariance=spec.covariance)
            rows[spec.name] = row
        else:
            pending.append(spec)
    if pending:
        from distributed import as_completed

        futures = client.map(run_one, pending, pure=False, key=[f"eskf-batch-{s.name}" for s in pending])
        bar = _progress(len(pending), progress)
        for fut in as_completed(futures):
            row = fut.result()
            rows[row["name"]] = row
            bar.update(1)
        bar.close()
    ordered = [rows[s.name] for s in manifest.runs]
    _write_summary(summary_path, ordered)
    return ordered


class _NoBar:
    def update(self, n):
        pass

    def close(self):
        pass


def _progress(total: int, enabled: bool):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, desc="eskf batch", unit="run", file=sys.stderr, leave=False)


def cmd_batch(args) -> int:
    from eskf.errors import InputError

    out_dir = args.out_dir
    if args.workers is not None and args.workers < 1:
        print("eskf: error: --workers: expected a positive integer", file=sys.stderr)
        return 2
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise InputError("--out-dir exists and is not a directory", file=out_dir)
    try:
        manifest = load_manifest(args.manifest, os.path.abspath(out_dir))
    except ManifestError as exc:
        print(f"eskf: error: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    client, cluster = _client(args)
    try:
        os.makedirs(out_dir, exist_ok=True)  # after the cluster is up: a failed start leaves nothing
        rows = run_manifest(manifest, os.path.abspath(out_dir), client, progress=not args.quiet)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    n_ok = sum(r["status"] == "ok" for r in rows)
    n_skip = sum(r["status"] == "skipped" for r in rows)
    failed = [r for r in rows if r["status"] not in ("ok", "skipped")]
    if not args.quiet:
        print(f"eskf: batch: {n_ok} ok, {n_skip} skipped, {len(failed)} failed of {len(rows)} runs in "
              f"{time.perf_counter() - t0:.1f} s; summary {os.path.join(out_dir, 'summary.csv')}", file=sys.stderr)
    for r in failed:
        print(f"eskf: batch: {r['name']}: {r['message']}", file=sys.stderr)
    return 2 if failed else 0


def add_parser(sub, common) -> None:
    """Register ``eskf batch`` on the CLI's subparsers."""
    p = sub.add_parser(
        "batch",
        parents=[common],
        help="run many propagations from a YAML manifest (Dask: local workers or a cluster)",
        description="Run the entries of a YAML manifest as `eskf propagate` runs on a Dask cluster; "
        "write DIR/NAME.FMT, DIR/NAME_cov.npz and DIR/summary.csv. Exit 0: all ok; 2: invalid "
        "manifest or some run failed (see summary.csv).",
    )
    p.add_argument("manifest", metavar="MANIFEST.yaml", help="runs and defaults (see eskf.cli.batch)")
    p.add_argument("--out-dir", "-o", required=True, metavar="DIR", help="output directory (created)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", "-w", type=int, metavar="N", help="local worker processes (default: one per CPU)")
    g.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--threads", action="store_true",
                   help="local workers are threads of this process (no process start-up; small batches)")
    p.set_defaults(func=cmd_batch)

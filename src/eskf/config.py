"""YAML configuration of the ``eskf`` command-line tool, resolved into frozen dataclasses.

A configuration has five sections; every key is optional except the four noise densities, and
unknown keys are errors naming the key::

    imu:                          # Kalibr names and units, unmodified
      gyroscope_noise_density: 1.6968e-4      # σ_g  [rad/s/√Hz]
      gyroscope_random_walk: 1.9393e-5        # σ_bg [rad/s²/√Hz]
      accelerometer_noise_density: 2.0e-3     # σ_a  [m/s²/√Hz]
      accelerometer_random_walk: 3.0e-3       # σ_ba [m/s³/√Hz]
      update_rate: 200.0                      # nominal rate [Hz] (used for default gap threshold)
    model:
      frame: local                # local | ecef | inertial
      gravity: [0, 0, -9.81]      # 3-vector [m/s²], a number g (= [0, 0, -g]) or "wgs84"
      earth_rate: 7.292115e-5     # ecef only [rad/s]
    propagation:
      integrator: rk4             # euler | midpoint | trapezoid | rk4 | quat0 | quat1
      discretization: van_loan    # van_loan | trapezoid | taylor3 | phi_q_phi | simple
      phi: expm                   # expm | taylor1 … taylorN
      noise_inflation: 1.0        # multiplies every σ
      gap_threshold: null         # [s]; null = 10 / update_rate (or never without a rate)
      gap_policy: error           # error | warn | ignore
      duplicates: error           # error | drop   (samples with a repeated time stamp)
    initial_state:
      gyro_bias: [0, 0, 0]        # [rad/s]
      accel_bias: [0, 0, 0]       # [m/s²]
      velocity: null              # [m/s]; overrides the init file's velocity if given
      position: [0, 0, 0]         # [m] (static alignment and config-only initialisation)
      attitude: [0, 0, 0, 1]      # JPL q_IG x, y, z, w (config-only initialisation)
      sigma: {theta: 0.01, bg: 0.1, v: 0.05, ba: 0.3, p: 0.01}   # initial 1σ per block (see below)
      static_max_gyro_std: 0.05   # [rad/s]  limits of the --init-static check
      static_max_accel_std: 0.3   # [m/s²]
    input:
      format: auto                # auto | euroc | csv | rosbag | broad
      columns: null               # generic CSV: 7 names or 0-based indices (t, wx, wy, wz, ax, ay, az)
      time_unit: s                # s | ms | us | ns
      gyro_unit: rad/s            # rad/s | deg/s
      accel_unit: m/s^2           # m/s^2 | g
      delimiter: null             # "," | "\\t" | ";" | whitespace | null (guess)
      topic: null                 # bags: sensor_msgs/Imu topic (null = the only one)
      max_gyro: 1000.0            # [rad/s] per axis: a sample beyond it is an error (implausible)
      max_accel: 10000.0          # [m/s²] per axis (after unit conversion)

Numeric keys have accepted ranges (:data:`RANGES`) far beyond any real IMU; a value outside is
an error naming the key and the range. ``max_gyro``/``max_accel``: the fastest MEMS gyros read
±4000 °/s (70 rad/s) and high-g IMUs ±200 g (2,000 m/s²), so the defaults (14× and 5× those)
only catch corrupt samples such as ``1e300``; raise them for a sensor beyond that.
Numbers are plain decimal or scientific notation only (``1_000`` or ``0x10`` are errors), a key
may appear once per mapping, and *every* error of a file is reported (``eskf config check``).

The default bias σ cover an IMU whose biases are unknown, the MEMS class (turn-on bias, per
axis): ``bg`` 0.1 rad/s (5.7 °/s; the EuRoC ADIS16448 reads 0.08 rad/s on z at rest; the
MPU-6000/6050 datasheet, PS-MPU-6000A-00 rev. 3.4, gives an initial zero-rate tolerance of
±20 °/s = 0.35 rad/s, i.e. 3.5σ), ``ba`` 0.3 m/s² (≈30 mg; the same datasheet: zero-g
tolerance ±50 mg on x/y, ±80 mg on z, i.e. 1.6-2.6σ; EuRoC's is ≈0.1 m/s²).
The covariance is then honest but loose: the CLI warns when a run relies on these defaults and
``--biases-from-static`` (or ``--init-static``) estimates the biases instead.

A Kalibr ``imu.yaml`` (top-level ``gyroscope_noise_density`` … ``update_rate``/``rate_hz``,
``rostopic``, ``T_BS``, ``sensor_type``, ``comment``) is accepted as it is; everything else then
takes the defaults.

``yaml`` is imported lazily, so ``import eskf`` stays fast.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import asdict, dataclass, field

from eskf.errors import ConfigError, ConfigErrors
from eskf.timestamps import FILE_DEFAULTS

__all__ = [
    "Config",
    "ImuConfig",
    "ModelConfig",
    "PropagationConfig",
    "InitialStateConfig",
    "InputConfig",
    "load_config",
    "config_from_mapping",
    "config_to_yaml",
]

FRAMES = ("local", "ecef", "inertial")
# the choices and the file defaults are eskf.timestamps' (the one owner of the timestamp policy)
GAP_POLICIES = ("error", "warn", "ignore")  # = eskf.timestamps.GAP_POLICIES, the default first
DUPLICATE_POLICIES = ("error", "drop")  # = eskf.timestamps.DUPLICATE_POLICIES, the default first
INPUT_FORMATS = ("auto", "euroc", "csv", "rosbag", "broad")
TIME_UNITS = ("s", "ms", "us", "µs", "ns")
GYRO_UNITS = ("rad/s", "deg/s")
ACCEL_UNITS = ("m/s^2", "m/s2", "g")
SIGMA_BLOCKS = ("theta", "bg", "v", "ba", "p")
KALIBR_FILE_KEYS = {
    "gyroscope_noise_density",
    "gyroscope_random_walk",
    "accelerometer_noise_density",
    "accelerometer_random_walk",
    "update_rate",
    "rate_hz",
    "rostopic",
    "T_BS",
    "T_i_b",
    "sensor_type",
    "comment",
    "time_offset",
    "model",
}


@dataclass(frozen=True)
class ImuConfig:
    """Kalibr noise densities (see :class:`eskf.noise.ImuNoise`) and the nominal rate [Hz]."""

    gyroscope_noise_density: float
    gyroscope_random_walk: float
    accelerometer_noise_density: float
    accelerometer_random_walk: float
    update_rate: float | None = None


@dataclass(frozen=True)
class ModelConfig:
    """Navigation frame and gravity (``gravity`` is a 3-tuple or ``"wgs84"``)."""

    frame: str = "local"
    gravity: tuple | str = (0.0, 0.0, -9.81)
    earth_rate: float = 7.292115e-5


@dataclass(frozen=True)
class PropagationConfig:
    """Propagator options (see :class:`eskf.propagator.Propagator`) and stream policies."""

    integrator: str = "rk4"
    discretization: str = "van_loan"
    phi: str = "expm"
    noise_inflation: float = 1.0
    gap_threshold: float | None = None
    gap_policy: str = FILE_DEFAULTS.gap_policy
    duplicates: str = FILE_DEFAULTS.duplicates

    def timestamp_policy(self, gap_threshold_s: float | None = None):
        """This section's :class:`eskf.timestamps.TimestampPolicy` (``gap_threshold_s``: the
        effective threshold, :meth:`Config.gap_threshold_s`)."""
        from eskf.timestamps import TimestampPolicy

        return TimestampPolicy(duplicates=self.duplicates, gap_threshold=gap_threshold_s, gap_policy=self.gap_policy)


@dataclass(frozen=True)
class InitialStateConfig:
    """Initial biases, optional velocity/position/attitude, and initial 1σ per error block."""

    gyro_bias: tuple = (0.0, 0.0, 0.0)
    accel_bias: tuple = (0.0, 0.0, 0.0)
    velocity: tuple | None = None
    position: tuple = (0.0, 0.0, 0.0)
    attitude: tuple = (0.0, 0.0, 0.0, 1.0)
    sigma: dict = field(
        # bg/ba: MEMS-class turn-on biases (module docstring), for an IMU whose biases are unknown
        default_factory=lambda: {"theta": 0.01, "bg": 0.1, "v": 0.05, "ba": 0.3, "p": 0.01}
    )
    static_max_gyro_std: float = 0.05
    static_max_accel_std: float = 0.3


@dataclass(frozen=True)
class InputConfig:
    """How to read the IMU recording (see :func:`eskf.io.open_imu`)."""

    format: str = "auto"
    columns: tuple | None = None
    time_unit: str = "s"
    gyro_unit: str = "rad/s"
    accel_unit: str = "m/s^2"
    delimiter: str | None = None
    topic: str | None = None
    max_gyro: float = 1.0e3
    max_accel: float = 1.0e4


@dataclass(frozen=True)
class Config:
    """The resolved configuration.

    Methods build the core objects: :meth:`noise` (:class:`~eskf.noise.ImuNoise`),
    :meth:`frame` (:class:`~eskf.frames.LocalFrame` / ``EcefFrame`` / ``InertialFrame``),
    :meth:`propagator` (:class:`~eskf.propagator.Propagator`) and :meth:`initial_covariance`.
    """

    imu: ImuConfig
    model: ModelConfig = field(default_factory=ModelConfig)
    propagation: PropagationConfig = field(default_factory=PropagationConfig)
    initial_state: InitialStateConfig = field(default_factory=InitialStateConfig)
    input: InputConfig = field(default_factory=InputConfig)
    source: str = ""

    # ------------------------------------------------------------ builders
    def noise(self):
        """:class:`eskf.noise.ImuNoise` with the configured inflation."""
        from eskf.noise import ImuNoise

        i = self.imu
        return ImuNoise(
            i.gyroscope_noise_density,
            i.gyroscope_random_walk,
            i.accelerometer_noise_density,
            i.accelerometer_random_walk,
            inflation=self.propagation.noise_inflation,
        )

    def frame(self):
        """The frame model of ``model.frame``."""
        from eskf.frames import EcefFrame, InertialFrame, LocalFrame

        g = self.model.gravity
        if self.model.frame == "local":
            return LocalFrame(gravity=g)
        if self.model.frame == "ecef":
            return EcefFrame(gravity=g, earth_rate=self.model.earth_rate)
        return InertialFrame(gravity=g)

    def gap_threshold_s(self) -> float | None:
        """Gap threshold [s]: the configured one, else 10 nominal periods, else None."""
        p = self.propagation
        if p.gap_threshold is not None:
            return p.gap_threshold
        if self.imu.update_rate:
            return 10.0 / self.imu.update_rate
        return None

    def propagator(self):
        """:class:`eskf.propagator.Propagator` built from ``model`` and ``propagation``."""
        from eskf.propagator import Propagator

        p = self.propagation
        gap = self.gap_threshold_s()
        return Propagator(
            self.frame(),
            self.noise(),
            integrator=p.integrator,
            discretization=p.discretization,
            phi=p.phi,
            gap_threshold=gap,
            gap_policy="ignore" if p.gap_policy == "error" else p.gap_policy,
        )

    def initial_covariance(self):
        """Diagonal initial IMU covariance (15, 15) from ``initial_state.sigma`` (1σ per block)."""
        import numpy as np

        d = np.empty(15)
        for k, name in enumerate(SIGMA_BLOCKS):
            d[3 * k : 3 * k + 3] = np.asarray(self.initial_state.sigma[name], float) ** 2
        return np.diag(d)

    def to_dict(self) -> dict:
        """Plain nested dict of the resolved values (for printing / YAML)."""
        d = asdict(self)
        d.pop("source", None)
        return _plain(d)


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_plain(v) for v in x]
    return x


# ----------------------------------------------------------------- parsing helpers
#: A number in a configuration (or a data file) is plain decimal or scientific notation only:
#: ``1000``, ``-1.5``, ``.5``, ``2.0e-3``. Not ``1_000``, ``0x10``, ``0o17``, ``1:30`` (YAML 1.1
#: sexagesimal) or other digits than ASCII ones. ``.inf``/``.nan`` are read and then rejected as
#: non-finite.
PLAIN_NUMBER = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")

#: Accepted ranges ``(low, high, unit, low_exclusive)`` of the numeric keys, by dotted key
#: (vector keys: per component, ``|x| <= high``). They lie orders of magnitude beyond any real
#: IMU (a consumer MEMS gyro has σ_g ~ 1e-4 … 1e-2 rad/s/√Hz, a tactical one ~1e-6), so that a
#: typo or a unit mix-up is caught while every real sensor passes, and every product the
#: propagator forms (e.g. a² σ_θ² t over hours) stays far from float64 overflow.
RANGES: dict[str, tuple[float, float, str, bool]] = {
    "imu.gyroscope_noise_density": (0.0, 1.0, "rad/s/√Hz", False),
    "imu.gyroscope_random_walk": (0.0, 1.0, "rad/s²/√Hz", False),
    "imu.accelerometer_noise_density": (0.0, 10.0, "m/s²/√Hz", False),
    "imu.accelerometer_random_walk": (0.0, 10.0, "m/s³/√Hz", False),
    "imu.update_rate": (0.0, 100_000.0, "Hz", True),
    "model.gravity": (0.0, 100.0, "m/s²", False),
    "model.earth_rate": (0.0, 1e-2, "rad/s", False),
    "propagation.noise_inflation": (0.0, 1000.0, "", True),
    "propagation.gap_threshold": (0.0, 86_400.0, "s", True),
    "initial_state.gyro_bias": (0.0, 10.0, "rad/s", False),
    "initial_state.accel_bias": (0.0, 100.0, "m/s²", False),
    "initial_state.velocity": (0.0, 1e4, "m/s", False),
    "initial_state.position": (0.0, 1e8, "m", False),
    "initial_state.attitude": (0.0, 2.0, "", False),
    "initial_state.sigma.theta": (0.0, 10.0, "rad", False),
    "initial_state.sigma.bg": (0.0, 10.0, "rad/s", False),
    "initial_state.sigma.v": (0.0, 1e4, "m/s", False),
    "initial_state.sigma.ba": (0.0, 100.0, "m/s²", False),
    "initial_state.sigma.p": (0.0, 1e7, "m", False),
    "initial_state.static_max_gyro_std": (0.0, 10.0, "rad/s", True),
    "initial_state.static_max_accel_std": (0.0, 100.0, "m/s²", True),
    "input.max_gyro": (0.0, 1e6, "rad/s", True),
    "input.max_accel": (0.0, 1e7, "m/s²", True),
}


def _range_text(lo, hi, unit, lo_excl, vector=False) -> str:
    u = f" {unit}" if unit else ""
    if vector:
        return f"|x| <= {hi:g}{u}"
    return f"{'(' if lo_excl else '['}{lo:g}, {hi:g}]{u}"


def _err(key, msg, src):
    return ConfigError(key, msg, file=src or None)


class _Errors:
    """Collects the errors of one configuration, so that all of them are reported at once."""

    def __init__(self, src):
        self.src = src
        self.errors: list[ConfigError] = []

    def __call__(self, fn, *args, default=None, **kw):
        """``fn(*args, **kw)``; on :class:`ConfigError` record it and return ``default``."""
        try:
            return fn(*args, **kw)
        except ConfigError as exc:
            self.errors.append(exc)
            return default

    def add(self, key, msg, line=None):
        self.errors.append(ConfigError(key, msg, file=self.src or None, line=line))

    def raise_if_any(self):
        if len(self.errors) == 1:
            raise self.errors[0]
        if self.errors:
            raise ConfigErrors(self.errors)


def _number(v, key, src, *, positive=False, nonneg=False, allow_none=False, range_key=None):
    if v is None and allow_none:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float, str)):
        raise _err(key, f"expected a number, got {v!r}", src)
    if isinstance(v, str):
        if not PLAIN_NUMBER.match(v.strip()):
            raise _err(key, f"expected a plain decimal number (e.g. 1000, 0.5, 2.0e-3), got {v!r}", src)
        v = v.strip()
    try:
        v = float(v)
    except OverflowError:
        raise _err(key, f"number out of range, got {str(v)[:40]}", src) from None
    if not math.isfinite(v):
        raise _err(key, f"expected a finite number, got {v!r}", src)
    if positive and not v > 0:
        raise _err(key, f"expected a positive number, got {v!r}", src)
    if nonneg and v < 0:
        raise _err(key, f"expected a number >= 0, got {v!r}", src)
    rk = range_key if range_key is not None else key.lstrip(".")
    rng = RANGES.get(rk) or RANGES.get(f"imu.{rk}")
    if rng is not None:
        lo, hi, unit, lo_excl = rng
        if lo == 0.0 and not (positive or nonneg):  # a vector component: symmetric bound
            if abs(v) > hi:
                raise _err(key, f"{v!r} is outside the accepted range {_range_text(lo, hi, unit, lo_excl, True)}", src)
        elif v > hi or v < lo or (lo_excl and v == lo):
            raise _err(key, f"{v!r} is outside the accepted range {_range_text(lo, hi, unit, lo_excl)}", src)
    return v


def _vector(v, n, key, src, allow_none=False, nonneg=False):
    if v is None and allow_none:
        return None
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise _err(key, f"expected a list of {n} numbers, got {v!r}", src)
    errs = _Errors(src)
    out = tuple(
        errs(_number, x, f"{key}[{i}]", src, nonneg=nonneg, range_key=key, default=0.0) for i, x in enumerate(v)
    )
    errs.raise_if_any()
    return out


def _choice(v, choices, key, src, allow_none=False):
    if v is None and allow_none:
        return None
    try:
        ok = v in choices
    except TypeError:  # unhashable
        ok = False
    if not ok:
        raise _err(key, f"expected one of {', '.join(map(str, choices))}, got {v!r}", src)
    return v


def _section(data, name, allowed, src, errs):
    sec = data.get(name, {}) or {}
    if not isinstance(sec, dict):
        errs.add(name, f"expected a mapping, got {type(sec).__name__}")
        return {}
    for k in sec:
        if k not in allowed:
            errs.add(f"{name}.{k}", f"unknown key; expected one of {', '.join(allowed)}")
    return sec


_IMU_KEYS = (
    "gyroscope_noise_density",
    "gyroscope_random_walk",
    "accelerometer_noise_density",
    "accelerometer_random_walk",
    "update_rate",
)

_DEFAULT_IMU = ImuConfig(1e-3, 1e-4, 1e-2, 1e-3)  # placeholder while collecting errors only


def _parse_imu(sec, src, errs, prefix="imu") -> ImuConfig:
    vals = {}
    for k in _IMU_KEYS[:4]:
        key = f"{prefix}.{k}" if prefix else k
        if k not in sec:
            errs.add(key, "missing; expected a Kalibr noise value")
            vals[k] = getattr(_DEFAULT_IMU, k)
            continue
        vals[k] = errs(_number, sec[k], key, src, nonneg=True, range_key=f"imu.{k}", default=getattr(_DEFAULT_IMU, k))
    name = "update_rate" if "update_rate" in sec else "rate_hz"  # the key the user wrote
    key = f"{prefix}.{name}" if prefix else name
    vals["update_rate"] = errs(
        _number, sec.get(name), key, src, positive=True, allow_none=True, range_key="imu.update_rate"
    )
    return ImuConfig(**vals)


def config_from_mapping(data, source: str = "", _errors=None) -> Config:
    """Validate a parsed YAML mapping and resolve it into a :class:`Config`.

    Every key is checked (type, choice, accepted range, see :data:`RANGES`) and *all* errors
    are reported together: one error raises :class:`~eskf.errors.ConfigError`, several raise
    :class:`~eskf.errors.ConfigErrors` (a subclass) listing each.

    Parameters
    ----------
    data : dict
        The parsed document (our sectioned format or a Kalibr ``imu.yaml``).
    source : str
        File name, for messages.

    Raises
    ------
    ConfigError
        Unknown key, missing noise density, wrong type or out-of-range value (names the key).
    """
    src = source
    errs = _errors if _errors is not None else _Errors(src)
    if data is None:
        errs.add("<root>", "empty configuration; expected the sections imu, model, ...")
        errs.raise_if_any()
    if not isinstance(data, dict):
        errs.add("<root>", f"expected a mapping, got {type(data).__name__}")
        errs.raise_if_any()
    if "imu" not in data and "gyroscope_noise_density" in data:
        return _parse_kalibr_file(data, src, errs)
    top = ("imu", "model", "propagation", "initial_state", "input")
    for k in data:
        if k not in top:
            errs.add(k, f"unknown section; expected one of {', '.join(top)}")
    if "imu" not in data:
        errs.add("imu", "missing section; expected the Kalibr noise densities")
        imu = _DEFAULT_IMU  # (not returned: the error is raised below)
    else:
        imu = _parse_imu(_section(data, "imu", _IMU_KEYS, src, errs), src, errs)

    model = _parse_model(data, src, errs)
    prop = _parse_propagation(data, src, errs)
    init = _parse_initial_state(data, src, errs)
    inp = _parse_input(data, src, errs)
    errs.raise_if_any()
    return Config(imu=imu, model=model, propagation=prop, initial_state=init, input=inp, source=src)


def _parse_kalibr_file(data: dict, src: str, errs: _Errors) -> Config:
    """A Kalibr ``imu.yaml`` (the noise densities at the top level): its keys only."""
    for k in data:
        if k not in KALIBR_FILE_KEYS:
            errs.add(k, "unknown key in a Kalibr imu.yaml")
    imu = _parse_imu(data, src, errs, prefix="")
    errs.raise_if_any()
    return Config(imu=imu, source=src)


def _parse_model(data: dict, src: str, errs: _Errors) -> ModelConfig:
    """The ``model`` section: frame, gravity (vector, magnitude or ``wgs84``), Earth rate."""
    m = _section(data, "model", ("frame", "gravity", "earth_rate"), src, errs)
    frame = errs(_choice, m.get("frame", "local"), FRAMES, "model.frame", src, default="local")
    g = m.get("gravity", "wgs84" if frame != "local" else (0.0, 0.0, -9.81))
    if isinstance(g, str) and not PLAIN_NUMBER.match(g.strip()):
        if g.lower() not in ("wgs84", "wgs-84"):
            errs.add("model.gravity", f"expected a 3-vector, a number or 'wgs84', got {g!r}")
            g = (0.0, 0.0, -9.81)
        elif frame == "local":
            errs.add("model.gravity", "'wgs84' needs frame ecef or inertial")
            g = (0.0, 0.0, -9.81)
        else:
            g = "wgs84"
    elif isinstance(g, (int, float, str)) and not isinstance(g, bool):
        g = (0.0, 0.0, -abs(errs(_number, g, "model.gravity", src, positive=True, default=9.81)))
    else:
        g = errs(_vector, g, 3, "model.gravity", src, default=(0.0, 0.0, -9.81))
    model = ModelConfig(
        frame=frame,
        gravity=g,
        earth_rate=errs(_number, m.get("earth_rate", 7.292115e-5), "model.earth_rate", src, nonneg=True, default=7.292115e-5),
    )
    return model


def _parse_propagation(data: dict, src: str, errs: _Errors) -> PropagationConfig:
    """The ``propagation`` section: integrator, discretisation, ``phi``, noise inflation and the file timestamp policy."""
    from eskf.discretize import PHI_METHODS, QD_METHODS, phi_order
    from eskf.integrators import INTEGRATORS

    p = _section(
        data,
        "propagation",
        ("integrator", "discretization", "phi", "noise_inflation", "gap_threshold", "gap_policy", "duplicates"),
        src,
        errs,
    )
    phi = p.get("phi", "expm")
    try:
        phi_order(phi)
    except ValueError:
        errs.add("propagation.phi", f"expected one of {', '.join(PHI_METHODS)}, got {phi!r}")
        phi = "expm"
    prop = PropagationConfig(
        integrator=errs(_choice, p.get("integrator", "rk4"), INTEGRATORS, "propagation.integrator", src, default="rk4"),
        discretization=errs(
            _choice, p.get("discretization", "van_loan"), QD_METHODS, "propagation.discretization", src, default="van_loan"
        ),
        phi=phi,
        noise_inflation=errs(
            _number, p.get("noise_inflation", 1.0), "propagation.noise_inflation", src, positive=True, default=1.0
        ),
        gap_threshold=errs(
            _number, p.get("gap_threshold"), "propagation.gap_threshold", src, positive=True, allow_none=True
        ),
        gap_policy=errs(_choice, p.get("gap_policy", FILE_DEFAULTS.gap_policy), GAP_POLICIES, "propagation.gap_policy",
                        src, default=FILE_DEFAULTS.gap_policy),
        duplicates=errs(
            _choice, p.get("duplicates", FILE_DEFAULTS.duplicates), DUPLICATE_POLICIES, "propagation.duplicates", src,
            default=FILE_DEFAULTS.duplicates,
        ),
    )
    return prop


def _parse_initial_state(data: dict, src: str, errs: _Errors) -> InitialStateConfig:
    """The ``initial_state`` section: biases, velocity, position, attitude (unit), 1σ per block, static limits."""
    s = _section(
        data,
        "initial_state",
        (
            "gyro_bias",
            "accel_bias",
            "velocity",
            "position",
            "attitude",
            "sigma",
            "static_max_gyro_std",
            "static_max_accel_std",
        ),
        src,
        errs,
    )
    defaults = InitialStateConfig()
    sig_in = s.get("sigma", {}) or {}
    if not isinstance(sig_in, dict):
        errs.add("initial_state.sigma", "expected a mapping theta/bg/v/ba/p -> 1σ")
        sig_in = {}
    sigma = dict(defaults.sigma)
    for k, v in sig_in.items():
        key = f"initial_state.sigma.{k}"
        if k not in SIGMA_BLOCKS:
            errs.add(key, f"unknown key; expected one of {', '.join(SIGMA_BLOCKS)}")
        elif isinstance(v, (list, tuple)):
            sigma[k] = errs(_vector, v, 3, key, src, nonneg=True, default=sigma[k])
        else:
            sigma[k] = errs(_number, v, key, src, nonneg=True, default=sigma[k])
    att = errs(_vector, s.get("attitude", defaults.attitude), 4, "initial_state.attitude", src, default=defaults.attitude)
    nrm = math.sqrt(sum(x * x for x in att))
    if abs(nrm - 1.0) > 1e-3:
        errs.add("initial_state.attitude", f"expected a unit quaternion x, y, z, w; norm is {nrm:.6g}")
        att, nrm = defaults.attitude, 1.0

    def vec(name, n=3, allow_none=False):
        d = getattr(defaults, name)
        return errs(_vector, s.get(name, d), n, f"initial_state.{name}", src, allow_none=allow_none, default=d)

    def pos(name):
        d = getattr(defaults, name)
        return errs(_number, s.get(name, d), f"initial_state.{name}", src, positive=True, default=d)

    init = InitialStateConfig(
        gyro_bias=vec("gyro_bias"),
        accel_bias=vec("accel_bias"),
        velocity=vec("velocity", allow_none=True),
        position=vec("position"),
        attitude=tuple(x / nrm for x in att),
        sigma=sigma,
        static_max_gyro_std=pos("static_max_gyro_std"),
        static_max_accel_std=pos("static_max_accel_std"),
    )
    return init


def _parse_input(data: dict, src: str, errs: _Errors) -> InputConfig:
    """The ``input`` section: reader format, columns, units, delimiter, topic, plausibility limits."""
    i = _section(
        data,
        "input",
        ("format", "columns", "time_unit", "gyro_unit", "accel_unit", "delimiter", "topic", "max_gyro", "max_accel"),
        src,
        errs,
    )
    cols = i.get("columns")
    if cols is not None:
        if not isinstance(cols, (list, tuple)) or len(cols) != 7:
            errs.add("input.columns", "expected 7 column names or indices (t, wx, wy, wz, ax, ay, az)")
            cols = None
        else:
            for k, c in enumerate(cols):
                if isinstance(c, bool) or not isinstance(c, (int, str)) or (isinstance(c, int) and c < 0):
                    errs.add(f"input.columns[{k}]", f"expected a column name or a 0-based index, got {c!r}")
            cols = tuple(cols)
    delim = i.get("delimiter")
    if delim is not None and not isinstance(delim, str):
        errs.add("input.delimiter", f"expected a string, got {delim!r}")
        delim = None
    topic = i.get("topic")
    if topic is not None and not isinstance(topic, str):
        errs.add("input.topic", f"expected a topic name, got {topic!r}")
        topic = None
    d_in = InputConfig()
    inp = InputConfig(
        format=errs(_choice, i.get("format", "auto"), INPUT_FORMATS, "input.format", src, default="auto"),
        columns=cols,
        time_unit=errs(_choice, i.get("time_unit", "s"), TIME_UNITS, "input.time_unit", src, default="s"),
        gyro_unit=errs(_choice, i.get("gyro_unit", "rad/s"), GYRO_UNITS, "input.gyro_unit", src, default="rad/s"),
        accel_unit=errs(_choice, i.get("accel_unit", "m/s^2"), ACCEL_UNITS, "input.accel_unit", src, default="m/s^2"),
        delimiter=delim,
        topic=topic,
        max_gyro=errs(_number, i.get("max_gyro", d_in.max_gyro), "input.max_gyro", src, positive=True, default=d_in.max_gyro),
        max_accel=errs(
            _number, i.get("max_accel", d_in.max_accel), "input.max_accel", src, positive=True, default=d_in.max_accel
        ),
    )
    return inp


#: Configuration files larger than this are refused (a YAML config is a few kB; this also stops
#: ``--config /dev/zero`` or a wrong huge file from being read into memory).
MAX_CONFIG_BYTES = 1 << 20


def _yaml_loader():
    """A ``yaml.SafeLoader`` subclass that records duplicate keys (with both lines) and reads
    only plain decimal/scientific numbers as numbers (``1_000``, ``0x10``, ``1:30`` stay strings,
    which the validation then rejects where a number is expected)."""
    import yaml

    class _Loader(yaml.SafeLoader):
        def __init__(self, stream):
            super().__init__(stream)
            self.duplicates: list[tuple[object, int, int]] = []

        def construct_mapping(self, node, deep=False):
            seen: dict = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                try:
                    key = self.construct_object(key_node, deep=deep)
                    hash(key)
                except Exception:  # noqa: BLE001 - the base class reports unhashable keys
                    continue
                line = key_node.start_mark.line + 1
                if key in seen:
                    self.duplicates.append((key, seen[key], line))
                else:
                    seen[key] = line
            return super().construct_mapping(node, deep=deep)

        def construct_plain_number(self, node):
            text = self.construct_scalar(node)
            t = text.strip()
            if PLAIN_NUMBER.match(t):
                return int(t) if t.lstrip("+-").isdigit() else float(t)
            if t.lower().lstrip("+-") in (".inf", ".nan"):
                return self.construct_yaml_float(node)
            return text

    _Loader.add_constructor("tag:yaml.org,2002:int", _Loader.construct_plain_number)
    _Loader.add_constructor("tag:yaml.org,2002:float", _Loader.construct_plain_number)
    return _Loader


def _line_of_offset(raw: bytes, offset: int) -> int:
    return raw.count(b"\n", 0, offset) + 1


def load_config(path) -> Config:
    """Read and validate a YAML configuration file (see the module docstring).

    Raises
    ------
    ConfigError
        Missing file, not UTF-8 text, YAML syntax error, duplicate key, unknown key or invalid
        value (all errors of the file: :class:`~eskf.errors.ConfigErrors` when there are
        several).
    """
    import yaml

    path = os.fspath(path)
    errs = _Errors(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError("<file>", "configuration file not found", file=path) from None
    except IsADirectoryError:
        raise ConfigError("<file>", "is a directory; expected a YAML file", file=path) from None
    except OSError as exc:
        raise ConfigError("<file>", f"cannot read: {exc.strerror or exc}", file=path) from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError("<file>", f"larger than {MAX_CONFIG_BYTES} bytes; expected a YAML configuration", file=path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            "<file>",
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); expected a YAML file in UTF-8",
            file=path,
            line=_line_of_offset(raw, exc.start),
        ) from None
    loader = None
    try:
        loader = _yaml_loader()(text)  # the reader checks for unprintable characters here
        data = loader.get_single_data()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else None
        if line is None and getattr(exc, "position", None) is not None:  # yaml.reader.ReaderError
            line = text.count("\n", 0, exc.position) + 1
        problem = getattr(exc, "problem", None) or getattr(exc, "reason", None) or exc
        raise ConfigError("<yaml>", f"YAML syntax error: {problem}", file=path, line=line) from None
    except RecursionError:
        raise ConfigError("<yaml>", "nested too deeply; expected a YAML configuration", file=path) from None
    finally:
        if loader is not None:
            loader.dispose()
    for key, first, again in loader.duplicates:
        errs.add(str(key), f"duplicate key (first at line {first}, again at line {again}); each key may appear once", line=again)
    return config_from_mapping(data, source=path, _errors=errs)


def config_to_yaml(cfg: Config) -> str:
    """The resolved configuration as YAML text (every key, defaults filled in)."""
    import yaml

    return yaml.safe_dump(cfg.to_dict(), sort_keys=False, default_flow_style=False)

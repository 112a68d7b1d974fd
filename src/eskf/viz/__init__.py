"""Visualisation adapters of :mod:`eskf`.

Only :mod:`eskf.viz.rerun_logger` touches the optional, heavy ``rerun`` package, and it imports
it lazily: importing this package (or ``eskf``) never loads ``rerun``. The public names below
are resolved on first attribute access.

Attributes
----------
RerunLogger
    Live logger a VIO pipeline calls sample by sample (buffered, batched internally).
log_trajectory
    Batched logging of a whole trajectory with ``send_columns``.
make_blueprint
    The default viewer layout (3D view and the plots).
plot_views
    The plot views alone, for a layout of one's own (the plots need their component mappings).
covariance_ellipsoids
    n-σ ellipsoids (half-sizes, quaternions) of 3×3 position covariances.
"""

from __future__ import annotations

from typing import Any

__all__ = ["RerunLogger", "log_trajectory", "make_blueprint", "plot_views", "covariance_ellipsoids"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import rerun_logger

        return getattr(rerun_logger, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

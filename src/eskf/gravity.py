"""Gravity models (re-exported from :mod:`eskf.earth`, where the WGS-84 constants live)."""

from .earth import ConstantGravity, Wgs84Gravitation

__all__ = ["ConstantGravity", "Wgs84Gravitation"]

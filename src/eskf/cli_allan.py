"""Deprecated: ``eskf allan`` lives in :mod:`eskf.cli.allan` (this path goes in the next release)."""

import warnings

from eskf.cli.allan import *  # noqa: F403
from eskf.cli.allan import __all__, add_parser, cmd_allan  # noqa: F401

warnings.warn("eskf.cli_allan is deprecated: use eskf.cli.allan", DeprecationWarning, stacklevel=2)

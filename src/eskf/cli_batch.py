"""Deprecated: ``eskf batch`` lives in :mod:`eskf.cli.batch` (this path goes in the next release)."""

import warnings

from eskf.cli.batch import *  # noqa: F403
from eskf.cli.batch import (  # noqa: F401
    _KEYS,
    SUMMARY_COLUMNS,
    Manifest,
    ManifestError,
    RunSpec,
    __all__,
    _warm_up,
    add_parser,
    cmd_batch,
    load_manifest,
    run_manifest,
    run_one,
)

warnings.warn("eskf.cli_batch is deprecated: use eskf.cli.batch", DeprecationWarning, stacklevel=2)

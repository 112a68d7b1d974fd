"""``eskf config check``: validate a configuration and print it resolved (:mod:`eskf.config`)."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "cmd_config_check"]


def cmd_config_check(args) -> int:
    from eskf.config import config_to_yaml, load_config
    from eskf.errors import ConfigError

    cfg = load_config(args.config)
    try:
        prop = cfg.propagator()
    except ValueError as exc:  # core constructor rejected a value
        raise ConfigError("<config>", str(exc), file=args.config) from None
    print(f"# {args.config}: OK ({prop!r})")
    print(config_to_yaml(cfg), end="")
    return 0


def add_parser(sub, common) -> None:
    """Register ``config`` (with ``check``) on the sub-command parsers ``sub``."""
    p = sub.add_parser("config", parents=[common], help="configuration tools")
    csub = p.add_subparsers(dest="config_command", metavar="SUBCOMMAND")
    c = csub.add_parser(
        "check",
        parents=[common],
        help="validate a configuration and print it resolved",
        epilog="example:\n  eskf config check configs/euroc.yaml",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    c.add_argument("config", metavar="CONFIG")
    c.set_defaults(func=cmd_config_check)
    p.set_defaults(func=None, _parser=p)

"""The command line every benchmark shares: its docstring as --help, and numeric options
named by keyword with their defaults (the type is the default's)."""

from __future__ import annotations

import argparse


def parse_options(doc: str, argv=None, **defaults) -> argparse.Namespace:
    """Parse argv for options --NAME (NAME's underscores as dashes) whose defaults, and so
    types, are the keyword arguments: parse_options(__doc__, argv, joints=30, fps=60.0)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    for name, default in defaults.items():
        parser.add_argument("--" + name.replace("_", "-"), type=type(default), default=default,
                            help=f"default {default}")
    return parser.parse_args(argv)

"""``python -m warpquat``: the ``warpquat`` command line, as the installed console script runs it."""

import sys
from importlib.metadata import entry_points


def _command():
    found = list(entry_points(group="console_scripts", name="warpquat"))
    if not found:
        print("warpquat: error: the command line is not installed (pip install warpquat)", file=sys.stderr)
        sys.exit(1)
    return found[0].load()


if __name__ == "__main__":
    sys.exit(_command()())

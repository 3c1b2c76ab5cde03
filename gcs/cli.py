"""Entry point of ``gcs``: the ground-station command line."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    from gcs.commands import main as commands_main

    return commands_main(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())

"""Entry point of ``agentd``: the onboard daemon, and its ``verify`` tool."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "verify":
        from agentd.timing.cli import main as verify_main

        return verify_main(args[1:])
    from agentd.daemon.cli import main as daemon_main

    return daemon_main(args)


if __name__ == "__main__":
    sys.exit(main())

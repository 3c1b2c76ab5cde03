"""Entry point of ``agentd``: the onboard daemon, and its ``verify`` tool."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "verify":
        from agentd.timing.cli import main as verify_main

        return verify_main(args[1:])
    # asyncio imports ssl (OpenSSL's libssl and ssl's enums: 1.2 MB of the daemon's RSS, bench/bench_memory.py),
    # yet the daemon opens no TLS connection through asyncio (Zenoh's TLS is its own). A None entry sends
    # asyncio down the path it has for a Python built without ssl; whatever imported ssl later would fail at
    # once on the import. Only when nothing imported it yet: an in-process caller keeps its own.
    sys.modules.setdefault("ssl", None)  # type: ignore[arg-type]
    from agentd.daemon.cli import main as daemon_main

    return daemon_main(args)


if __name__ == "__main__":
    sys.exit(main())

"""Entry point of ``sitl``: one kinematic MAVLink vehicle, or the batch ``experiment``."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "experiment":
        from sitl.batch.experiment import main as experiment_main

        return experiment_main(args[1:])
    from sitl.vehicle.cli import main as vehicle_main

    return vehicle_main(args)


if __name__ == "__main__":
    sys.exit(main())

"""The Zenoh access-control block for a fleet: vehicle ``i`` may publish only under ``uav/<fleet>/v/<i>/**``.

Theory of operation. There is no router, so every peer enforces the list on
what it *receives* (ingress) from each remote, identified by the common name
of the certificate it presented over mutual TLS (``vehicle-<i>``, ``gcs``):

- everyone may subscribe, watch liveliness and query anything of the fleet,
  and may serve (queryable + reply) the signed mission on ``gcs/mission``, which
  is how a rebooted vehicle recovers it from its peers (the signature, not the
  ACL, makes that safe);
- vehicle ``i`` may put, hold a liveliness token, declare queryables and reply
  only under ``uav/<fleet>/v/<i>/**``;
- the GCS may put only under ``uav/<fleet>/gcs/**``;
- what we send (egress) within the fleet's key space is allowed: the receiver
  decides. Everything else is denied, including any remote without a known name.

``python -m agentd.transport.acl --fleet demo --vehicles 4`` prints the block
(paste it under ``access_control:`` in any Zenoh config, or give the file to
:func:`agentd.transport.zenoh_transport.make_config` as ``acl_file=``); with
``--into CONFIG`` it prints that whole config with the block inserted.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

from agentd.transport.keys import check_fleet

ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]
READ_MESSAGES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]
OWN_MESSAGES = ["put", "delete", "liveliness_token", "declare_queryable", "reply"]


def vehicle_cn(vehicle: int) -> str:
    """The certificate common name vehicle ``vehicle`` presents."""
    return f"vehicle-{vehicle}"


def fleet_acl(fleet: str, vehicles: Sequence[int], gcs: Sequence[str] = ("gcs",)) -> dict[str, Any]:
    """The ``access_control`` block for ``fleet`` with these vehicle ids and GCS certificate names."""
    check_fleet(fleet)
    root = f"uav/{fleet}"
    rules: list[dict[str, Any]] = [
        {"id": "egress", "permission": "allow", "flows": ["egress"], "messages": ALL_MESSAGES, "key_exprs": [f"{root}/**"]},
        {"id": "read-fleet", "permission": "allow", "flows": ["ingress"], "messages": READ_MESSAGES,
         "key_exprs": [f"{root}/**"]},
        {"id": "serve-mission", "permission": "allow", "flows": ["ingress"], "messages": ["declare_queryable", "reply"],
         "key_exprs": [f"{root}/gcs/mission"]},
        {"id": "gcs-own", "permission": "allow", "flows": ["ingress"], "messages": OWN_MESSAGES,
         "key_exprs": [f"{root}/gcs/**"]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "gcs", "cert_common_names": list(gcs)}]
    policies: list[dict[str, Any]] = [{"id": "gcs", "rules": ["gcs-own"], "subjects": ["gcs"]}]
    for v in vehicles:
        if type(v) is not int or v < 0:
            raise ValueError(f"vehicle ids must be integers >= 0, got {v!r}")
        name = vehicle_cn(v)
        rules.append({"id": name, "permission": "allow", "flows": ["ingress"], "messages": OWN_MESSAGES,
                      "key_exprs": [f"{root}/v/{v}/**"]})
        subjects.append({"id": name, "cert_common_names": [name]})
        policies.append({"id": name, "rules": [name], "subjects": [name]})
    policies.insert(0, {"id": "fleet", "rules": ["egress", "read-fleet", "serve-mission"],
                        "subjects": [s["id"] for s in subjects]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agentd.transport.acl", description=__doc__.splitlines()[0])
    parser.add_argument("--fleet", required=True)
    parser.add_argument("--vehicles", type=int, required=True, help="vehicle ids 1..N")
    parser.add_argument("--gcs", action="append", default=None, help="GCS certificate common name (repeatable)")
    parser.add_argument("--into", metavar="CONFIG", help="print this Zenoh config file with the block inserted")
    args = parser.parse_args(argv)
    try:
        block = fleet_acl(args.fleet, range(1, args.vehicles + 1), args.gcs or ["gcs"])
    except ValueError as e:
        parser.error(str(e))
    if args.into is None:
        sys.stdout.write(json.dumps(block, indent=2) + "\n")
        return 0
    import zenoh  # only here: the block itself needs no native library

    try:
        config = zenoh.Config.from_file(args.into)
        config.insert_json5("access_control", json.dumps(block))
    except zenoh.ZError as e:
        print(f"{args.into}: {e}", file=sys.stderr)
        return 1
    sys.stdout.write(json.dumps(json.loads(str(config)), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

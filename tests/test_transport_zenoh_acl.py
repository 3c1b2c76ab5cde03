"""Mutual TLS and the fleet ACL with real Zenoh peers: vehicle i may publish only under uav/<fleet>/v/<i>/**."""

from __future__ import annotations

import asyncio
import datetime
import ipaddress
import json
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from agentd.testing import until
from agentd.transport import Keys
from agentd.transport.acl import fleet_acl
from agentd.transport.zenoh_transport import ZenohTransport, make_config

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy" / "zenoh"
K = Keys("demo")


def _pem_key(key) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def make_pki(out: Path, names: list[str], ca_name: str = "test-fleet-ca") -> None:
    """A CA and one loopback certificate per name (what deploy/zenoh/make-certs.sh makes with openssl)."""
    out.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    issuer = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ca_name)])

    def builder(subject, public_key):
        return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer).public_key(public_key)
                .serial_number(x509.random_serial_number()).not_valid_before(now - datetime.timedelta(minutes=5))
                .not_valid_after(now + datetime.timedelta(days=1)))

    ca = (builder(issuer, ca_key.public_key()).add_extension(x509.BasicConstraints(ca=True, path_length=None), True)
          .sign(ca_key, hashes.SHA256()))
    (out / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    for name in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (builder(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]), key.public_key())
                .add_extension(x509.SubjectAlternativeName(
                    [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]), False)
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                      ExtendedKeyUsageOID.CLIENT_AUTH]), False)
                .sign(ca_key, hashes.SHA256()))
        (out / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        (out / f"{name}.key").write_bytes(_pem_key(key))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def tls_peer(certs: Path, name: str, port: int, connect: list[int], acl: Path | None) -> ZenohTransport:
    """A peer from the shipped mTLS example, with this test's certificates and ports."""
    cfg = make_config(DEPLOY / "peer-mtls.json5", listen=[f"tls/127.0.0.1:{port}"],
                      connect=[f"tls/127.0.0.1:{p}" for p in connect], acl_file=acl)
    for leaf, file in (("root_ca_certificate", "ca.pem"), ("listen_certificate", f"{name}.pem"),
                       ("listen_private_key", f"{name}.key"), ("connect_certificate", f"{name}.pem"),
                       ("connect_private_key", f"{name}.key")):
        cfg.insert_json5(f"transport/link/tls/{leaf}", json.dumps(str(certs / file)))
    return await ZenohTransport.open(cfg)


async def spoof_attempts(v1: ZenohTransport, v2: ZenohTransport, gcs: ZenohTransport) -> dict[str, object]:
    """Vehicle 2 publishes, serves and holds tokens as itself and as vehicle 1; what does vehicle 1 see?"""
    got: list[tuple[str, bytes]] = []
    alive: set[str] = set()
    v1.subscribe("uav/demo/**", lambda k, p: got.append((k, p)))
    v1.watch_liveliness(K.alive(), lambda k, up: (alive.add if up else alive.discard)(k))
    v2.liveliness_token(K.alive(2))
    v2.liveliness_token(K.alive(1))
    v2.queryable(K.status(2), lambda k, p: b"status-2")
    v2.queryable(K.status(1), lambda k, p: b"forged-status-1")
    v2.queryable(K.mission(), lambda k, p: b"signed-mission-copy")
    t0 = time.monotonic()
    while not {(K.state(2), b"own"), (K.cmd("all"), b"gcs-cmd")} <= set(got) and time.monotonic() - t0 < 5.0:
        # again until the legitimate ones arrive: by then v1's subscription has reached both publishers
        await v2.publish(K.state(2), b"own")
        await v2.publish(K.state(1), b"forged")
        await v2.publish(K.cmd("all"), b"forged-cmd")
        await gcs.publish(K.cmd("all"), b"gcs-cmd")
        await asyncio.sleep(0.05)
    await until(lambda: K.alive(2) in alive, 2.0)
    await asyncio.sleep(0.3)
    return {"got": sorted(got), "alive": set(alive),  # copies: closing the peers later changes the live ones
            "status": sorted(await v1.query(K.status(), timeout=1.0)),
            "mission": await v1.query(K.mission(), timeout=1.0)}


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    base = tmp_path_factory.mktemp("pki")
    make_pki(base / "fleet", ["vehicle-1", "vehicle-2", "gcs"])
    make_pki(base / "intruder", ["vehicle-1"], ca_name="someone-else")
    acl = base / "acl.json5"
    acl.write_text(json.dumps(fleet_acl("demo", [1, 2])))
    return base


@pytest.mark.parametrize("with_acl", [True, False], ids=["acl", "no-acl"])
def test_acl_keeps_each_vehicle_to_its_own_keys(pki, with_acl):
    async def main():
        p1, p2 = free_port(), free_port()
        acl = pki / "acl.json5" if with_acl else None
        v1 = await tls_peer(pki / "fleet", "vehicle-1", p1, [], acl)
        v2 = await tls_peer(pki / "fleet", "vehicle-2", p2, [p1], acl)
        gcs = await tls_peer(pki / "fleet", "gcs", free_port(), [p1], acl)
        try:
            await until(lambda: len(v1.peers()) == 2, 5.0, what="mTLS peers connected")
            return await spoof_attempts(v1, v2, gcs)
        finally:
            for t in (gcs, v2, v1):
                await t.close()

    seen = asyncio.run(asyncio.wait_for(main(), 30))
    assert (K.state(2), b"own") in seen["got"]
    assert (K.cmd("all"), b"gcs-cmd") in seen["got"]
    assert K.alive(2) in seen["alive"]
    assert (K.status(2), b"status-2") in seen["status"]
    assert seen["mission"] == [(K.mission(), b"signed-mission-copy")]  # any vehicle may re-serve the mission
    forged = [(K.state(1), b"forged"), (K.cmd("all"), b"forged-cmd")]
    if with_acl:
        assert not set(forged) & set(seen["got"])
        assert K.alive(1) not in seen["alive"]
        assert seen["status"] == [(K.status(2), b"status-2")]
    else:  # the control: without the ACL the same forgeries get through
        assert set(forged) <= set(seen["got"])
        assert K.alive(1) in seen["alive"]
        assert (K.status(1), b"forged-status-1") in seen["status"]


def test_a_certificate_from_another_ca_cannot_join(pki):
    async def main():
        p1, p2 = free_port(), free_port()
        v1 = await tls_peer(pki / "fleet", "vehicle-1", p1, [], None)
        intruder = await tls_peer(pki / "intruder", "vehicle-1", p2, [p1], None)
        got = []
        v1.subscribe("uav/demo/**", lambda k, p: got.append(k))
        try:
            joined = await until(lambda: v1.peers() or intruder.peers(), 1.5, fail=False) is not None
            await intruder.publish(K.state(1), b"x")
            await asyncio.sleep(0.2)
            return joined, got
        finally:
            await intruder.close()
            await v1.close()

    joined, got = asyncio.run(asyncio.wait_for(main(), 30))
    assert not joined and got == []


@pytest.mark.skipif(shutil.which("openssl") is None, reason="the openssl command is not installed")
def test_openssl_recipe_makes_working_certificates(tmp_path):
    subprocess.run(["sh", str(DEPLOY / "make-certs.sh"), str(tmp_path), "vehicle-1", "vehicle-2"], check=True,
                   capture_output=True, timeout=60)
    assert (tmp_path / "vehicle-1.key").stat().st_mode & 0o077 == 0

    async def main():
        p1, p2 = free_port(), free_port()
        v1 = await tls_peer(tmp_path, "vehicle-1", p1, [], None)
        v2 = await tls_peer(tmp_path, "vehicle-2", p2, [p1], None)
        try:
            return await until(lambda: v1.peers() and v2.peers(), 5.0, what="peers connected") >= 0
        finally:
            await v1.close()
            await v2.close()

    assert asyncio.run(asyncio.wait_for(main(), 30))


def test_shipped_acl_example_is_the_generated_one():
    text = (DEPLOY / "acl-demo.json5").read_text()
    body = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("//"))
    assert json.loads(body) == fleet_acl("demo", [1, 2, 3, 4])
    make_config(DEPLOY / "peer-mtls.json5", acl_file=DEPLOY / "acl-demo.json5")  # Zenoh accepts both files


def test_acl_cli_prints_a_whole_config_with_the_block(capsys, tmp_path):
    from agentd.transport.acl import main
    from agentd.transport.zenoh_transport import config_value

    assert main(["--fleet", "demo", "--vehicles", "2", "--into", str(DEPLOY / "peer-mtls.json5")]) == 0
    out = tmp_path / "vehicle-1.json5"
    out.write_text(capsys.readouterr().out)
    cfg = make_config(out)
    assert config_value(cfg, "access_control/default_permission") == "deny"
    assert config_value(cfg, "transport/link/tls/enable_mtls") is True
    assert main(["--fleet", "demo", "--vehicles", "2"]) == 0
    assert json.loads(capsys.readouterr().out) == fleet_acl("demo", [1, 2])

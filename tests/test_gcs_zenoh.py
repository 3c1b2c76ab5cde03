"""gcs over real Zenoh sessions on 127.0.0.1: upload, status and a command against a fake vehicle.

The fake vehicle (gcs.testing.FakeVehicle) listens on a free local port; the GCS
connects to it with --connect, exactly as an operator would. One test runs the
real console entry point in a child process.
"""

from __future__ import annotations

import asyncio
import io
import socket
import sys
from pathlib import Path

import pytest

from agentd.security import Verifier, generate_keypair, load_verify_keys
from agentd.transport.keys import Keys
from agentd.transport.zenoh_transport import ZenohTransport
from gcs import commands
from gcs.testing import FakeVehicle

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "deploy" / "missions" / "example.yaml"
K = Keys("zgcs")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def key(tmp_path: Path) -> tuple[Path, Path]:
    return generate_keypair(tmp_path / "keys")


async def fleet(pub: Path, vids=(1, 2, 3, 4)) -> tuple[ZenohTransport, list[FakeVehicle], str]:
    port = free_port()
    t = await ZenohTransport.open(listen=[f"tcp/127.0.0.1:{port}"])
    vs = [FakeVehicle(t, K, v, Verifier(load_verify_keys(pub), fleet=K.fleet), revision=1).start() for v in vids]
    return t, vs, f"tcp/127.0.0.1:{port}"


def test_upload_then_status_over_zenoh(key):
    async def go():
        t, vs, endpoint = await fleet(key[1])
        try:
            up, st = io.StringIO(), io.StringIO()
            base = ["--fleet", K.fleet, "--connect", endpoint, "--timeout", "5"]
            rc_up = await commands.run([*base, "upload", str(EXAMPLE), "--key", str(key[0])], out=up)
            rc_st = await commands.run([*base, "status"], out=st)
            return rc_up, up.getvalue(), rc_st, st.getvalue(), vs
        finally:
            for v in vs:
                v.close()
            await t.close()

    rc_up, up, rc_st, st, vs = asyncio.run(asyncio.wait_for(go(), 30))
    assert rc_up == 0, up
    rev = vs[0].missions[0].revision
    assert all(v.revision == rev and v.rejected == [] for v in vs)
    assert f"4 of 4 vehicles run revision {rev}" in up
    assert rc_st == 0, st
    lines = st.splitlines()
    assert lines[0] == f"fleet {K.fleet}: 4 vehicles; mission fake rev {rev} ×4"
    assert [ln.split()[0] for ln in lines[2:]] == ["1", "2", "3", "4"]


def test_the_gcs_console_entry_sends_a_verifiable_command(key):
    async def go():
        t, vs, endpoint = await fleet(key[1], vids=(2,))
        try:
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "gcs.cli", "hold", "--vehicle", "2", "--key", str(key[0]),
                "--fleet", K.fleet, "--connect", endpoint, "--timeout", "5",
                stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, cwd=ROOT)
            try:
                out, err = await asyncio.wait_for(proc.communicate(), 30)
            finally:
                if proc.returncode is None:
                    proc.kill()
                    await proc.wait()
            for _ in range(50):  # the sample may still be on its way to our loop
                if vs[0].commands:
                    break
                await asyncio.sleep(0.02)
            return proc.returncode, out.decode(), err.decode(), vs[0]
        finally:
            for v in vs:
                v.close()
            await t.close()

    rc, out, err, v = asyncio.run(go())
    assert rc == 0, err
    assert "hold revision" in out and "vehicles alive: 2" in out
    (key_expr, cmd), = v.commands
    assert key_expr == K.cmd(2) and cmd.kind == "hold" and cmd.target_vehicle == 2

"""Real ``sitl`` processes on 127.0.0.1 driven by a small pymavlink ground station."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import GeoPoint, enu_to_geo, to_e7
from sitl.testing import MavClient, SitlProcess, encode

C = mavlink
ORIGIN = GeoPoint(lat=40.85, lon=14.27, alt=0.0)
HOME = "40.85,14.27,0"


def connect(gcs: MavClient, timeout: float = 10.0):
    """Say hello until the vehicle streams to us; its first HEARTBEAT."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        gcs.send(mavlink.MAVLink_heartbeat_message(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        for m in gcs.recv(0.2):
            if m.get_type() == "HEARTBEAT":
                return m
    raise AssertionError("the vehicle never answered")


def item(sysid: int, seq: int, east: float, north: float, alt: float = 30.0, hold: float = 0.0,
         command: int = C.MAV_CMD_NAV_WAYPOINT):
    lat, lon = enu_to_geo(ORIGIN, east, north)
    return mavlink.MAVLink_mission_item_int_message(sysid, 1, seq, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command,
                                                    0, 1, hold, 0, 0, 0, to_e7(lat), to_e7(lon), alt, 0)


def rtl(sysid: int, seq: int):
    return mavlink.MAVLink_mission_item_int_message(sysid, 1, seq, C.MAV_FRAME_MISSION,
                                                    C.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0)


def fields(m) -> tuple:
    return (m.seq, m.frame, m.command, m.autocontinue, m.param1, m.param2, m.param3, m.param4, m.x, m.y, m.z)


def test_mission_round_trip_flight_progress_and_rtl(tmp_path):
    sysid = 31
    with SitlProcess(sysid, "--home", HOME, "--speedup", "40", "--altitude", "30",
                     log_path=str(tmp_path / "sitl.log")) as sitl, \
            MavClient(vehicle=sitl.address) as gcs, MavClient(bind_port=sitl.onboard_port) as onboard:
        hb = connect(gcs)
        assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot) == (sysid, 1, C.MAV_AUTOPILOT_PX4)
        assert onboard.wait("HEARTBEAT", 3).get_srcSystem() == sysid  # the onboard port streams too
        items = [item(sysid, 0, 0, 0, command=C.MAV_CMD_NAV_TAKEOFF), item(sysid, 1, 300, 0, hold=20),
                 item(sysid, 2, 300, 300), rtl(sysid, 3)]
        assert gcs.upload(sysid, items) == C.MAV_MISSION_ACCEPTED
        got = gcs.download(sysid)
        assert [fields(m) for m in got] == [fields(m) for m in items]  # item for item
        assert gcs.command(sysid, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
        assert gcs.command(sysid, C.MAV_CMD_MISSION_START, 0, 0) == C.MAV_RESULT_ACCEPTED
        # 10 s climb + 20 s + 20 s hold + 20 s + RTL, at 40x: a few wall seconds
        seen = [gcs.wait("MISSION_ITEM_REACHED", 10).seq for _ in range(4)]
        assert seen == [0, 1, 2, 3]
        onboard_reached = [m.seq for m in onboard.drain() if m.get_type() == "MISSION_ITEM_REACHED"]
        assert onboard_reached == [0, 1, 2, 3]  # broadcast: both links see progress
        assert any(m.get_type() == "MISSION_CURRENT" and m.seq == 2 for m in gcs.seen)
        landed = gcs.wait("EXTENDED_SYS_STATE", 20, lambda m: m.landed_state == C.MAV_LANDED_STATE_ON_GROUND)
        assert landed
        pos = gcs.wait("GLOBAL_POSITION_INT", 2)
        assert abs(pos.lat - to_e7(40.85)) < 20 and abs(pos.lon - to_e7(14.27)) < 20 and pos.relative_alt == 0
        assert sitl.stop() == 0  # SIGTERM is a clean exit


def test_malformed_and_out_of_order_traffic_gets_the_right_answer_and_the_vehicle_keeps_flying(tmp_path):
    sysid = 32
    with SitlProcess(sysid, "--home", HOME, "--speedup", "5", "--mission-capacity", "10", "--climb-rate", "10",
                     log_path=str(tmp_path / "sitl.log")) as sitl, \
            MavClient(vehicle=sitl.address) as gcs, MavClient(vehicle=sitl.address, system=42) as intruder:
        connect(gcs)
        mission = [item(sysid, 0, 0, 3000), item(sysid, 1, 3000, 3000)]
        assert gcs.upload(sysid, mission) == C.MAV_MISSION_ACCEPTED
        assert gcs.command(sysid, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
        assert gcs.command(sysid, C.MAV_CMD_MISSION_START) == C.MAV_RESULT_ACCEPTED
        start = gcs.wait("GLOBAL_POSITION_INT", 2)

        def ack(timeout: float = 3.0):
            return gcs.wait("MISSION_ACK", timeout)

        # garbage: random bytes, a truncated frame, a frame with a broken checksum, an empty datagram
        good = encode(mavlink.MAVLink_param_request_read_message(sysid, 1, b"MPC_XY_CRUISE", -1))
        broken = bytearray(good)
        broken[-2] ^= 0x55
        for junk in (os.urandom(300), good[:7], bytes(broken), b"", b"\xfd" * 64):
            gcs.send_raw(junk)
        gcs.send_raw(good)
        assert gcs.wait("PARAM_VALUE", 3).param_id == "MPC_XY_CRUISE"  # next good frame is answered

        # wrong mission_type: fence and rally are not supported
        gcs.send(mavlink.MAVLink_mission_count_message(sysid, 1, 2, C.MAV_MISSION_TYPE_FENCE))
        m = ack()
        assert (m.type, m.mission_type, m.target_system) == (C.MAV_MISSION_UNSUPPORTED, C.MAV_MISSION_TYPE_FENCE, 255)
        gcs.send(mavlink.MAVLink_mission_request_list_message(sysid, 1, C.MAV_MISSION_TYPE_RALLY))
        assert ack().type == C.MAV_MISSION_UNSUPPORTED

        # a count beyond capacity
        gcs.send(mavlink.MAVLink_mission_count_message(sysid, 1, 11, 0))
        assert ack().type == C.MAV_MISSION_NO_SPACE

        # an item with no upload in progress
        gcs.send(item(sysid, 0, 0, 0))
        assert ack().type == C.MAV_MISSION_INVALID_SEQUENCE

        # wrong count: announce 3, send 0 and 1, then an item beyond the count
        gcs.send(mavlink.MAVLink_mission_count_message(sysid, 1, 3, 0))
        assert gcs.wait("MISSION_REQUEST_INT", 2).seq == 0
        gcs.send(item(sysid, 0, 0, 0))
        assert gcs.wait("MISSION_REQUEST_INT", 2).seq == 1
        gcs.send(item(sysid, 0, 0, 0))  # duplicate: dropped silently
        intruder.send(mavlink.MAVLink_mission_count_message(sysid, 1, 1, 0))  # someone else meanwhile
        denied = intruder.wait("MISSION_ACK", 3)
        assert (denied.type, denied.target_system) == (C.MAV_MISSION_DENIED, 42)
        gcs.send(item(sysid, 5, 0, 0))
        assert ack().type == C.MAV_MISSION_INVALID_SEQUENCE

        # an uploader that goes silent: re-requested, then cancelled (250 ms x 5 retries, wall time)
        gcs.send(mavlink.MAVLink_mission_count_message(sysid, 1, 2, 0))
        t0 = time.monotonic()
        cancelled = ack(5.0)
        waited = time.monotonic() - t0
        assert cancelled.type == C.MAV_MISSION_OPERATION_CANCELLED and 1.2 < waited < 3.0
        requests = [m for m in gcs.seen if m.get_type() == "MISSION_REQUEST_INT" and m.seq == 0]
        assert len(requests) >= 1 + 5

        # duplicate and out-of-range requests during a download
        gcs.send(mavlink.MAVLink_mission_request_list_message(sysid, 1, 0))
        assert gcs.wait("MISSION_COUNT", 2).count == 2  # the old mission is intact
        for seq in (1, 1, 0):
            gcs.send(mavlink.MAVLink_mission_request_int_message(sysid, 1, seq, 0))
            assert fields(gcs.wait("MISSION_ITEM_INT", 2)) == fields(mission[seq])
        gcs.send(mavlink.MAVLink_mission_request_int_message(sysid, 1, 7, 0))
        assert ack().type == C.MAV_MISSION_INVALID_SEQUENCE

        # ... and through all of it the vehicle kept flying its mission
        # 3 s climb, then north at 15 m/s: 20 mission seconds on, well over 100 m
        later = gcs.wait("GLOBAL_POSITION_INT", 6, lambda m: m.time_boot_ms > start.time_boot_ms + 20_000)
        assert later.lat > start.lat + 9000  # northwards, more than 100 m
        assert gcs.wait("HEARTBEAT", 2).custom_mode == (4 << 16) | (4 << 24)  # still AUTO.MISSION
        assert sitl.proc is not None and sitl.proc.poll() is None


def test_faults_link_drop_and_gps_loss(tmp_path):
    sysid = 33
    # mission time at 10x: the link drops from 20 s to 35 s (1.5 wall seconds), GPS is lost at 25 s
    with SitlProcess(sysid, "--home", HOME, "--speedup", "10", "--clock-epoch", str(time.time()),
                     "--fault-link-drop", "20:15", "--fault-gps-loss", "25",
                     log_path=str(tmp_path / "sitl.log")) as sitl, MavClient(bind_port=sitl.onboard_port) as rx:
        rx.wait("HEARTBEAT", 5)
        beats = [time.monotonic()]
        deadline = time.monotonic() + 4.5
        while time.monotonic() < deadline:
            for m in rx.recv(0.5):
                if m.get_type() == "HEARTBEAT":
                    beats.append(time.monotonic())
        gaps = [b - a for a, b in zip(beats, beats[1:])]
        assert max(gaps) > 1.5 and len(beats) >= 3
        fix = rx.wait("GPS_RAW_INT", 3)
        assert fix.fix_type == C.GPS_FIX_TYPE_NO_FIX  # after the drop the GPS is gone
        status = rx.wait("SYS_STATUS", 3)
        assert not status.onboard_control_sensors_health & C.MAV_SYS_STATUS_SENSOR_GPS
        assert sitl.stop() == 0


def test_cli_help_and_usage_errors():
    run = lambda *a: subprocess.run([sys.executable, "-m", "sitl.cli", *a], capture_output=True, text=True,
                                    timeout=30)
    helped = run("--help")
    assert helped.returncode == 0
    for flag in ("--speedup", "--clock-epoch", "--gcs-port", "--fault-link-drop", "--home", "--sysid"):
        assert flag in helped.stdout
    for bad in (["--home", "north"], ["--fault-link-drop", "5"], ["--speedup", "0"], ["--id", "300"],
                ["--home", "95,0,0"]):
        result = run(*bad)
        assert result.returncode == 2 and "error" in result.stderr, bad


def test_port_in_use_is_a_clean_failure():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        result = subprocess.run([sys.executable, "-m", "sitl.cli", "--id", "9", "--port", str(port)],
                                capture_output=True, text=True, timeout=30)
    assert result.returncode == 1 and "sitl.failed" in result.stderr


@pytest.mark.parametrize("extra", [["--sysid", "200"]])
def test_system_id_and_gcs_port_are_configurable(extra):
    with MavClient() as gcs_listener:
        with SitlProcess(34, "--gcs-port", str(gcs_listener.port), *extra):
            hb = gcs_listener.wait("HEARTBEAT", 10)
            assert hb.get_srcSystem() == 200


def test_mission_file_gives_origin_home_speed_altitude_and_fuel():
    from pathlib import Path

    from sitl.vehicle.cli import build_parser, config_from_args

    example = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
    parser = build_parser()
    cfg = config_from_args(parser.parse_args(["--id", "2", "--mission", str(example)]), parser)
    assert (cfg.origin.lat, cfg.origin.lon, cfg.origin.alt) == (40.85, 14.27, 12.0)
    assert cfg.flight.home == (60.0, 30.0) and cfg.flight.cruise_speed == 15.0
    assert cfg.flight.altitude == 65.0  # vehicle 2 is second in the vehicles list: altitude_m 60 + one 5 m layer
    assert (cfg.flight.fuel_capacity, cfg.flight.burn_per_m) == (100.0, 0.002)
    cfg = config_from_args(parser.parse_args(["--id", "2", "--mission", str(example), "--cruise-speed", "9",
                                              "--home", "41,15,3"]), parser)
    assert cfg.flight.cruise_speed == 9.0 and cfg.flight.home == (0.0, 0.0) and cfg.origin.lat == 41.0


def test_a_killed_launcher_takes_its_vehicle_down() -> None:
    """SIGKILL the process that started a sitl (as a shell's timeout or a killed test run does): the vehicle
    stops too, rather than flying on with its ports and a core (sitl.fleet.launcher.die_with_parent)."""
    code = ("import sys, time\nfrom sitl.testing import SitlProcess\n"
            "s = SitlProcess(7).__enter__()\nprint(s.proc.pid, flush=True)\ntime.sleep(60)\n")
    launcher = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONPATH": os.getcwd()})
    try:
        child = int(launcher.stdout.readline())
        os.kill(child, 0)  # running
        launcher.kill()
        launcher.wait(5)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                return
            # the child is not ours: it is reaped by init once it exits
            time.sleep(0.1)
        os.kill(child, 9)
        pytest.fail(f"sitl (pid {child}) still ran 10 s after its launcher was killed")
    finally:
        launcher.kill()
        launcher.wait()

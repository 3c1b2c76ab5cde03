"""The sans-IO vehicle: flight, commands, telemetry, params and faults, without sockets."""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from agentd.geo import enu_to_geo, to_e7
from agentd.model.mission import GeoOrigin
from sitl.testing import encode, wire
from sitl.vehicle import Faults, Vehicle, VehicleConfig
from sitl.vehicle.flight import FlightConfig, Landed
from sitl.vehicle.px4_modes import FlightMode

SYS = 4
GCS = ("127.0.0.1", 5000)
ORIGIN = GeoOrigin(lat=40.85, lon=14.27, alt=10.0)
C = mavlink


def make(speedup: float = 1.0, faults: Faults = Faults(), **flight) -> Vehicle:
    fc = FlightConfig(home=(0.0, 0.0), cruise_speed=10.0, altitude=20.0, climb_rate=5.0, **flight)
    return Vehicle(VehicleConfig(system_id=SYS, origin=ORIGIN, flight=fc, speedup=speedup, faults=faults))


def send(v: Vehicle, msg, now: float, system: int = 255) -> list:
    return v.handle(wire(msg, system=system), GCS, now)


def run(v: Vehicle, t0: float, t1: float, dt: float = 0.1) -> list:
    """Tick from t0 to t1; every message sent on the way."""
    out, steps = [], int(round((t1 - t0) / dt))
    for k in range(1, steps + 1):
        out.extend(m for m, _ in v.tick(t0 + k * dt))
    return out


def cmd(v: Vehicle, command: int, *params: float, now: float = 0.0) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    out = send(v, mavlink.MAVLink_command_long_message(SYS, 1, command, 0, *p), now)
    acks = [m for m, _ in out if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].target_system == 255 and acks[0].target_component == 190
    return acks[0].result


def wp(seq: int, east: float, north: float, alt: float = 20.0, hold: float = 0.0,
       command: int = C.MAV_CMD_NAV_WAYPOINT, param2: float = 0.0):
    lat, lon = enu_to_geo(ORIGIN, east, north)
    return mavlink.MAVLink_mission_item_int_message(SYS, 1, seq, 6, command, 0, 1, hold, param2, 0, 0,
                                                    to_e7(lat), to_e7(lon), alt, 0)


def load(v: Vehicle, items, now: float = 0.0) -> None:
    out = send(v, mavlink.MAVLink_mission_count_message(SYS, 1, len(items), 0), now)
    for it in items:
        out = send(v, it, now)
    assert [m.type for m, _ in out if m.get_type() == "MISSION_ACK"] == [C.MAV_MISSION_ACCEPTED]


def reached(msgs) -> list[int]:
    return [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"]


def texts(msgs) -> list[str]:
    return [wire(m, SYS, 1).text for m in msgs if m.get_type() == "STATUSTEXT"]


def test_heartbeat_identifies_a_px4_quadrotor_and_decodes_as_px4_modes():
    v = make()
    hb = next(m for m in run(v, 0, 1) if m.get_type() == "HEARTBEAT")
    hb = wire(hb, system=SYS, component=1)
    assert (hb.autopilot, hb.type, hb.get_srcSystem(), hb.get_srcComponent()) == (C.MAV_AUTOPILOT_PX4, 2, SYS, 1)
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == "LOITER"
    for mode, name in ((FlightMode.MISSION, "MISSION"), (FlightMode.RTL, "RTL"), (FlightMode.LAND, "LAND")):
        v.flight.set_mode(mode)
        hb = next(m for m in run(v, 1, 2.2) if m.get_type() == "HEARTBEAT")
        assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == name


def test_flies_the_mission_in_order_at_cruise_speed_with_holds_and_lands_on_rtl():
    v = make(burn_per_m=0.01)
    load(v, [wp(0, 0, 0, command=C.MAV_CMD_NAV_TAKEOFF), wp(1, 100, 0, hold=5), wp(2, 100, 100),
             mavlink.MAVLink_mission_item_int_message(SYS, 1, 3, 2, C.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                                                      0, 1, 0, 0, 0, 0, 0, 0, 0, 0)])
    assert cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    assert cmd(v, C.MAV_CMD_MISSION_START, 0, 0) == C.MAV_RESULT_ACCEPTED
    msgs = run(v, 0, 4.0 + 0.05)  # takeoff to 20 m at 5 m/s: 4 s
    assert reached(msgs) == [0]
    msgs = run(v, 4.05, 14.0 - 0.05)  # 100 m at 10 m/s: reached at 14 s
    assert reached(msgs) == []
    msgs = run(v, 13.95, 14.05, dt=0.05)
    assert reached(msgs) == [1]
    msgs = run(v, 14.05, 28.9)  # holds 5 s, then 100 m: reached at 29 s
    assert reached(msgs) == []
    msgs = run(v, 28.9, 29.1)
    assert reached(msgs) == [2, 3] and v.flight.mode is FlightMode.RTL
    msgs = run(v, 29.1, 60.0)
    st = v.status()
    assert st.fuel == pytest.approx(100 - 0.01 * (200 + math.hypot(100, 100)), abs=1e-3)  # per metre flown
    assert st.landed is Landed.ON_GROUND and not st.armed
    assert math.hypot(st.east, st.north) < 0.05  # back at home
    assert st.reached == (0, 1, 2, 3)
    assert "Landed, disarmed" in texts(msgs)


def test_result_does_not_depend_on_the_tick_size():
    finals = []
    for dt in (0.05, 0.7, 3.0):
        v = make()
        load(v, [wp(0, 30, 40), wp(1, -50, 10, hold=2.5), wp(2, 0, 90)])
        cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        cmd(v, C.MAV_CMD_MISSION_START)
        run(v, 0, 21.0, dt=dt)
        finals.append((v.status().east, v.status().north, tuple(v.reached)))
    assert all(f[2] == finals[0][2] for f in finals)
    for f in finals[1:]:
        assert f[0] == pytest.approx(finals[0][0], abs=1e-6) and f[1] == pytest.approx(finals[0][1], abs=1e-6)


def test_telemetry_rates_are_wall_clock_rates_at_any_speedup():
    for speedup in (1.0, 10.0):
        v = make(speedup=speedup)
        msgs = run(v, 0, 20.0 * speedup, dt=0.05 * speedup)  # 20 wall seconds
        counts = {t: sum(m.get_type() == t for m in msgs) for t in ("HEARTBEAT", "GLOBAL_POSITION_INT")}
        assert counts["HEARTBEAT"] == pytest.approx(20, abs=1)
        assert counts["GLOBAL_POSITION_INT"] == pytest.approx(80, abs=2)


def test_position_and_home_are_reported_in_wgs84_from_the_local_frame():
    v = make()
    load(v, [wp(0, 300, -200)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    msgs = run(v, 0, 60)
    pos = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    lat, lon = enu_to_geo(ORIGIN, 300, -200)
    assert abs(pos.lat - to_e7(lat)) <= 1 and abs(pos.lon - to_e7(lon)) <= 1
    assert pos.relative_alt == 20000 and pos.alt == 30000  # AMSL = home 10 m + 20 m
    home = [m for m in msgs if m.get_type() == "HOME_POSITION"][-1]
    assert (home.latitude, home.longitude, home.altitude) == (to_e7(40.85), to_e7(14.27), 10000)


def test_commands_get_the_right_results():
    v = make()
    assert cmd(v, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, math.nan) == C.MAV_RESULT_TEMPORARILY_REJECTED
    assert cmd(v, C.MAV_CMD_MISSION_START) == C.MAV_RESULT_TEMPORARILY_REJECTED  # no mission
    assert cmd(v, C.MAV_CMD_NAV_RETURN_TO_LAUNCH) == C.MAV_RESULT_TEMPORARILY_REJECTED  # on the ground
    assert cmd(v, 31337) == C.MAV_RESULT_UNSUPPORTED
    assert cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    assert cmd(v, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 40.0) == C.MAV_RESULT_ACCEPTED  # AMSL 40 = 30 up
    run(v, 0, 10)
    assert v.flight.alt == pytest.approx(30.0) and v.flight.mode is FlightMode.HOLD
    assert cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, now=10) == C.MAV_RESULT_TEMPORARILY_REJECTED  # in the air
    base = C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert cmd(v, C.MAV_CMD_DO_SET_MODE, base, 4, 6, now=10) == C.MAV_RESULT_ACCEPTED  # AUTO.LAND
    assert v.flight.mode is FlightMode.LAND
    assert cmd(v, C.MAV_CMD_DO_SET_MODE, base, 1, 0, now=10) == C.MAV_RESULT_DENIED  # MANUAL: not ours
    assert cmd(v, C.MAV_CMD_DO_SET_MODE, 0, 4, 3, now=10) == C.MAV_RESULT_DENIED  # no custom flag
    assert cmd(v, C.MAV_CMD_NAV_RETURN_TO_LAUNCH, now=10) == C.MAV_RESULT_ACCEPTED
    run(v, 10, 40)
    assert not v.flight.armed and v.flight.landed is Landed.ON_GROUND


def test_legacy_set_mode_message_switches_mode():
    v = make()
    load(v, [wp(0, 10, 0)])
    send(v, mavlink.MAVLink_set_mode_message(SYS, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (4 << 24)), 0)
    assert v.flight.mode is FlightMode.MISSION


def test_request_message_and_message_interval():
    v = make(speedup=10.0)
    out = send(v, mavlink.MAVLink_command_long_message(SYS, 1, C.MAV_CMD_REQUEST_MESSAGE, 0,
                                                      C.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0), 0)
    ack, version = (m for m, _ in out)
    assert ack.result == C.MAV_RESULT_ACCEPTED and version.get_type() == "AUTOPILOT_VERSION"
    assert version.capabilities & C.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert [m.get_type() for m, _ in out] == ["COMMAND_ACK", "AUTOPILOT_VERSION"] and out[1][1] == GCS
    out = send(v, mavlink.MAVLink_command_long_message(SYS, 1, C.MAV_CMD_REQUEST_MESSAGE, 0,
                                                      C.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0), 0)
    assert out[1][0].get_type() == "HOME_POSITION"
    assert cmd(v, C.MAV_CMD_REQUEST_MESSAGE, 9999) == C.MAV_RESULT_DENIED
    # 10 Hz GLOBAL_POSITION_INT and no VFR_HUD, in wall time: 2 wall s = 20 mission s at 10x
    assert cmd(v, C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000) == 0
    assert cmd(v, C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_VFR_HUD, -1) == 0
    msgs = run(v, 0, 20.0, dt=0.25)
    assert sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs) == pytest.approx(20, abs=1)
    assert not any(m.get_type() == "VFR_HUD" for m in msgs)


def test_params_list_read_and_set():
    v = make()
    values = [m for m, _ in send(v, mavlink.MAVLink_param_request_list_message(SYS, 1), 0)]
    names = [m.param_id for m in values]
    assert "MPC_XY_CRUISE" in names and all(m.param_count == len(values) for m in values)
    (one, _), = send(v, mavlink.MAVLink_param_request_read_message(SYS, 1, b"MPC_XY_CRUISE", -1), 0)
    assert one.param_value == 10.0
    (echo, _), = send(v, mavlink.MAVLink_param_set_message(SYS, 1, b"MPC_XY_CRUISE", 12.5, 9), 0)
    assert echo.param_value == 12.5 and v.flight.body.speed == 12.5
    (echo, _), = send(v, mavlink.MAVLink_param_set_message(SYS, 1, b"MAV_SYS_ID", 9.0, 9), 0)
    assert echo.param_value == SYS  # read-only: answered with the unchanged value
    assert send(v, mavlink.MAVLink_param_request_read_message(SYS, 1, b"NO_SUCH", -1), 0) == []


def test_messages_for_another_system_or_component_are_ignored():
    v = make()
    assert send(v, mavlink.MAVLink_command_long_message(SYS + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), 0) == []
    assert send(v, mavlink.MAVLink_command_long_message(SYS, 154, 400, 0, 1, 0, 0, 0, 0, 0, 0), 0) == []
    assert not v.flight.armed


def test_gps_loss_is_flagged_and_blocks_arming():
    v = make(faults=Faults(gps_loss_at=5.0))
    msgs = run(v, 0, 6)
    gps = [m for m in msgs if m.get_type() == "GPS_RAW_INT"]
    status = [m for m in msgs if m.get_type() == "SYS_STATUS"]
    assert gps[0].fix_type == C.GPS_FIX_TYPE_3D_FIX and gps[-1].fix_type == C.GPS_FIX_TYPE_NO_FIX
    assert status[0].onboard_control_sensors_health & C.MAV_SYS_STATUS_SENSOR_GPS
    assert not status[-1].onboard_control_sensors_health & C.MAV_SYS_STATUS_SENSOR_GPS
    assert cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1, now=6) == C.MAV_RESULT_TEMPORARILY_REJECTED


def test_battery_failure_reports_failed_and_lands():
    v = make(faults=Faults(battery_failure_at=8.0))
    load(v, [wp(0, 500, 0)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    msgs = run(v, 0, 9)
    assert v.flight.mode is FlightMode.LAND
    battery = [m for m in msgs if m.get_type() == "BATTERY_STATUS"][-1]
    assert battery.charge_state == C.MAV_BATTERY_CHARGE_STATE_FAILED and battery.fault_bitmask
    hb = [m for m in msgs if m.get_type() == "HEARTBEAT"][-1]
    assert hb.system_status == C.MAV_STATE_CRITICAL
    run(v, 9, 20)
    assert v.flight.landed is Landed.ON_GROUND and v.status().east < 500


def test_link_drop_silences_the_vehicle_but_it_keeps_flying():
    v = make(faults=Faults(link_drops=((10.0, 5.0),)))
    load(v, [wp(0, 300, 0)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    run(v, 0, 10)
    east = v.status().east
    assert run(v, 10, 14.9) == []
    assert send(v, mavlink.MAVLink_command_long_message(SYS, 1, 20, 0, 0, 0, 0, 0, 0, 0, 0), 12.0) == []
    assert v.flight.mode is FlightMode.MISSION  # the RTL sent during the drop never arrived
    assert v.status().east > east + 40
    assert any(m.get_type() == "HEARTBEAT" for m in run(v, 14.9, 16.1))


def test_fuel_exhaustion_lands_where_it_is():
    v = make(burn_per_m=1.0, fuel_capacity=50.0)
    load(v, [wp(0, 200, 0)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    run(v, 0, 30)
    st = v.status()
    assert st.fuel == 0 and st.landed is Landed.ON_GROUND and st.east == pytest.approx(50.0, abs=1e-6)


def test_new_mission_in_flight_restarts_at_item_zero_and_set_current_jumps():
    v = make()
    load(v, [wp(0, 100, 0), wp(1, 200, 0)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    run(v, 0, 10)
    load(v, [wp(0, 0, 50), wp(1, 0, 100), wp(2, 0, 150)], now=10)
    assert v.flight.current == 0 and v.flight.mode is FlightMode.MISSION
    send(v, mavlink.MAVLink_mission_set_current_message(SYS, 1, 2), 10)
    msgs = run(v, 10, 40)
    assert reached(msgs) == [2]
    current = [m for m in msgs if m.get_type() == "MISSION_CURRENT"]
    assert current[0].seq == 2 and current[-1].mission_state == C.MISSION_STATE_COMPLETE
    out = send(v, mavlink.MAVLink_mission_set_current_message(SYS, 1, 7), 40)
    assert [m.get_type() for m, _ in out] == ["STATUSTEXT"]


def test_do_change_speed_item_changes_cruise_speed():
    v = make()
    speed = mavlink.MAVLink_mission_item_int_message(SYS, 1, 0, 2, C.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 20.0,
                                                     -1, 0, 0, 0, 0, 0)
    load(v, [speed, wp(1, 200, 0, alt=0.0)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    msgs = run(v, 0, 9.9)  # 200 m at 20 m/s (item at ground level: no climb)
    assert reached(msgs) == [0]
    assert reached(run(v, 9.9, 10.1)) == [1]


def test_garbage_decodes_to_nothing_the_vehicle_handles():
    v = make()
    frame = bytearray(encode(mavlink.MAVLink_command_long_message(SYS, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)))
    frame[-1] ^= 0xFF  # break the checksum
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    for msg in parser.parse_buffer(bytes(frame)) or []:
        assert v.handle(msg, GCS, 0) == []
    assert not v.flight.armed


def test_item_reached_comes_with_the_position_where_it_was_reached_whatever_the_tick():
    v = make()
    load(v, [wp(0, 100, 0), wp(1, 100, 100)])
    cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    cmd(v, C.MAV_CMD_MISSION_START)
    msgs = run(v, 0, 30, dt=7.0)  # ticks far coarser than the legs
    at = {}
    for prev, m in zip(msgs, msgs[1:]):
        if m.get_type() == "MISSION_ITEM_REACHED":
            assert prev.get_type() == "GLOBAL_POSITION_INT"
            at[m.seq] = (prev.lat, prev.lon, prev.time_boot_ms)
    for seq, (east, north, t_ms) in {0: (100, 0, 14_000), 1: (100, 100, 24_000)}.items():
        lat, lon = enu_to_geo(ORIGIN, east, north)
        assert abs(at[seq][0] - to_e7(lat)) <= 1 and abs(at[seq][1] - to_e7(lon)) <= 1
        assert abs(at[seq][2] - t_ms) <= 1  # 4 s climb to 20 m, then 100 m legs at 10 m/s


def test_a_retransmitted_command_is_acknowledged_again_not_executed_twice():
    v = make()
    assert cmd(v, C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
    takeoff = mavlink.MAVLink_command_long_message(SYS, 1, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, 0, 0, 25.0)
    assert [m.result for m, _ in send(v, takeoff, 0.0)] == [C.MAV_RESULT_ACCEPTED]
    run(v, 0, 1)  # climbing: a fresh take-off would now be refused
    retry = mavlink.MAVLink_command_long_message(SYS, 1, C.MAV_CMD_NAV_TAKEOFF, 1, 0, 0, 0, math.nan, 0, 0, 25.0)
    assert [m.result for m, _ in send(v, retry, 1.0)] == [C.MAV_RESULT_ACCEPTED]
    assert v.counters["command_duplicates"] == 1
    fresh = mavlink.MAVLink_command_long_message(SYS, 1, C.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, 0, 0, 25.0)
    assert [m.result for m, _ in send(v, fresh, 1.0)] == [C.MAV_RESULT_TEMPORARILY_REJECTED]

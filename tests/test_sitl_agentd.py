"""Our own client, ``agentd.autopilot.Autopilot``, flying a real ``sitl`` process over the onboard link."""

from __future__ import annotations

import asyncio

from agentd.autopilot import Autopilot, itinerary_to_items, mission_difference
from agentd.model.mission import GeoOrigin
from sitl.testing import SitlProcess

ORIGIN = GeoOrigin(lat=40.85, lon=14.27, alt=0.0)


def test_agentd_uploads_round_trips_flies_and_recalls_the_vehicle(tmp_path):
    sysid = 51
    with SitlProcess(sysid, "--home", "40.85,14.27,0", "--speedup", "20", "--burn-per-m", "0.01",
                     log_path=str(tmp_path / "sitl.log")) as sitl:

        async def fly() -> None:
            ap = Autopilot(f"udpin:127.0.0.1:{sitl.onboard_port}", origin=ORIGIN, source_system=sysid,
                           target_system=sysid, takeoff_altitude_m=30.0)
            reached: list[int] = []
            ap.on_reached(reached.append)
            try:
                await ap.connect(timeout=10)
                assert ap.flavour is not None and ap.flavour.value == "px4"
                items = itinerary_to_items([((0.0, 300.0), 10.0), ((300.0, 300.0), 0.0), ((300.0, 0.0), 0.0)],
                                           origin=ORIGIN, altitude_m=30.0, speed_mps=15.0)
                await ap.upload_mission(items, verify=True)  # uploads, then downloads and compares
                held = await ap.download_mission()
                assert mission_difference(items, held) is None and len(held) == len(items)
                await ap.start_mission()
                last = len(items) - 1
                t = await ap.wait_for(lambda t: t.last_reached == last, timeout=30)
                assert reached == list(range(len(items)))
                assert t.fuel is not None and t.fuel < 100.0  # fuel reported as battery
                assert abs(t.east - 300.0) < 1.0 and abs(t.north) < 1.0
                await ap.return_to_launch()
                t = await ap.wait_for(lambda t: t.landed is True and not t.armed, timeout=30)
                assert abs(t.east) < 1.0 and abs(t.north) < 1.0 and t.mode == "AUTO.RTL"
            finally:
                await ap.close()

        asyncio.run(fly())
        assert sitl.stop() == 0

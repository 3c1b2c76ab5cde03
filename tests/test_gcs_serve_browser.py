"""gcs serve in a real browser with a real fleet: 4 sitl + 4 agentd processes, real Zenoh, headless Chromium.

Everything is read from the page's DOM as an operator would see it: the fleet
panel's rows, the map's target circles, the confirmation dialog, the message
line. What the vehicles did is read back with ``gcs status --json``, a separate
GCS process. Screenshots go to the test's tmp dir; with
``GCS_SERVE_SCREENSHOT=path`` the page after the zone drawn on the map reached
the fleet is also copied there (how docs/gcs-serve.png is made).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from agentd.security import generate_keypair
from gcs.serve_testing import MissingBrowser, ServeProcess, chromium, open_page, quit_browser
from sitl.fleet import Fleet
from sitl.testing import wait_until

pytestmark = pytest.mark.fleet

MISSION = Path(__file__).resolve().parent.parent / "deploy" / "missions" / "example.yaml"
SPEEDUP = 8.0
ZONE = [(440, 470), (520, 470), (520, 520), (440, 520)]  # north-east, clear of the template's zones and targets

ROWS_JS = """return [...document.querySelectorAll('#vehicles tr')].map(tr => ({
  id: Number(tr.dataset.vehicle), lost: tr.dataset.lost === 'true', x: tr.dataset.x, y: tr.dataset.y,
  state: tr.querySelector('td.state').textContent, zones: tr.querySelector('td.zones').textContent}));"""
TARGETS_JS = """return Object.fromEntries([...document.querySelectorAll('#map circle.target')].map(
  c => [c.dataset.id, c.dataset.idleness === undefined || c.dataset.idleness === '' ? null : Number(c.dataset.idleness)]));"""
SCREEN_JS = """const svg = document.getElementById('map'), m = svg.getScreenCTM();
return arguments[0].map(([e, n]) => { const p = svg.createSVGPoint(); p.x = e; p.y = -n;
  const q = p.matrixTransform(m); return [q.x, q.y]; });"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory):
    work = tmp_path_factory.mktemp("serve")
    generate_keypair(work / "keys", "gcs")
    fleet = Fleet(mission=MISSION, workdir=work, vehicles=[1, 2, 3, 4], speedup=SPEEDUP,
                  trusted_keys=work / "keys" / "gcs.pub")
    try:
        browser = chromium(work / "chromium-profile")
    except MissingBrowser as e:
        pytest.fail(f"{e} (make setup installs them)")
    try:
        with fleet:
            connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
            with ServeProcess(["--listen", "127.0.0.1:0", "--key", str(work / "keys" / "gcs.key"),
                               "--mission", str(fleet.mission), "--fleet", fleet.fleet, *connect],  # keyed copy
                              work / "serve.log") as srv:
                yield fleet, srv, browser, work
                assert srv.stop(timeout=5.0) == 0, "gcs serve did not stop cleanly on SIGTERM with a page open"
    finally:
        quit_browser(browser)


def gcs_status(fleet: Fleet) -> dict[int, dict]:
    connect = [a for v in fleet.vehicles for a in ("--connect", fleet.endpoint(v))]
    r = subprocess.run([sys.executable, "-m", "gcs.cli", "--fleet", fleet.fleet, *connect, "--timeout", "3",
                        "status", "--json", "--mission", str(fleet.mission)], capture_output=True, text=True, timeout=30)
    # identity is on (the keyed copy lists a key per vehicle): a genuine daemon's signed reply must never be dropped
    assert "reply dropped" not in r.stderr and "unverified" not in r.stderr, r.stderr
    return {s["vehicle"]: s for s in json.loads(r.stdout)} if r.returncode == 0 else {}


def rows(browser) -> dict[int, dict]:
    return {r["id"]: r for r in browser.execute_script(ROWS_JS)}


def click_map(browser, points: list[tuple[float, float]]) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    chain = ActionChains(browser)
    builder = ActionBuilder(browser)
    for x, y in browser.execute_script(SCREEN_JS, [list(p) for p in points]):
        builder.pointer_action.move_to_location(int(round(x)), int(round(y))).click()
    builder.perform()
    chain.reset_actions()


def message(browser) -> str:
    return browser.find_element("id", "message").text


def confirm_dialog(browser) -> list[str]:
    """The lines of the confirmation dialog once it is open."""
    shown = wait_until(lambda: browser.find_element("id", "confirm").is_displayed(), 5, 0.05)
    assert shown, f"no confirmation dialog; message: {message(browser)!r}"
    return [li.text for li in browser.find_elements("css selector", "#confirm-list li")]


def test_live_map_in_a_real_browser(setup) -> None:
    fleet, srv, browser, work = setup
    try:
        live_map_checks(fleet, srv, browser, work)
    except BaseException:
        # what the operator would have seen, and what the server said, for whoever reads the failure
        browser.save_screenshot(str(work / "failure.png"))
        print(f"page message: {message(browser)!r}; rows: {rows(browser)}; screenshot {work / 'failure.png'}")
        print("gcs serve said:\n" + "\n".join((work / "serve.log").read_text().splitlines()[-10:])
              + (work / "serve.err").read_text()[-3000:])
        raise


def live_map_checks(fleet: Fleet, srv: ServeProcess, browser, work: Path) -> None:
    by = "id"
    opened = time.monotonic()
    open_page(browser, srv.url)
    # four vehicles shown, each with a position, then each one seen somewhere else
    first = wait_until(lambda: (r := rows(browser)) and len(r) == 4 and all(v["x"] for v in r.values()) and r, 30, 0.1)
    assert first and sorted(first) == [1, 2, 3, 4], f"vehicles on the page: {rows(browser)}"
    print(f"page load to 4 vehicles shown: {time.monotonic() - opened:.2f} s")
    moved = wait_until(lambda: all((r := rows(browser))[v]["x"] != first[v]["x"] or r[v]["y"] != first[v]["y"]
                                   for v in first), 20, 0.2)
    assert moved, f"positions did not change: {first} -> {rows(browser)}"

    # a target's idleness drops: a vehicle observed it (idleness only grows otherwise)
    before = browser.execute_script(TARGETS_JS)
    assert len(before) == 8 and all(v is not None for v in before.values()), before
    dropped = wait_until(lambda: [t for t, v in browser.execute_script(TARGETS_JS).items() if v < before[t]], 30, 0.2)
    assert dropped, f"no target's idleness dropped: {before} -> {browser.execute_script(TARGETS_JS)}"
    browser.save_screenshot(str(work / "01-flying.png"))

    # bad input: refused on the page, no dialog, nothing sent
    browser.find_element(by, "draw-nfz").click()
    click_map(browser, ZONE[:2])
    browser.find_element(by, "zone-id").send_keys("bad-zone")
    browser.find_element(by, "draw-send").click()
    assert wait_until(lambda: "refused" in message(browser), 5, 0.05), message(browser)
    assert "expected 3 to 64 points, got 2" in message(browser) and not browser.find_element(by, "confirm").is_displayed()
    click_map(browser, ZONE[2:])
    vehicle = browser.find_element(by, "zone-vehicle")
    vehicle.clear()
    vehicle.send_keys("9")
    browser.find_element(by, "draw-send").click()
    assert wait_until(lambda: "vehicle 9 is not in this fleet" in message(browser), 5, 0.05), message(browser)
    browser.save_screenshot(str(work / "02-refused.png"))
    cursor = browser.find_element(by, "cursor").text  # the last click's point, in metres and lat/lon
    m = re.match(r"E (-?\d+) m, N (-?\d+) m · (\d+\.\d+), (\d+\.\d+)", cursor)
    assert m and abs(int(m[1]) - 440) <= 3 and abs(int(m[2]) - 520) <= 3, cursor
    assert abs(float(m[3]) - 40.85468) < 1e-4 and abs(float(m[4]) - 14.27522) < 1e-4, cursor  # as agentd.geo has it
    assert len(browser.find_element(by, "tl-eci").get_attribute("points").split()) > 2  # the ECI timeline

    # the same drawing, for all vehicles, with a good id: the dialog lists the four, and the zone reaches them
    vehicle.clear()
    vehicle.send_keys("all")
    zone_id = browser.find_element(by, "zone-id")
    zone_id.clear()
    zone_id.send_keys("ui-zone")
    browser.find_element(by, "draw-send").click()
    lines = confirm_dialog(browser)
    assert [ln.split()[1] for ln in lines] == ["1", "2", "3", "4"] and all("adds no-fly zone ui-zone" in ln for ln in lines)
    browser.save_screenshot(str(work / "03-confirm.png"))
    browser.find_element(by, "confirm-ok").click()
    assert wait_until(lambda: message(browser).startswith("sent: nfz_add"), 10, 0.05), message(browser)
    held = wait_until(lambda: (s := gcs_status(fleet)) and all("ui-zone" in (s.get(v, {}).get("constraints") or [])
                                                                 for v in fleet.vehicles), 20, 0.5)
    assert held, f"zones in force: {[(v, s.get('constraints')) for v, s in gcs_status(fleet).items()]}"
    assert all("bad-zone" not in (s.get("constraints") or []) for s in gcs_status(fleet).values())
    assert wait_until(lambda: all("ui-zone" in r["zones"] for r in rows(browser).values()), 10, 0.1), rows(browser)
    assert wait_until(lambda: browser.find_elements("css selector", "#zones li[data-id='ui-zone']"), 10, 0.1)

    # RTL one vehicle: the dialog lists only it, its row shows RTL; resume clears it
    browser.find_element("css selector", "#vehicles tr[data-vehicle='3'] button[data-act='rtl']").click()
    lines = confirm_dialog(browser)
    assert len(lines) == 1 and lines[0].startswith("vehicle 3 returns to launch"), lines
    browser.find_element(by, "confirm-ok").click()
    assert wait_until(lambda: "RTL" in rows(browser)[3]["state"], 10, 0.1), rows(browser)
    assert not any("RTL" in r["state"] for v, r in rows(browser).items() if v != 3)
    browser.find_element("css selector", "#vehicles tr[data-vehicle='3'] button[data-act='resume']").click()
    confirm_dialog(browser)
    browser.find_element(by, "confirm-ok").click()
    assert wait_until(lambda: "RTL" not in rows(browser)[3]["state"], 10, 0.1), rows(browser)
    browser.save_screenshot(str(work / "04-zone-added.png"))
    if dest := os.environ.get("GCS_SERVE_SCREENSHOT"):
        shutil.copyfile(work / "04-zone-added.png", dest)

    # a killed vehicle is shown as lost within 2 s
    proc = fleet.agents[4]
    os.killpg(proc.pid, signal.SIGKILL)
    killed = time.monotonic()
    assert wait_until(lambda: rows(browser)[4]["lost"], 5, 0.05), rows(browser)
    lost_after = time.monotonic() - killed
    print(f"killed vehicle shown lost after {lost_after:.2f} s")
    assert lost_after <= 2.0
    assert "LOST" in rows(browser)[4]["state"] and not any(r["lost"] for v, r in rows(browser).items() if v != 4)
    browser.save_screenshot(str(work / "05-lost.png"))
    proc.wait(5)
    fleet.agents.pop(4)


def get(url: str, headers: dict[str, str] | None = None) -> int:
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def test_non_loopback_bind_refuses_requests_without_the_token(setup) -> None:
    fleet, _, _, work = setup
    with ServeProcess(["--listen", "0.0.0.0:0", "--mission", str(MISSION), "--fleet", fleet.fleet,
                       "--connect", fleet.endpoint(1)], work / "serve-lan.log") as srv:
        token = srv.generated_token
        assert token and f"token={token}" in srv.url
        base = srv.base.replace("0.0.0.0", "127.0.0.1")
        assert get(base) == 401 and get(base + "app.js") == 401 and get(base + "ws") == 401
        assert get(base + "?token=not-the-right-one-at-all") == 401
        assert get(base + f"?token={token}") == 200
        assert get(base + "app.js", {"Authorization": f"Bearer {token}"}) == 200

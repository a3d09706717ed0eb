"""The tablet page in Debian's headless Chromium (Playwright with the system browser)
against the real daemon of the simulated robot (`python -m app run --sim --ui`, a
subprocess on free loopback ports), logged in as the configured tablet user.

In order, on one robot: log in and see the state stream; mark the object on the table
view; send a pick and follow it to its end (the page shows exactly the daemon's final
state); a second pick e-stopped mid-motion (the arm and the base stop — checked on the
drivers' own streams — and the page shows the latch), release; a third pick canceled; a
cut link (a TCP relay between browser and page) shows `disconnected`, then recovers.
Each screen is saved under out/ui/. Missing Chromium FAILS (never skips).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from playwright.sync_api import Page, sync_playwright

from app.harness import wait_until
from app.ui.live import (
    LinkProxy,
    Samples,
    SimDaemon,
    arm_moving,
    arm_still_at,
    base_still_at,
    chromium,
)

OUT = Path(__file__).resolve().parents[2] / "out" / "ui"
USER, PASSWORD = "tablet", "tablet-secret-1"
FINAL = ("succeeded", "aborted", "canceled")
TIMEOUT_MS = 20_000


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimDaemon]:
    d = SimDaemon(tmp_path_factory.mktemp("ui-sim"), time_scale=4.0, user=USER,
                  password=PASSWORD, pick={"model_retries": 0})  # a pick ends in one orbit
    try:
        wait_until(lambda: (s := d.query("sim/world")) and s, 60.0, "the simulated world")
        yield d
    finally:
        d.close()


@pytest.fixture(scope="module")
def proxy(robot: SimDaemon) -> Iterator[LinkProxy]:
    p = LinkProxy(int(robot.url.rstrip("/").rsplit(":", 1)[1]))
    yield p
    p.close()


@pytest.fixture(scope="module")
def page(robot: SimDaemon, proxy: LinkProxy) -> Iterator[Page]:
    OUT.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        browser = chromium(pw)  # LiveError (a failure) when Chromium is missing
        ctx = browser.new_context(viewport={"width": 1280, "height": 800},
                                  device_scale_factor=1, has_touch=True)
        pg = ctx.new_page()
        pg.set_default_timeout(TIMEOUT_MS)
        pg.goto(f"http://127.0.0.1:{proxy.port}/")
        yield pg
        ctx.close()
        browser.close()


def tid(page: Page, name: str) -> Any:
    return page.get_by_test_id(name)


def text(page: Page, name: str) -> str:
    return tid(page, name).inner_text().strip()


def shot(page: Page, name: str) -> None:
    page.screenshot(path=str(OUT / f"{name}.png"))


def wait_text(page: Page, name: str, values: tuple[str, ...], timeout: float = 20.0) -> str:
    return wait_until(lambda: (t := text(page, name)) in values and t, timeout,
                    f"{name} to show one of {values} (shows {text(page, name)!r})")


def tap_map(page: Page, canvas: str, x: float, y: float) -> None:
    cx, cy = page.evaluate(f"window.uiProbe.mapToClient({canvas!r}, {x}, {y})")
    page.mouse.click(cx, cy)


def pick_from_page(page: Page, robot: SimDaemon) -> str:
    """Send the marked pick from the page; the task id of the accepted reply."""
    tid(page, "tab-pick").click()
    before = page.evaluate("window.uiProbe.lastTask || null")
    tid(page, "send-pick").click()
    task = wait_until(lambda: (t := page.evaluate("window.uiProbe.lastTask || null")) != before
                      and t, 10.0, "the pick's reply on the page")
    wait_until(lambda: tid(page, "task-state").get_attribute("data-task") == task, 10.0,
               "the page following the new task")
    return str(task)


def test_login_and_state_stream(page: Page, robot: SimDaemon) -> None:
    tid(page, "login-user").wait_for(state="visible")
    assert text(page, "connection") == "disconnected"  # nothing shown before the login
    shot(page, "login")
    tid(page, "login-user").fill(USER)
    tid(page, "login-password").fill(PASSWORD)
    tid(page, "login-submit").click()
    wait_text(page, "connection", ("connected",))
    wait_text(page, "mode", ("idle",))
    first = page.evaluate("window.uiProbe.lastStamp")
    wait_until(lambda: page.evaluate("window.uiProbe.lastStamp") != first, 5.0,
             "a newer state sample on the page")
    assert robot.state()["mode"] == text(page, "mode")
    wait_until(lambda: "V" in text(page, "battery"), 5.0, "the battery")
    wait_until(lambda: "rad" in text(page, "arm"), 5.0, "the arm's joints")
    shot(page, "robot")


def test_mark_object_on_the_table_view(page: Page, robot: SimDaemon) -> None:
    obj = robot.world()["objects"][0]["position"]
    tid(page, "tab-pick").click()
    tap_map(page, "table-view", obj[0], obj[1])
    marked = text(page, "pick-text")
    xy = [float(v) for v in marked.split("(", 1)[1].split(")", 1)[0].split(",")[:2]]
    assert math.dist(xy, obj[:2]) < 0.01, (marked, obj)  # one canvas pixel ≈ 2.3 mm
    assert tid(page, "send-pick").is_enabled()
    tid(page, "refresh-view").click()  # camera/view: a fresh wrist image from the daemon
    wait_until(lambda: (tid(page, "camera").get_attribute("src") or "").startswith(
        "data:image/png"), 15.0, "the fresh camera image")
    shot(page, "pick")


def test_estop_mid_pick_latches_and_release(page: Page, robot: SimDaemon) -> None:
    arm = Samples(robot.session, robot.key("arm/state"))
    odom = Samples(robot.session, robot.key("base/odom"))
    try:
        task = pick_from_page(page, robot)
        def moving_or_ended() -> str | None:
            if arm_moving(arm):
                return "moving"
            st = robot.query(f"task/status/{task}") or {}
            return f"ended {st}" if st.get("state") in FINAL else None

        why = wait_until(moving_or_ended, 90.0, "the arm moving in the pick", period=0.02)
        assert why == "moving", f"the pick {why} before the arm moved"
        t_tap = time.time()
        tid(page, "estop").tap()
        wait_text(page, "mode", ("estop",), 5.0)
        assert tid(page, "estop-latched").is_visible()
        t_arm = wait_until(lambda: arm_still_at(arm, t_tap), 5.0, "the arm still")
        t_base = wait_until(lambda: base_still_at(odom, t_tap), 5.0, "the base still")
        time.sleep(1.0)  # and it stays still: encoders unchanged, world unchanged
        enc = {tuple(m["encoders"]) for t, m in arm.since(max(t_arm, t_base) + 0.2)}
        assert len(enc) == 1, f"the arm moved after the e-stop: {len(enc)} positions"
        w1 = robot.world()
        time.sleep(0.5)
        w2 = robot.world()
        assert math.dist([w1["base"]["x"], w1["base"]["y"]],
                         [w2["base"]["x"], w2["base"]["y"]]) < 1e-3
        final = wait_until(lambda: (s := robot.query(f"task/status/{task}")) and
                         s["state"] in FINAL and s, 10.0, "the task ended by the e-stop")
        assert final["state"] == "aborted" and final["error"] == "estop"
        wait_text(page, "task-state", ("aborted",))
        shot(page, "estop")
        time.sleep(1.0)  # latched: still engaged without a release
        assert text(page, "mode") == "estop"
        assert robot.state()["mode"] == "estop"
        tid(page, "release").click()
        wait_text(page, "mode", ("idle",), 5.0)
        assert not tid(page, "estop-latched").is_visible()
    finally:
        arm.close()
        odom.close()


def test_cancel_from_the_page(page: Page, robot: SimDaemon) -> None:
    task = pick_from_page(page, robot)
    tid(page, "tab-robot").click()
    tid(page, "cancel").click()
    wait_text(page, "task-state", ("canceled",), 10.0)
    assert (robot.query(f"task/status/{task}") or {}).get("state") == "canceled"
    wait_text(page, "mode", ("idle",))


def test_pick_followed_to_its_end(page: Page, robot: SimDaemon) -> None:
    task = pick_from_page(page, robot)
    tid(page, "tab-follow").click()
    wait_until(lambda: page.locator("#orbit img").count() > 0 or
               (robot.query(f"task/status/{task}") or {}).get("state") in FINAL, 90.0,
               "an orbit image or the task's end")
    shot(page, "follow")
    if page.locator("#orbit img").count() > 0:  # tap where the object's foot is in an
        obj = robot.world()["objects"][0]["position"]  # orbit image (its pose as believed)
        # once the pick is over: each new wrist image (the orbit's, the re-correction's)
        # replaces the one on the Pick screen, and a tap resolved on a newer image than the
        # one measured here lands elsewhere
        wait_until(lambda: (robot.query(f"task/status/{task}") or {}).get("state") in FINAL,
                   150.0, "the pick's end")
        camera = tid(page, "camera")
        # the newest orbit image whose view has the object's foot inside it (a close view
        # may show only its top); a click shows it on the Pick screen
        for i in range(page.locator("#orbit img").count()):
            tid(page, "tab-follow").click()
            page.locator("#orbit img").nth(i).click()
            meta = json.loads(camera.get_attribute("data-meta") or "{}")
            pose = np.asarray(meta["map_from_camera"], float).reshape(4, 4)
            local = pose[:3, :3].T @ (np.asarray(obj, float) - pose[:3, 3])
            u = meta["fx"] * local[0] / local[2] + meta["cx"]
            v = meta["fy"] * local[1] / local[2] + meta["cy"]
            if local[2] > 0 and 5 <= u < meta["width"] - 5 and 5 <= v < meta["height"] - 5:
                break
        else:
            pytest.fail(f"no orbit image shows the object's foot at {obj}")
        box = camera.bounding_box()
        before = text(page, "pick-text")
        page.mouse.click(box["x"] + (u + 0.5) * box["width"] / meta["width"],
                         box["y"] + (v + 0.5) * box["height"] / meta["height"])
        wait_until(lambda: text(page, "pick-text") != before, 10.0, "the tap's table point")
        marked = text(page, "pick-text")
        xy = [float(v) for v in marked.split("(", 1)[1].split(")", 1)[0].split(",")[:2]]
        assert math.dist(xy, obj[:2]) < 0.08, (marked, obj)
        shot(page, "pick-on-image")
        tid(page, "tab-follow").click()
    final = wait_until(lambda: (s := robot.query(f"task/status/{task}")) and
                       s["state"] in FINAL and s, 150.0, "the pick's end")
    wait_text(page, "task-state", (final["state"],), 10.0)
    assert text(page, "stage") == final["stage"]
    assert final["message"] in page.locator("#follow-message").inner_text()
    wait_text(page, "mode", ("idle",))
    shot(page, "follow-end")
    tid(page, "tab-history").click()
    wait_until(lambda: task in page.locator("#history").inner_text(), 10.0, "the history row")
    assert page.locator("#history tr").count() >= 3
    shot(page, "history")


def _model_pixels(page: Page) -> list[int]:
    return page.evaluate("""() => { const c = document.getElementById('model');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        const out = [];
        for (let i = 0; i < d.length; i += 4 * 97) out.push(d[i] + d[i + 1] + d[i + 2] + d[i + 3]);
        return out; }""")


def test_model_with_grasp_drawn_and_turned(page: Page, robot: SimDaemon) -> None:
    """The model view, fed a `task/model/<task>` sample in the daemon's format (a 60 mm
    cube of points and a grasp across it; the simulated pick rarely gets that far here)."""
    import json

    import numpy as np

    g = np.linspace(-0.03, 0.03, 7)
    cube = np.array([[x, y, z] for x in g for y in g for z in g
                     if max(abs(x), abs(y), abs(z)) > 0.029]) + [0.9, -0.1, 0.43]
    pose = np.eye(4)
    pose[:3, 3] = [0.9, -0.1, 0.43]
    tid(page, "tab-follow").click()
    blank = _model_pixels(page)
    robot.session.put(robot.key("task/model/t-ui-model"), json.dumps(
        {"task": "t-ui-model", "points": cube.round(4).tolist(),
         "grasp": {"pose": pose.tolist(), "width": 0.06, "F": 0.5}}))
    wait_until(lambda: _model_pixels(page) != blank, 10.0, "the model drawn")
    drawn = _model_pixels(page)
    box = tid(page, "model").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 80, y + 30, steps=5)
    page.mouse.up()
    assert _model_pixels(page) != drawn  # turned
    shot(page, "model")


def test_dropped_link_says_disconnected_and_recovers(page: Page, proxy: LinkProxy) -> None:
    tid(page, "tab-robot").click()
    wait_text(page, "connection", ("connected",))
    proxy.cut(True)
    wait_text(page, "connection", ("disconnected",), 5.0)
    assert text(page, "mode") == "unknown"  # never the last mode shown as live
    shot(page, "disconnected")
    time.sleep(1.5)
    proxy.cut(False)
    wait_text(page, "connection", ("connected",), 15.0)  # re-logged-in by itself
    wait_text(page, "mode", ("idle",))


def test_portrait_tablet_layout(page: Page) -> None:
    page.set_viewport_size({"width": 800, "height": 1280})
    tid(page, "tab-pick").click()
    for name in ("estop", "release", "send-pick", "mark-object", "cancel", "tab-history"):
        box = tid(page, name).bounding_box() if name != "cancel" else None
        if box is not None:  # ≥ 9 mm: 34 CSS px at the CSS 96 px/in
            assert box["height"] >= 34 and box["width"] >= 34, (name, box)
    shot(page, "pick-portrait")
    page.set_viewport_size({"width": 1280, "height": 800})

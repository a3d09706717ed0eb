"""The real simulated robot with its tablet page, and Debian's Chromium to look at it: what
the browser tests (tests/ui) and the page's benchmark (`python -m app.ui.bench`) share
(docs/ui.md "Tests" and "Measured").

`SimDaemon` runs `python -m app run --sim --ui` as a subprocess on free loopback ports
(its Zenoh endpoint and the page's URL are its first two stdout lines) and opens a Zenoh
session to it for the world's truth (`sim/world`) and the drivers' streams. `chromium()`
starts the system Chromium headless through Playwright (nothing is downloaded). `LinkProxy`
is a TCP relay between the browser and the page's port that can cut every connection, to
test a real dropped link. Every wait has its own deadline.
"""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from app.harness import free_endpoint, wait_until

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run",
                 "--disable-quic"]
REPO = Path(__file__).resolve().parents[2]


class LiveError(RuntimeError):
    """The simulated robot or the browser could not be started or did not answer."""


class SimDaemon:
    """`python -m app run --sim --ui` in a subprocess, and a Zenoh session to it."""

    def __init__(self, workdir: Path, time_scale: float = 4.0, user: str | None = None,
                 password: str | None = None, robot: str = "sim",
                 start_timeout: float = 90.0, pick: dict[str, int | float] | None = None
                 ) -> None:
        self.robot = robot
        workdir.mkdir(parents=True, exist_ok=True)
        cmd = [sys.executable, "-m", "app", "run", "--sim", "--ui", "--robot", robot,
               "--time-scale", str(time_scale), "--listen", free_endpoint(),
               "--ui-port", free_endpoint().rsplit(":", 1)[1],
               "--journal", str(workdir / "journal.sqlite")]
        text = "" if user is None else f'[ui]\nuser = "{user}"\npassword = "{password or ""}"\n'
        if pick:  # [pick] settings (docs/app.md), e.g. fewer re-orbits to keep a test short
            text += "[pick]\n" + "".join(f"{k} = {v}\n" for k, v in pick.items())
        if text:
            cfg = workdir / "robot.toml"
            cfg.write_text(text)
            cmd += ["--config", str(cfg)]
        self.stderr_path = workdir / "daemon.stderr"
        self._err = open(self.stderr_path, "wb")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=self._err,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        try:
            self.endpoint = self._line(start_timeout)
            self.url = self._line(30.0)
            conf = zenoh.Config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("connect/endpoints", json.dumps([self.endpoint]))
            conf.insert_json5("scouting/multicast/enabled", "false")
            self.session = zenoh.open(conf)
        except BaseException:
            self.close()
            raise

    def _line(self, timeout: float) -> str:
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        line = self.proc.stdout.readline().decode().strip() if ready else ""
        if not line:
            tail = self.stderr_path.read_text(errors="replace")[-1500:]
            raise LiveError(f"the simulated robot printed no line within {timeout:g} s "
                            f"(exit {self.proc.poll()}); its stderr ends:\n{tail}")
        return line

    def key(self, rel: str) -> str:
        return f"robot/{self.robot}/{rel}"

    def query(self, rel: str, body: dict[str, Any] | None = None, timeout: float = 5.0
              ) -> dict[str, Any] | None:
        """The JSON of the first ok reply of `robot/NAME/<rel>`, None if none."""
        for r in self.session.get(self.key(rel), payload=json.dumps(body or {}),
                                  timeout=timeout):
            if r.ok is not None:
                return json.loads(r.ok.payload.to_bytes())
        return None

    def state(self, timeout: float = 5.0) -> dict[str, Any]:
        """The daemon's next `state` sample (a put stream, not a queryable)."""
        got: list[dict[str, Any]] = []
        sub = self.session.declare_subscriber(
            self.key("state"), lambda smp: got.append(json.loads(smp.payload.to_bytes())))
        try:
            wait_until(lambda: got, timeout, "a state sample")
        finally:
            sub.undeclare()
        return got[0]

    def world(self) -> dict[str, Any]:
        got = self.query("sim/world")
        if got is None:
            raise LiveError("the simulated world does not answer sim/world")
        return got

    def close(self) -> None:
        s = getattr(self, "session", None)
        if s is not None:
            s.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self._err.close()


class Samples:
    """Every sample of one JSON stream as (receive wall time s, message)."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.items: list[tuple[float, dict[str, Any]]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        try:
            msg = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            self.items.append((time.time(), msg))

    def since(self, t0: float) -> list[tuple[float, dict[str, Any]]]:
        with self._lock:
            return [s for s in self.items if s[0] >= t0]

    def close(self) -> None:
        self._sub.undeclare()


def arm_still_at(arm: Samples, t0: float) -> float | None:
    """The receive time of the first arm state after `t0` whose encoders equal the next
    sample's (the node publishes at 50 Hz), None if not yet."""
    s = arm.since(t0)
    for a, b in zip(s, s[1:], strict=False):
        if a[1].get("encoders") == b[1].get("encoders"):
            return a[0]
    return None


def _still(m: dict[str, Any]) -> bool:
    return abs(float(m.get("v", 0.0))) < 0.005 and abs(float(m.get("w", 0.0))) < 0.01


def base_moving_at(odom: Samples, t0: float) -> bool:
    """Whether the last odometry before `t0` showed the base moving."""
    before = [m for t, m in odom.since(t0 - 0.5) if t < t0]
    return bool(before) and not _still(before[-1])


def base_still_at(odom: Samples, t0: float) -> float | None:
    """`t0` if the base was not moving then, else the receive time of the first odometry
    after `t0` with |v| < 5 mm/s and |w| < 0.01 rad/s (10 Hz); None if not yet."""
    if not base_moving_at(odom, t0):
        return t0
    return next((t for t, m in odom.since(t0) if _still(m)), None)


def arm_moving(arm: Samples) -> bool:
    s = arm.since(time.time() - 0.15)
    return len(s) >= 2 and s[-1][1].get("encoders") != s[0][1].get("encoders")


def chromium(playwright: Any) -> Any:
    """Debian's Chromium, headless, through Playwright (LiveError if it is not installed)."""
    if not Path(CHROMIUM).is_file():
        raise LiveError(f"{CHROMIUM} is missing: install it with `scripts/setup.sh --browser` "
                        "(Debian package chromium)")
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True,
                                      args=CHROMIUM_ARGS)


class LinkProxy:
    """A TCP relay 127.0.0.1:port → target port; `cut(True)` closes every connection and
    refuses new ones (a dropped Wi-Fi link), `cut(False)` accepts again."""

    def __init__(self, target_port: int) -> None:
        self.target = target_port
        self._srv = socket.socket()
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", 0))
        self._srv.listen(32)
        self.port = int(self._srv.getsockname()[1])
        self._conns: list[socket.socket] = []
        self._lock = threading.Lock()
        self._cut = False
        self._closed = False
        threading.Thread(target=self._accept, daemon=True, name="link-proxy").start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                c, _ = self._srv.accept()
            except OSError:
                return
            if self._cut:
                c.close()
                continue
            try:
                u = socket.create_connection(("127.0.0.1", self.target), 5.0)
            except OSError:
                c.close()
                continue
            with self._lock:
                self._conns += [c, u]
            for a, b in ((c, u), (u, c)):
                threading.Thread(target=self._pipe, args=(a, b), daemon=True).start()

    def _pipe(self, a: socket.socket, b: socket.socket) -> None:
        try:
            while True:
                data = a.recv(65536)
                if not data:
                    break
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass

    def cut(self, on: bool) -> None:
        self._cut = on
        if on:
            with self._lock:
                conns, self._conns = self._conns, []
            for s in conns:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                    s.close()
                except OSError:
                    pass

    def close(self) -> None:
        self._closed = True
        self.cut(True)
        self._srv.close()

"""robot.toml and the command lines: the example loads, bad values are named in one line,
`app run` exits 2 on a bad configuration, the client exits 2 with nobody to answer."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.config import ConfigError, load

EXAMPLE = Path(__file__).resolve().parents[2] / "app" / "robot.example.toml"


def test_the_example_configuration_loads():
    c = load(EXAMPLE)
    assert c.robot == "robot1" and c.tick_hz == 20.0 and c.base and c.camera
    assert c.settings.timeouts["orbit"] == 240.0


@pytest.mark.parametrize("text,named", [
    ("[robot]\nname = 'a/b'\n", "robot.name"),
    ("[daemon]\ntick_hz = 5\n", "daemon.tick_hz"),
    ("[daemon]\ntick_hz = true\n", "daemon.tick_hz"),
    ("[arm]\nmount = [0, 0, 0]\n", "arm.mount"),
    ("[arm]\nhome = [0, 9, 0, 0, 0]\n", "arm.home"),
    ("[camera]\ntool_from_camera = [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n",
     "camera.tool_from_camera"),
    ("[zenoh]\nlisten = ['localhost']\n", "localhost"),
    ("[pick.timeouts]\nfly = 3\n", "pick.timeouts.fly"),
    ("[weird]\n", "weird"),
    ("not toml [", "not TOML"),
])
def test_bad_configuration_is_named(tmp_path, text, named):
    p = tmp_path / "robot.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load(p)
    assert named in str(err.value) and "\n" not in str(err.value)


def _run(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_run_with_a_bad_configuration_exits_2(tmp_path):
    p = tmp_path / "robot.toml"
    p.write_text("[daemon]\ntick_hz = 1000\n")
    r = _run("app", "run", "--config", str(p))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0
    assert "daemon.tick_hz" in r.stderr
    r = _run("app", "run")
    assert r.returncode == 2 and "--config" in r.stderr


def test_client_with_nobody_to_answer_exits_2():
    from app.harness import free_endpoint

    r = _run("app.client", "--robot", "nobody", "--connect", free_endpoint(), "--timeout",
             "0.5", "estop", "on")
    assert r.returncode == 2 and "no answer" in r.stderr


def test_sim_with_ui_prints_endpoint_then_url(tmp_path):
    """`app run --sim --ui`: the first line is the Zenoh endpoint, the second the page."""
    import urllib.request

    from app import procs

    proc = procs.spawn("app", ["run", "--sim", "--ui", "--robot", "u1", "--journal",
                               str(tmp_path / "j.sqlite")])
    try:
        endpoint = procs.first_line(proc, "daemon", 120.0)
        url = procs.first_line(proc, "ui", 60.0)
        assert endpoint.startswith("tcp/127.0.0.1:") and url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=10) as page:
            assert page.status == 200 and b"<" in page.read(200)
    finally:
        procs.stop(proc)

"""``quadsat fly-loop`` against ``quadsat vehicle-sim`` as separate processes on loopback: a killed vehicle and Ctrl-C.

Every process is bounded (``--duration``, ``timeout``) and killed at the end; figures are printed.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_fly_loop import free_port, short_spec

ROOT = Path(__file__).resolve().parents[1]


def quadsat(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "server.cli", *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs)


def wait_for(process: subprocess.Popen, text: str, limit_s: float) -> list[str]:
    """Lines of ``process``'s stderr up to one containing ``text`` (fails after ``limit_s``)."""
    lines: list[str] = []
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        line = process.stderr.readline()
        if not line:
            if process.poll() is not None:
                break
            continue
        lines.append(line)
        if text in line:
            return lines
    pytest.fail(f"no {text!r} within {limit_s} s: {''.join(lines)}")


@pytest.fixture
def loop_processes(tmp_path):
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps(short_spec()))
    port = free_port()
    started: list[subprocess.Popen] = []

    def start(*fly_args: str):
        vehicle = quadsat("vehicle-sim", str(spec), "--mavlink", f"udpout:127.0.0.1:{port}", "--duration", "90")
        started.append(vehicle)
        fly = quadsat("fly-loop", str(spec), "--link", "mavlink", "--connection", f"udpin:127.0.0.1:{port}",
                      "--takeoff-s", "1", "--approach-s", "2", "--settle-s", "0.5", "--land-wait-s", "3",
                      "--connect-timeout", "60", "--out", str(tmp_path / "R.json"), *fly_args)
        started.append(fly)
        return vehicle, fly

    yield start, tmp_path
    for p in started:
        if p.poll() is None:
            p.kill()
        p.communicate(timeout=10)


def test_killing_the_vehicle_lands_and_exits_non_zero_with_the_reason(loop_processes):
    start, tmp_path = loop_processes
    vehicle, fly = start()
    wait_for(fly, "emulation start", 120)
    time.sleep(1.0)
    vehicle.send_signal(signal.SIGKILL)
    killed = time.monotonic()
    _, err = fly.communicate(timeout=60)
    assert fly.returncode == 1, err
    assert "pose lost" in err
    result = json.loads((tmp_path / "R.json").read_text())
    assert result["abort"] == "pose_lost" and result["outcome"] == "aborted"
    events = {e["event"].split(":")[0]: e["t_s"] for e in result["events"]}
    assert "LAND sent" in events
    age = float(result["reason"].split(" s old")[0].rsplit(" ", 1)[1])
    print(f"LAND sent {events['LAND sent'] - events['stop'] + age:.3f} s after the last pose arrived "
          f"(pose-age limit 0.25 s); fly-loop exited {time.monotonic() - killed:.2f} s after the kill")
    assert result["emulation"]["complete"] is False  # the emulation block says the flight stopped early


def test_ctrl_c_lands_and_exits_130(loop_processes):
    start, tmp_path = loop_processes
    vehicle, fly = start()
    wait_for(fly, "emulation start", 120)
    time.sleep(0.5)
    fly.send_signal(signal.SIGINT)
    _, err = fly.communicate(timeout=60)
    assert fly.returncode == 130, err
    result = json.loads((tmp_path / "R.json").read_text())
    assert result["abort"] == "interrupted"
    assert any(e["event"] == "LAND sent" for e in result["events"])
    lines = wait_for(vehicle, "AUTO.LAND", 10)
    assert any("MAV_CMD_NAV_LAND" in line for line in lines)

"""The base link (UDP datagrams to a real socket, dry run, action mapping) and the watchdog."""

import json
import os
import signal
import socket
import threading

import numpy as np
import pytest

from jaxiil.deploy.base import BaseCommand, DryRunBase, UdpBase, Workspace, make_base
from jaxiil.deploy.watchdog import Watchdog
from jaxiil.errors import InputError


@pytest.fixture
def bridge():
    """A UDP socket standing in for the manipulator bridge."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(10.0)
    yield sock
    sock.close()


def test_udp_base_sends_json_targets_and_stops(bridge):
    base = UdpBase(*bridge.getsockname())
    base.open()
    base.move_to(1.5, np.array([0.1, -0.05, 0.0]))
    base.stop()
    base.close()
    msgs = [json.loads(bridge.recv(2048)) for _ in range(5)]
    assert msgs[0] == {"type": "hello", "seq": 0}
    assert msgs[1] == {"type": "target", "t": 1.5, "position": [0.1, -0.05, 0.0], "seq": 1}
    assert [m["type"] for m in msgs[2:]] == ["stop"] * 3  # repeated: UDP may drop one
    assert [m["seq"] for m in msgs] == [0, 1, 2, 3, 4]


def test_dry_run_records_and_adapter_names():
    base = make_base("dry-run")
    assert isinstance(base, DryRunBase)
    base.move_to(0.0, np.array([0.0, 0.1, 0.0]))
    base.stop()
    assert base.targets[0][1].tolist() == [0.0, 0.1, 0.0] and base.stops == 1
    with pytest.raises(InputError, match="'ros' is not"):
        make_base("ros")


def test_velocity_mode_integrates_and_clips_to_the_workspace():
    cmd = BaseCommand("velocity", max_speed=0.1, workspace=Workspace(x=(-0.15, 0.15)))
    p = [cmd.update(np.array([1.0, -0.5]), period_s=1.0) for _ in range(3)]
    np.testing.assert_allclose(p[0], [0.1, -0.05, 0.0])
    # x stops at its limit 0.15; y, at -0.05 a step, is still inside the default ±0.25
    np.testing.assert_allclose(p[2], [0.15, -0.15, 0.0])


def test_position_mode_maps_actions_onto_the_workspace():
    cmd = BaseCommand("position", 0.0, Workspace(x=(-0.1, 0.2), y=(-0.3, 0.3)))
    np.testing.assert_allclose(cmd.update(np.array([1.0, -1.0]), 1.0), [0.2, -0.3, 0.0])
    np.testing.assert_allclose(cmd.update(np.array([-0.5, 0.0]), 1.0), [-0.05, 0.0, 0.0])
    np.testing.assert_allclose(cmd.update(np.array([np.nan, 5.0]), 1.0), [0.0, 0.3, 0.0])


def test_watchdog_runs_safe_stop_once_on_a_failing_check():
    calls = []
    flag = threading.Event()
    wd = Watchdog(
        actions=[lambda: calls.append("release"), lambda: 1 / 0, lambda: calls.append("stop")],
        checks=[lambda: "IMU stalled" if flag.is_set() else None],
        period_s=0.01,
    )
    with wd:
        assert not wd.safe.wait(0.1)
        flag.set()
        assert wd.safe.wait(10.0)
        wd.trip("another reason")
        wd.run_actions()
    assert wd.reason == "IMU stalled"
    assert calls == ["release", "stop"]  # a failing action does not stop the next ones


def test_watchdog_turns_ctrl_c_into_a_trip():
    calls = []
    before = signal.getsignal(signal.SIGINT)  # default, or SIG_IGN under a background shell
    with Watchdog(actions=[lambda: calls.append("release")]) as wd:
        os.kill(os.getpid(), signal.SIGINT)
        assert wd.safe.wait(10.0)
    assert wd.reason == "interrupted (Ctrl-C)" and calls == ["release"]
    assert signal.getsignal(signal.SIGINT) is before  # restored

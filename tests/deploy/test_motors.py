"""The tendon servos through the real dynamixel-sdk, against an emulated protocol 2.0 bus."""

import numpy as np
import pytest

from jaxiil.deploy.faults import HardwareFault
from jaxiil.deploy.motors import MotorsConfig, ServoConfig, TargetInterpolator, TendonMotors
from jaxiil.errors import InputError

from .dxl_emulator import HW_ERROR, TORQUE_ENABLE, DxlBus, crc16_dxl, packet, stuff, unstuff

# generous: the SDK polls a pty served by a thread of this same process on a shared core
TIMEOUT_MS = 250.0


def _cfg(port, **kw):
    servos = (
        ServoConfig(id=1, center=2048, ticks_per_unit=600, min_position=1200, max_position=2900),
        ServoConfig(id=2, center=2048, ticks_per_unit=-600, min_position=1200, max_position=2900),
    )
    return MotorsConfig(
        port=port, baudrate=1_000_000, servos=servos, packet_timeout_ms=TIMEOUT_MS, **kw
    )


def test_emulator_crc_matches_the_protocol_reference():
    # the example of ROBOTIS' protocol 2.0 page: ping of id 1 ends in CRC 0x4E19 ("19 4E")
    assert packet(1, 0x01) == bytes.fromhex("FF FF FD 00 01 03 00 01 19 4E")
    assert crc16_dxl(b"") == 0
    body = b"\x03\xff\xff\xfd\x01"
    assert stuff(body) == b"\x03\xff\xff\xfd\xfd\x01" and unstuff(stuff(body)) == body


def test_open_configures_and_enables_torque():
    with DxlBus() as bus, TendonMotors(_cfg(bus.port)) as motors:
        assert motors.models == {1: 30, 2: 30}
        for sid in (1, 2):
            servo = bus.servos[sid]
            assert servo.table[TORQUE_ENABLE] == 1
            assert servo.get(52, 4) == 1200 and servo.get(48, 4) == 2900
        # EEPROM limits are written only when they differ: a second open writes none
        n_writes = len(bus.servos[1].writes)
    with DxlBus() as bus2:
        for s in bus2.servos.values():
            s.table[52:56] = (1200).to_bytes(4, "little")
            s.table[48:52] = (2900).to_bytes(4, "little")
        with TendonMotors(_cfg(bus2.port)):
            assert len(bus2.servos[1].writes) == n_writes - 2
        assert bus2.servos[1].table[TORQUE_ENABLE] == 0  # closing released the tendon


def test_scaling_limits_sync_write_and_read_back():
    with DxlBus() as bus, TendonMotors(_cfg(bus.port)) as motors:
        ticks = motors.command_to_ticks(np.array([0.5, 0.5]))
        assert ticks.tolist() == [2348, 1748]  # opposite winding directions
        assert motors.command_to_ticks(np.array([2.0, -1.0])).tolist() == [2648, 2648]
        assert motors.command_to_ticks(np.array([np.nan, 0.0])).tolist() == [2048, 2048]
        motors.send(ticks)
        bus.servos[2].load = -123
        rb = motors.read_back()
        assert bus.sync_writes[-1] == {1: 2348, 2: 1748}
        assert rb.position.tolist() == [2348, 1748] and rb.effort.tolist() == [0, -123]
        assert rb.ok.all() and motors.check(rb) is None
        motors.send(np.array([5000, 0]))  # clipped to the limits before it is sent
        assert bus.wait_sync_writes(2)[-1] == {1: 2900, 2: 1200}


def test_hardware_error_is_read_and_reported():
    with DxlBus() as bus, TendonMotors(_cfg(bus.port)) as motors:
        bus.servos[2].table[HW_ERROR] = 0b100000  # overload
        rb = motors.read_back()
        assert rb.hardware_error.tolist() == [0, 32]
        assert motors.check(rb) == "servo 2: hardware error (overload)"


def test_effort_over_the_limit_for_several_reads():
    with DxlBus() as bus, TendonMotors(_cfg(bus.port, effort_limit=500, effort_reads=2)) as m:
        bus.servos[1].load = 900
        assert m.check(m.read_back()) is None
        assert "effort 900 over the limit 500" in m.check(m.read_back())


def test_servo_that_stops_answering():
    with DxlBus() as bus, TendonMotors(_cfg(bus.port, max_missed=2)) as motors:
        assert motors.read_back().ok.all()
        bus.servos[1].answering = False
        rb = motors.read_back()
        assert rb.ok.tolist() == [False, True] and motors.check(rb) is None
        rb = motors.read_back()
        assert motors.check(rb) == "servo 1: no answer to 2 reads in a row"
        problems = motors.release()
        assert len(problems) == 1 and "servo 1: torque off failed" in problems[0]
        assert bus.servos[2].table[TORQUE_ENABLE] == 0


def test_missing_servo_or_port_fails_at_open(tmp_path):
    with DxlBus(ids=(1,)) as bus:
        with pytest.raises(HardwareFault, match="servo 2: no answer to ping"):
            TendonMotors(_cfg(bus.port)).open()
    with pytest.raises(HardwareFault, match="cannot open"):
        TendonMotors(_cfg(str(tmp_path / "nothing"))).open()


def test_servo_with_a_hardware_error_at_start_is_refused():
    with DxlBus() as bus:
        bus.servos[1].table[HW_ERROR] = 0b100
        motors = TendonMotors(_cfg(bus.port))
        with pytest.raises(HardwareFault, match="servo 1: hardware error at start .overheating"):
            motors.open()
        motors.close()


def test_interpolation_between_policy_updates():
    interp = TargetInterpolator(period_s=1.0)
    interp.set(0.0, np.array([0.0, 100.0]))
    np.testing.assert_allclose(interp.at(0.4), [0.0, 100.0])  # the first target is a jump
    interp.set(1.0, np.array([100.0, 0.0]))
    np.testing.assert_allclose(interp.at(1.2), [20.0, 80.0])
    np.testing.assert_allclose(interp.at(3.0), [100.0, 0.0])
    interp.set(1.5, np.array([0.0, 0.0]))  # an update mid-way starts from where it is
    np.testing.assert_allclose(interp.at(1.5), [50.0, 50.0])
    np.testing.assert_allclose(interp.at(2.0), [25.0, 25.0])


def test_bad_servo_config_is_an_input_error():
    with pytest.raises(InputError, match="center 5000 outside"):
        ServoConfig(id=1, center=5000, ticks_per_unit=1, min_position=0, max_position=4095)

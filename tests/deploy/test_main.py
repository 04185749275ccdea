"""`python -m jaxiil.deploy` as a separate process: no JAX, a dry run, Ctrl-C, bad input."""

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from jaxiil.triallog import read_trial

from .dxl_emulator import TORQUE_ENABLE, DxlBus
from .helpers import dry_run_config, random_policy
from .imu_emulator import ImuEmulator

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("jax", "jaxlib", "flax", "optax", "orbax", "chex")

# runs the program in this interpreter with an import blocker for JAX and friends, then reports
# the exit code and every heavy module that made it into sys.modules anyway
_RUNNER = textwrap.dedent(
    f"""
    import json, runpy, sys
    HEAVY = {HEAVY!r}

    class Block:
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in HEAVY:
                raise ImportError("deploy must not import " + name)
            return None

    sys.meta_path.insert(0, Block())
    sys.argv = ["jaxiil.deploy"] + sys.argv[1:]
    code = 0
    try:
        runpy.run_module("jaxiil.deploy", run_name="__main__", alter_sys=True)
    except SystemExit as exit:
        code = exit.code
    heavy = sorted(m for m in sys.modules if m.split(".")[0] in HEAVY)
    print("RESULT " + json.dumps({{"code": code, "heavy": heavy}}))
    """
)


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _run(args, timeout=60):
    proc = subprocess.run(
        [sys.executable, "-c", _RUNNER, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=_env(),
        cwd=ROOT,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert lines, f"no result; stderr:\n{proc.stderr[-3000:]}"
    return json.loads(lines[-1][7:]), proc


def test_every_deploy_module_imports_without_jax():
    code = (
        "import sys, pkgutil, importlib, jaxiil.deploy as d\n"
        "for m in pkgutil.iter_modules(d.__path__):\n"
        "    importlib.import_module('jaxiil.deploy.' + m.name)\n"
        "import jaxiil.triallog\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=ROOT,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_dry_run_program_end_to_end_without_jax(tmp_path):
    policy = random_policy(tmp_path / "policy.npz")
    with ImuEmulator().start() as imu, DxlBus() as bus:
        cfg = dry_run_config(tmp_path / "robot.yaml", imu.port, bus.port, duration=1.5)
        result, proc = _run(
            [
                "--policy",
                str(policy),
                "--config",
                str(cfg),
                "--out",
                str(tmp_path / "t1.npz"),
                "--object",
                "cup",
            ]
        )
        torque = [s.table[TORQUE_ENABLE] for s in bus.servos.values()]
    assert result == {"code": 0, "heavy": []}, proc.stderr[-3000:]
    trial = read_trial(tmp_path / "t1.npz")
    assert len(trial["t"]) == 3 and trial["meta"]["object"] == "cup"
    assert (tmp_path / "t1.jsonl").is_file()
    assert torque == [0, 0]


def test_ctrl_c_releases_and_still_writes_the_log(tmp_path):
    policy = random_policy(tmp_path / "policy.npz")
    out = tmp_path / "t2.npz"
    with ImuEmulator().start() as imu, DxlBus() as bus:
        cfg = dry_run_config(tmp_path / "robot.yaml", imu.port, bus.port, duration=60.0)
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "jaxiil.deploy",
                "--policy",
                str(policy),
                "--config",
                str(cfg),
                "--out",
                str(out),
            ],
            env=_env(),
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            bus.wait_sync_writes(3, timeout=30)  # the policy phase is under way
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        torque = [s.table[TORQUE_ENABLE] for s in bus.servos.values()]
    assert proc.returncode == 130, stderr[-3000:]
    assert torque == [0, 0]
    trial = read_trial(out)
    assert trial["meta"]["end_reason"] == "interrupted (Ctrl-C)"
    assert "interrupted (Ctrl-C)" in stdout


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    policy = random_policy(tmp_path / "policy.npz")
    bad = tmp_path / "bad.yaml"
    bad.write_text("imu: {port: /dev/null, colour: red}\nmotors: {}\n")
    result, proc = _run(["--policy", str(policy), "--config", str(bad)])
    assert result["code"] == 2 and result["heavy"] == []
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "unknown key 'imu.colour'" in err[0]
    good = dry_run_config(tmp_path / "robot.yaml", "/dev/null", "/dev/null")
    result, proc = _run(["--policy", str(tmp_path / "none.npz"), "--config", str(good)])
    assert result["code"] == 2 and "none.npz: no such file" in proc.stderr


def test_missing_devices_are_a_hardware_fault_exit_3(tmp_path):
    policy = random_policy(tmp_path / "policy.npz")
    cfg = dry_run_config(tmp_path / "robot.yaml", str(tmp_path / "no-imu"), str(tmp_path / "no"))
    result, proc = _run(
        ["--policy", str(policy), "--config", str(cfg), "--out", str(tmp_path / "t3.npz")]
    )
    assert result["code"] == 3 and "IMU port" in proc.stderr and "cannot open" in proc.stderr


def test_check_and_recover(tmp_path):
    policy = random_policy(tmp_path / "policy.npz")
    cfg = dry_run_config(tmp_path / "robot.yaml", "/dev/null", "/dev/null")
    result, proc = _run(["--policy", str(policy), "--config", str(cfg), "--check"])
    assert result["code"] == 0 and "are fine" in proc.stdout
    journal = tmp_path / "crashed.jsonl"
    eye = [1, 0, 0, 0, 1, 0, 0, 0, 1] * 4
    journal.write_text(
        json.dumps({"k": "header", "meta": {"source": "robot"}})
        + "\n"
        + json.dumps(
            {
                "k": "step",
                "t": 0.0,
                "obs": eye,
                "mapped": eye,
                "action": [0, 0, 0, 0],
                "base": [0, 0, 0],
            }
        )
        + "\n"
        + '{"k": "step", "t": 1.0, "ob'
    )
    result, proc = _run(["--recover", str(journal)])
    assert result["code"] == 0, proc.stderr
    trial = read_trial(tmp_path / "crashed.npz")
    assert trial["meta"]["recovered"] and len(trial["t"]) == 1


def test_help_explains_itself():
    out = subprocess.run(
        [sys.executable, "-m", "jaxiil.deploy", "--help"],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=ROOT,
        timeout=60,
    )
    assert out.returncode == 0 and "--policy" in out.stdout and "--recover" in out.stdout

"""Running a trained policy on the real robot, with numpy, pyserial and dynamixel-sdk alone.

One concept a file: `policy_format` and `policy` (the exported policy and its forward pass),
`imu` (the IMU frame format and serial reader), `madgwick` (the orientation filter), `motors`
(the two tendon servos), `base` (the manipulator link), `watchdog`, `journal` (the crash-safe
trial record), `config` (the robot YAML), `loop` (one trial) and `__main__` (the program).

Nothing here imports JAX, flax or optax; a test runs the program and checks `sys.modules`.
"""

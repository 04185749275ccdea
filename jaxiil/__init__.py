"""jaxiil: blind whole-arm grasping with a soft arm, in JAX.

This module imports nothing heavy on purpose: `jaxiil.deploy` and `jaxiil.triallog` must run on
a small computer beside the robot with numpy, pyserial and dynamixel-sdk alone.
"""

__version__ = "0.1.0"

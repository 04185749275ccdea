"""The deploy path's error for the hardware misbehaving (as opposed to bad input).

`python -m jaxiil.deploy` prints a `HardwareFault` on one line and exits with code 3
(`InputError`, the user's mistake, exits with 2).
"""


class HardwareFault(RuntimeError):
    """A sensor, servo or link did something the trial cannot go on with; the message says what."""

"""The learner: recurrent SAC, the IIL objective, sequence replay and the compiled training loop.

Nothing is imported here on purpose, so that `jaxiil --help` and the command modules stay fast:
import the concept you need from its module (`jaxiil.agents.train`, `jaxiil.agents.config`, ...).
"""

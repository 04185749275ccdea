"""The project's error for bad user input (configs, scenarios, logs, command lines).

Every command catches `InputError` at the top and prints its message on one line with exit
code 2, so a user never sees a traceback for a mistake of theirs.
"""


class InputError(ValueError):
    """Bad input from a user: the message names what is wrong and what is allowed."""

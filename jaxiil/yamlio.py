"""YAML reading with YAML 1.2 numbers: `1.0e6` is a float, as a physicist writes it.

PyYAML follows YAML 1.1, where a float needs a dot and a signed exponent (`1.0e+6`) and `1e6`
is read as the string "1e6"; every config and scenario in jaxiil is read through this loader.
"""

from __future__ import annotations

import re

import yaml

from jaxiil.errors import InputError


class Loader(yaml.SafeLoader):
    """SafeLoader that also reads 1e6, 1.0e6 and -2.5E-3 as floats."""


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def loads(text: str):
    """Parse YAML text."""
    return yaml.load(text, Loader=Loader)


def load_file(path: str):
    """Parse a YAML file; a missing or malformed file is an InputError naming it."""
    try:
        with open(path) as fh:
            return yaml.load(fh, Loader=Loader)
    except FileNotFoundError:
        raise InputError(f"file not found: {path}") from None
    except yaml.YAMLError as err:
        raise InputError(f"{path} is not valid YAML: {str(err).splitlines()[0]}") from None

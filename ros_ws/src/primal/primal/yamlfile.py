"""Reading a YAML input file, every failure one InputError line naming the file (and line)."""

from __future__ import annotations

import os

from .errors import InputError


def read_yaml(path) -> object:
    import yaml

    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            return yaml.safe_load(f)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except UnicodeDecodeError as e:
        raise InputError(path, f"not a text file ({e.reason})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else path
        raise InputError(where, f"not valid YAML ({getattr(e, 'problem', None) or e})") from None

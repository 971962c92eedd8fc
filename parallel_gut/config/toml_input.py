"""Reading TOML input that may be hostile: a scene file or a ``--set`` value, refused with a
:class:`~parallel_gut.config.schema.ConfigError` naming the file (or key) and the cause.

A scene file is read only up to MAX_TOML_BYTES (a device such as /dev/zero, or a file of
gigabytes, is refused instead of read to its end), must be UTF-8 text and valid TOML
(tomllib refuses a duplicate key or table), and its tables and arrays may nest at most
MAX_DEPTH deep: the merge of a scene over its base, its copies and the schema recurse into
them, and tomllib itself recurses into nested arrays and inline tables (a RecursionError
would end the run with a traceback). :func:`shown` cuts a value short for an error line.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from parallel_gut.config.schema import ConfigError

#: The largest scene file read [bytes] (the built-in scenes have 1-6 KiB).
MAX_TOML_BYTES = 1 << 20
#: How deep tables and arrays may nest (the schema's deepest key, a preset's
#: presets.full.geometry.tube.mesh_size_cm, is 5 deep).
MAX_DEPTH = 16
#: The longest list a key takes (zones, probes, coordinates; output.lumen_probes <= 1000).
MAX_LIST_ITEMS = 1000


def shown(value) -> str:
    """``repr(value)`` for an error line, cut short: a huge array stays a short line."""
    text = repr(value)
    return text if len(text) <= 60 else f"{text[:48]}... ({len(text)} characters)"


def read_toml(path: Path) -> dict:
    """The tables of the scene file ``path`` (module doc: what is refused, and why)."""
    path = Path(path)
    raw = b""
    try:
        if path.exists() and not path.is_file() and not path.is_dir():
            raise ConfigError(f"{path}: not a regular file")
        with open(path, "rb") as fh:
            raw = fh.read(MAX_TOML_BYTES + 1)
        if len(raw) > MAX_TOML_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_TOML_BYTES} bytes; a scene file is "
                              "a few KiB")
        data = tomllib.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a TOML file") from None
    except OSError as err:                  # permission, I/O error
        raise ConfigError(f"{path}: cannot be read: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not a TOML file (not UTF-8 text: byte {err.start} is "
                          f"{raw[err.start]:#04x})") from None
    except tomllib.TOMLDecodeError as err:  # a duplicate key or table too
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    except RecursionError:
        raise ConfigError(f"{path}: invalid TOML: arrays or inline tables nested more than "
                          f"{MAX_DEPTH} deep") from None
    check_depth(data, f"{path}: ")
    return data


def parse_value(raw: str, key: str):
    """The TOML value ``raw`` of ``--set key=raw``; a bare word is a string (its nesting is
    checked by the caller, with the key's: :func:`check_depth`)."""
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw
    except RecursionError:
        raise ConfigError(f"--set {key[:80]}: arrays or inline tables nested more than "
                          f"{MAX_DEPTH} deep") from None
    return value


def check_depth(data: dict, origin: str) -> None:
    """Refuse tables or arrays nested deeper than MAX_DEPTH, before anything recurses into
    them; ``origin`` starts the message (the file, or ``--set``)."""
    stack = [(data, 1, "")]
    while stack:
        node, depth, key = stack.pop()
        for name, value in (node.items() if isinstance(node, dict) else enumerate(node)):
            here = (f"{key}[{name}]" if isinstance(node, list) else
                    f"{key}.{name}" if key else str(name))
            if isinstance(value, (dict, list)):
                if depth >= MAX_DEPTH:
                    raise ConfigError(f"{origin}{here[:200]}: nested more than {MAX_DEPTH} "
                                      "deep (tables or arrays)")
                stack.append((value, depth + 1, here))

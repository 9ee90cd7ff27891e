"""TOML configuration files: one reader for all that footprobe takes (RIG.toml, a protocol, MAP.toml, a
campaign), so that each refuses bad input the same way, in one line that names the file and the field."""

from __future__ import annotations

import os
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError
from pydantic_core import ErrorDetails

from contract.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


def read_toml(path: str | os.PathLike[str], missing: str | None = None,
              error: type[Exception] = ConfigError) -> dict[str, Any]:
    """The file's TOML as a dict; `error` with one line if it cannot be read or is not TOML (`missing`: what to
    say when there is no such file)."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise error(missing or f"no file {path}") from None
    except OSError as exc:
        raise error(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start}): TOML is UTF-8") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path} is not valid TOML: {exc}") from None


def load_toml(cls: type[M], path: str | os.PathLike[str], *, missing: str | None = None,
              error: type[Exception] = ConfigError, prepare: Callable[[dict[str, Any]], None] | None = None) -> M:
    """`cls` from the TOML file at `path`; `prepare` may adjust the data first (file names relative to it)."""
    data = read_toml(path, missing, error)
    if prepare is not None:
        prepare(data)
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        raise error(f"{path}: {describe(exc)}") from None


def beside(config: Path, spec: str, suffixes: tuple[str, ...]) -> str:
    """A file a TOML configuration names (`spec` ending in one of `suffixes`), relative to that file's own folder
    as TOML-configured tools resolve them, not to the working directory. Anything else (a built-in name such as
    "blocks", an absolute path) as it is."""
    if not spec.endswith(suffixes) or Path(spec).is_absolute():
        return spec
    return str(config.parent / spec)


def describe(exc: ValidationError, prefix: str = "") -> str:
    """Field-level, one line per problem."""
    def one(e: ErrorDetails) -> str:
        loc, msg = ".".join(str(p) for p in e["loc"]), e["msg"].removeprefix("Value error, ")
        return f"{prefix}{loc}: {msg}" if loc else f"{prefix.removesuffix('.')}: {msg}" if prefix else msg

    return "; ".join(one(e) for e in exc.errors())

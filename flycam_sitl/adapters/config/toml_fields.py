"""Strict TOML field readers shared by the config loaders (missions, airframes).

Every error names the file, the dotted field and the reason, e.g.
``mission/fc6.toml: law.k_g: must be a finite number > 0, got nan``. A :class:`Table` remembers which keys were read
so that :meth:`Table.finish` can reject unknown (misspelt) keys.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration file is missing, unparsable, or has a missing/unknown/invalid field."""

    def __init__(self, path: str | Path, field: str, reason: str) -> None:
        self.path = str(path)
        self.field = field
        self.reason = reason
        where = f"{self.path}: {field}: " if field else f"{self.path}: "
        super().__init__(where + reason)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file; a missing or malformed file raises :class:`ConfigError`."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(p, "", "file not found") from None
    except IsADirectoryError:
        raise ConfigError(p, "", "is a directory, expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(p, "", f"not valid TOML ({exc})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(p, "", f"not valid UTF-8 ({exc})") from None


def load_versioned(path: Path, version: int) -> Table:
    """The root table of a TOML file whose optional ``format`` key must equal ``version`` (the format it reads)."""
    root = Table(load_toml(path), path)
    found = root.integer("format", version)
    if found != version:
        raise root.error("format", f"unsupported format version {found}, this build reads {version}")
    return root


def resolve_relative(base: Path, raw: str) -> Path:
    """A path from a config file: ``~`` expanded, relative to the directory of the file ``base``."""
    p = Path(raw).expanduser()
    return p if p.is_absolute() else base.parent / p


_MISSING = object()


class Table:
    """A TOML table read strictly: typed getters with range checks, and unknown-key detection."""

    def __init__(self, data: Any, path: str | Path, prefix: str = "") -> None:
        self.path = Path(path)
        self.prefix = prefix
        if not isinstance(data, dict):
            raise ConfigError(self.path, prefix or "<root>", f"must be a table, got {type(data).__name__}")
        self._data: dict[str, Any] = data
        self._used: set[str] = set()

    # -- helpers ---------------------------------------------------------------------------------------------------
    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, reason: str) -> ConfigError:
        return ConfigError(self.path, self.name(key), reason)

    def has(self, key: str) -> bool:
        return key in self._data

    def keys(self) -> list[str]:
        """The table's keys, in file order (for tables of free names such as parameter sets)."""
        return list(self._data)

    def _get(self, key: str, default: Any) -> Any:
        self._used.add(key)
        if key in self._data:
            return self._data[key]
        if default is _MISSING:
            raise self.error(key, "missing required field")
        return default

    # -- typed getters ---------------------------------------------------------------------------------------------
    def table(self, key: str, required: bool = True) -> Table:
        raw = self._get(key, _MISSING if required else {})
        if not isinstance(raw, dict):
            raise self.error(key, f"must be a table, got {type(raw).__name__}")
        return Table(raw, self.path, self.name(key))

    def tables(self, key: str) -> list[Table]:
        """An array of tables (``[[key]]``), each named ``key[i]``; missing = empty."""
        raw = self._get(key, [])
        if not isinstance(raw, list):
            raise self.error(key, f"must be an array of tables ([[{key}]]), got {type(raw).__name__}")
        return [Table(item, self.path, self.name(f"{key}[{i}]")) for i, item in enumerate(raw)]

    def number(
        self,
        key: str,
        default: float | None | object = _MISSING,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        lt: float | None = None,
    ) -> float:
        raw = self._get(key, default)
        return self._check_number(key, raw, gt=gt, ge=ge, le=le, lt=lt)

    def _check_number(
        self, key: str, raw: Any, *, gt: float | None, ge: float | None, le: float | None, lt: float | None
    ) -> float:
        if isinstance(raw, bool) or not isinstance(raw, int | float):
            raise self.error(key, f"must be a number, got {type(raw).__name__} {raw!r}")
        val = float(raw)
        if not math.isfinite(val):
            raise self.error(key, f"must be a finite number, got {raw!r}")
        if gt is not None and not val > gt:
            raise self.error(key, f"must be > {gt:g}, got {raw!r}")
        if ge is not None and not val >= ge:
            raise self.error(key, f"must be >= {ge:g}, got {raw!r}")
        if lt is not None and not val < lt:
            raise self.error(key, f"must be < {lt:g}, got {raw!r}")
        if le is not None and not val <= le:
            raise self.error(key, f"must be <= {le:g}, got {raw!r}")
        return val

    def integer(
        self, key: str, default: int | object = _MISSING, *, ge: int | None = None, le: int | None = None
    ) -> int:
        raw = self._get(key, default)
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise self.error(key, f"must be an integer, got {type(raw).__name__} {raw!r}")
        if ge is not None and raw < ge:
            raise self.error(key, f"must be >= {ge}, got {raw!r}")
        if le is not None and raw > le:
            raise self.error(key, f"must be <= {le}, got {raw!r}")
        return int(raw)

    def string(self, key: str, default: str | object = _MISSING, *, choices: Sequence[str] | None = None) -> str:
        raw = self._get(key, default)
        if not isinstance(raw, str):
            raise self.error(key, f"must be a string, got {type(raw).__name__} {raw!r}")
        if choices is not None and raw not in choices:
            raise self.error(key, f"must be one of {', '.join(map(repr, choices))}, got {raw!r}")
        return raw

    def boolean(self, key: str, default: bool | object = _MISSING) -> bool:
        raw = self._get(key, default)
        if not isinstance(raw, bool):
            raise self.error(key, f"must be true or false, got {type(raw).__name__} {raw!r}")
        return raw

    def vector(
        self,
        key: str,
        length: int,
        default: Sequence[float] | object = _MISSING,
        *,
        gt: float | None = None,
        ge: float | None = None,
    ) -> tuple[float, ...]:
        raw = self._get(key, default)
        if not isinstance(raw, list | tuple) or len(raw) != length:
            raise self.error(key, f"must be an array of {length} numbers, got {raw!r}")
        return tuple(self._check_number(f"{key}[{i}]", v, gt=gt, ge=ge, le=None, lt=None) for i, v in enumerate(raw))

    def finish(self) -> None:
        """Reject keys that no getter asked for (typos, fields of another format version)."""
        unknown = sorted(set(self._data) - self._used)
        if unknown:
            also = f" (also: {', '.join(unknown[1:])})" if unknown[1:] else ""
            raise self.error(unknown[0], "unknown field" + also)

"""Strict reading of hand-written TOML files (rigs, scenarios, parameter sets).

Every value is read through a :class:`Table`, which knows the file it came
from and the dotted key path, so an error can name both. Keys carry their
unit in the name (``length_m``, ``speed_rpm``); a key the reader does not
ask for is an error when :meth:`Table.done` is called, which catches typos
and wrong units (``length_mm`` where ``length_m`` is expected).
"""
from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from twin.checks import num, read_text, warn
from twin.errors import InputError


def load_toml(path: str | Path) -> "Table":
    """Parse ``path`` and return its top-level :class:`Table` (its text in ``Table.text``).

    Raises
    ------
    InputError
        If the file is missing, a folder, empty, binary, not UTF-8 or not valid TOML.
    """
    path = Path(path)
    text = read_text(path, kind="TOML")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(path), "(file)", f"not valid TOML: {exc}") from None
    top = Table(data, str(path), "")
    top.text = text
    return top


class Table:
    """A TOML table being read; tracks which keys were used.

    Parameters
    ----------
    data : dict
        The parsed table.
    source : str
        File name, for error messages.
    prefix : str
        Dotted path of this table inside the file ("" at the top).
    """

    def __init__(self, data: dict[str, Any], source: str, prefix: str):
        self.data = data
        self.source = source
        self.prefix = prefix
        self._used: set[str] = set()
        self.text = ""  # the file's text (top-level table only)

    def key(self, name: str) -> str:
        """Dotted path of ``name`` inside the file."""
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, problem: str) -> InputError:
        """An :class:`InputError` for key ``name`` of this table."""
        return InputError(self.source, self.key(name), problem)

    def missing(self, name: str, wanted: str) -> InputError:
        """Error for a required key that is absent; points at a look-alike with another unit suffix."""
        stem = name.rsplit("_", 1)[0] if "_" in name else name
        alike = sorted(k for k in self.data
                       if k != name and k not in self._used and k.rsplit("_", 1)[0] == stem)
        if alike:
            return self.error(alike[0], f"unknown key (wrong unit?); expected {name}, {wanted}")
        return self.error(name, f"missing (required, {wanted})")

    def has(self, name: str) -> bool:
        """True if the table holds ``name``."""
        return name in self.data

    def number(self, name: str, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, default: float | None = None,
               plausible: tuple[float, float, str] | None = None) -> float:
        """Read a real number and check ``lo <= value <= hi``.

        ``lo_open`` makes the lower bound strict (``value > lo``). Without a
        default, the key is required. ``plausible = (p_lo, p_hi, hint)``
        prints a warning (:func:`twin.checks.warn`) for a value that is
        allowed but outside ``[p_lo, p_hi]``, the range of this kind of
        machine, with ``hint`` (the likely unit slip).
        """
        rng = _range_text(lo, hi, lo_open)
        if name not in self.data:
            if default is None:
                raise self.missing(name, f"a number {rng}")
            self._used.add(name)
            return float(default)
        self._used.add(name)
        value = self.data[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"expected a number {rng}, got {value!r}")
        value = float(value)
        bad = (not math.isfinite(value)
               or (lo is not None and (value <= lo if lo_open else value < lo))
               or (hi is not None and value > hi))
        if bad:
            raise self.error(name, f"{num(value)} is out of range; allowed {rng}")
        if plausible is not None and not plausible[0] <= value <= plausible[1]:
            warn(self.source, self.key(name), f"{num(value)} is allowed but implausible for this kind of machine; "
                                              f"plausible [{num(plausible[0])}, {num(plausible[1])}]"
                                              + (f" ({plausible[2]})" if plausible[2] else ""))
        return value

    def integer(self, name: str, *, lo: int | None = None, hi: int | None = None,
                default: int | None = None) -> int:
        """Read an integer and check ``lo <= value <= hi``."""
        rng = _range_text(lo, hi, False)
        if name not in self.data:
            if default is None:
                raise self.missing(name, f"an integer {rng}")
            self._used.add(name)
            return int(default)
        self._used.add(name)
        value = self.data[name]
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"expected an integer {rng}, got {value!r}")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.error(name, f"{value} is out of range; allowed {rng}")
        return value

    def string(self, name: str, *, choices: tuple[str, ...] | None = None,
               default: str | None = None) -> str:
        """Read a string, optionally one of ``choices``."""
        if name not in self.data:
            if default is None:
                allowed = f"one of {', '.join(choices)}" if choices else "a string"
                raise self.error(name, f"missing (required, {allowed})")
            self._used.add(name)
            return default
        self._used.add(name)
        value = self.data[name]
        if not isinstance(value, str):
            raise self.error(name, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(name, f"{value!r} is not allowed; allowed: {', '.join(choices)}")
        return value

    def boolean(self, name: str, *, default: bool | None = None) -> bool:
        """Read a boolean."""
        if name not in self.data:
            if default is None:
                raise self.error(name, "missing (required, true or false)")
            self._used.add(name)
            return default
        self._used.add(name)
        value = self.data[name]
        if not isinstance(value, bool):
            raise self.error(name, f"expected true or false, got {value!r}")
        return value

    def numbers(self, name: str, *, lo: float | None = None, hi: float | None = None,
                length: int | None = None, default: list[float] | None = None) -> list[float]:
        """Read an array of numbers, each within ``[lo, hi]``."""
        if name not in self.data and default is not None:
            self._used.add(name)
            return list(default)
        raw = self.data.get(name)
        self._used.add(name)
        rng = _range_text(lo, hi, False)
        if not isinstance(raw, list):
            raise self.error(name, f"expected an array of numbers {rng}, got {raw!r}")
        if length is not None and len(raw) != length:
            raise self.error(name, f"expected {length} numbers, got {len(raw)}")
        out = []
        for i, v in enumerate(raw):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise self.error(f"{name}[{i}]", f"expected a number {rng}, got {v!r}")
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                raise self.error(f"{name}[{i}]", f"{num(v)} is out of range; allowed {rng}")
            out.append(float(v))
        return out

    def strings(self, name: str, *, length: int | None = None,
                choices: tuple[str, ...] | None = None) -> list[str]:
        """Read an array of strings, each one of ``choices`` if given."""
        self._used.add(name)
        raw = self.data.get(name)
        allowed = f" out of {', '.join(choices)}" if choices else ""
        if (not isinstance(raw, list) or not all(isinstance(v, str) for v in raw)
                or (length is not None and len(raw) != length)):
            n = f"{length} " if length is not None else ""
            raise self.error(name, f"expected an array of {n}strings{allowed}, got {raw!r}")
        if choices is not None:
            for i, v in enumerate(raw):
                if v not in choices:
                    raise self.error(f"{name}[{i}]", f"{v!r} is not allowed; allowed:{allowed[4:]}")
        return list(raw)

    def table(self, name: str, *, required: bool = True) -> "Table | None":
        """Read a sub-table; ``None`` if optional and absent."""
        if name not in self.data:
            if required:
                raise self.error(name, "missing (required table)")
            self._used.add(name)
            return None
        self._used.add(name)
        value = self.data[name]
        if not isinstance(value, dict):
            raise self.error(name, f"expected a table, got {type(value).__name__}")
        return Table(value, self.source, self.key(name))

    def tables(self, name: str, *, required: bool = True, min_count: int = 0) -> list["Table"]:
        """Read an array of tables (``[[name]]``)."""
        if name not in self.data:
            if required:
                raise self.error(name, "missing (required array of tables [[...]])")
            self._used.add(name)
            return []
        self._used.add(name)
        value = self.data[name]
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, "expected an array of tables [[...]]")
        if len(value) < min_count:
            raise self.error(name, f"needs at least {min_count} entries, got {len(value)}")
        return [Table(v, self.source, f"{self.key(name)}[{i}]") for i, v in enumerate(value)]

    def done(self) -> None:
        """Raise if the table holds keys nobody read (typos, wrong units)."""
        unknown = sorted(set(self.data) - self._used)
        if unknown:
            known = ", ".join(sorted(self._used)) or "(none)"
            raise self.error(unknown[0], f"unknown key; known keys here: {known}")


def _range_text(lo, hi, lo_open) -> str:
    if lo is None and hi is None:
        return "(any value)"
    if hi is None:
        return f"({'>' if lo_open else '>='} {num(lo)})"
    if lo is None:
        return f"(<= {num(hi)})"
    return f"(in {'(' if lo_open else '['}{num(lo)}, {num(hi)}])"

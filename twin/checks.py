"""Checks of what a user hands to a command, made before any work starts.

Three kinds, all raising :class:`twin.errors.InputError` (the CLI prints it
as one line, ``error: <source>: <key>: <problem>``, and exits with 2):

* input files: :func:`read_text`, :func:`read_json`, :func:`check_input_file`,
  :func:`check_input_dir` (a file that is missing, a folder, empty, binary or
  not UTF-8; a run log is checked by :func:`twin.runlog.reader.check_run_log`);
* outputs: :func:`check_output_dir`, :func:`check_output_file`,
  :func:`check_new_outputs`, :func:`check_free_space`, :func:`check_file_stem`
  (checked by creating and removing a probe, which also holds for root and
  read-only file systems, where ``os.access`` says yes);
* command-line values: ``type=`` functions for argparse (:func:`positive_float`,
  :func:`nonnegative_float`, :func:`positive_int`, :func:`nonnegative_int`,
  :func:`seed`, :func:`port`, :func:`speeds_rpm`), which raise
  ``argparse.ArgumentTypeError``; argparse names the option and exits with 2.

:func:`num` prints a number exactly (shortest round-trip form), so that
messages never round a bad value into an allowed one; :func:`warn` prints a
warning (plausibility) once per process.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from twin.errors import InputError

#: the 8 bytes every MCAP file starts (and ends) with
#: characters allowed in a name that becomes a file name (scenario ``name``)
_STEM_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-.+")
_WARNED: set[str] = set()


def num(value: float) -> str:
    """``value`` as short text that reads back exactly: 300000.1 -> "300000.1", 1e-05 -> "1e-05"."""
    v = float(value)
    short = f"{v:g}"
    return short if float(short) == v else repr(v)


def warn(source: str, key: str, problem: str) -> None:
    """Print ``warning: <source>: <key>: <problem>`` to stderr (once per process per message)."""
    text = f"warning: {source}: {key}: {problem}"
    if text not in _WARNED:
        _WARNED.add(text)
        print(text, file=sys.stderr)


# --- input files ------------------------------------------------------------

def check_input_file(path: str | Path, key: str = "(file)") -> Path:
    """Return ``path`` if it is an existing, readable, non-empty regular file."""
    p = Path(path)
    if not str(path):
        raise InputError("command line", key, "empty path; expected a file")
    if p.is_dir():
        raise InputError(str(p), key, "is a folder; expected a file")
    if not p.exists():
        raise InputError(str(p), key, "file not found")
    if not p.is_file():
        raise InputError(str(p), key, "not a regular file")
    try:
        size = p.stat().st_size
        with p.open("rb"):
            pass
    except OSError as exc:
        raise InputError(str(p), key, f"cannot be read ({exc.strerror})") from None
    if size == 0:
        raise InputError(str(p), key, "file is empty")
    return p


def read_text(path: str | Path, key: str = "(file)", *, kind: str = "text") -> str:
    """Return the UTF-8 text of ``path``; refuses folders, empty, binary and non-UTF-8 files.

    ``kind`` names the expected content in messages ("TOML", "JSON", "CSV").
    """
    p = check_input_file(path, key)
    data = p.read_bytes()
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise InputError(str(p), key, f"UTF-16 text; expected a {kind} file in UTF-8 (save it as UTF-8)")
    if data.startswith(b"\xef\xbb\xbf"):  # UTF-8 byte-order mark, as some editors write it
        data = data[3:]
    if b"\x00" in data:
        raise InputError(str(p), key, f"binary data (NUL bytes); expected a {kind} file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(str(p), key, f"not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                                      f"expected a {kind} file") from None
    if not text.strip():
        raise InputError(str(p), key, f"holds only white space; expected a {kind} file")
    return text


def read_json(path: str | Path, key: str = "(file)"):
    """Parse a JSON file (checked as by :func:`read_text`)."""
    text = read_text(path, key, kind="JSON")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(str(path), key, f"not valid JSON: {exc}") from None


def check_input_dir(path: str | Path, key: str, *, files: tuple[str, ...] = ()) -> Path:
    """Return ``path`` if it is a folder holding every name in ``files``."""
    p = Path(path)
    if not p.exists():
        raise InputError(str(p), key, "folder not found")
    if not p.is_dir():
        raise InputError(str(p), key, "is a file; expected a folder")
    missing = [f for f in files if not (p / f).is_file()]
    if missing:
        raise InputError(str(p), key, f"{', '.join(missing)} missing; the folder must hold {', '.join(files)}")
    return p


# --- outputs ----------------------------------------------------------------

def _probe_dir(folder: Path, option: str) -> None:
    """Create and remove a file in an existing ``folder``; InputError if that fails."""
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".twin-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(str(folder), option, f"folder is not writable ({exc.strerror})") from None


def check_output_dir(path: str | Path, option: str) -> Path:
    """Return ``path`` as a folder that exists or can be created, and is writable.

    Nothing is created: for a folder that does not exist yet, its nearest
    existing parent must be a writable folder (the caller creates it when
    every check has passed).
    """
    if not str(path).strip():
        raise InputError("command line", option, "empty; expected a folder")
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise InputError(str(p), option, "is a file; expected a folder (created if missing)")
        _probe_dir(p, option)
        return p
    parent = p.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(str(p), option, f"cannot be created: {parent} is a file")
    try:
        probe = Path(tempfile.mkdtemp(dir=parent, prefix=".twin-probe-"))
        probe.rmdir()
    except OSError as exc:
        raise InputError(str(p), option, f"cannot be created in {parent} ({exc.strerror})") from None
    return p


def check_output_file(path: str | Path, option: str, *, overwrite: bool) -> Path:
    """Return ``path`` as a file that can be written: its folder exists and is writable,
    it is not a folder, and it does not exist unless ``overwrite``."""
    if not str(path).strip():
        raise InputError("command line", option, "empty; expected a file name")
    p = Path(path)
    if p.is_dir():
        raise InputError(str(p), option, "is a folder; expected a file name")
    folder = p.absolute().parent
    if not folder.is_dir():
        what = "is a file" if folder.exists() else "does not exist"
        raise InputError(str(p), option, f"folder {folder} {what}; create the folder first")
    if p.exists() and not overwrite:
        raise InputError(str(p), option, "exists; pass --overwrite or choose another name")
    _probe_dir(folder, option)
    return p


def check_new_outputs(paths, option: str, *, overwrite: bool) -> None:
    """Refuse if any of ``paths`` (every file a command will write) exists, unless ``overwrite``."""
    existing = [str(p) for p in paths if Path(p).exists()]
    if existing and not overwrite:
        verb = "exists" if len(existing) == 1 else "exist"
        raise InputError("command line", option, f"{', '.join(existing)} {verb}; pass --overwrite or another {option}")
    folders = [str(p) for p in paths if Path(p).is_dir()]
    if folders:
        raise InputError("command line", option, f"{', '.join(folders)} is a folder; cannot write a file there")


def check_free_space(folder: str | Path, need_bytes: float, option: str, *, what: str) -> None:
    """Refuse if the file system of ``folder`` (or its nearest existing parent) has less than ``need_bytes`` free."""
    p = Path(folder).absolute()
    while not p.exists():
        p = p.parent
    free = shutil.disk_usage(p).free
    if need_bytes > free:
        raise InputError(str(folder), option, f"{what} needs about {bytes_text(need_bytes)}, but only "
                                              f"{bytes_text(free)} are free there")


def bytes_text(n: float) -> str:
    """A byte count for messages: ``1.71 TB``, ``5.7 MB``."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{int(n)} B"


def check_file_stem(name: str, source: str, key: str) -> str:
    """Return ``name`` if it can be used as a file name inside an output folder.

    Refuses path separators, ``..`` and leading dots (which would write
    outside ``--out`` or make hidden files) and anything but letters,
    digits, ``_ - . +``.
    """
    bad = sorted(set(name) - _STEM_CHARS)
    if not name or name.startswith(".") or bad:
        why = f"characters {''.join(bad)!r} are not allowed" if bad else "must not be empty or start with '.'"
        raise InputError(source, key, f"{name!r} is used as a file name in the output folder: {why}; "
                                      "allowed: letters, digits, '_', '-', '.', '+', not starting with '.'")
    return name


# --- command-line values (argparse type= functions) --------------------------

def _bounded(text: str, kind, expected: str, *, lo=None, hi=None, lo_open=False):
    """Parse ``text`` as ``kind`` (float: finite) within the bounds; ArgumentTypeError naming ``expected``."""
    try:
        v = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not {expected}") from None
    bad = ((kind is float and not np.isfinite(v)) or (lo is not None and (v <= lo if lo_open else v < lo))
           or (hi is not None and v > hi))
    if bad:
        raise argparse.ArgumentTypeError(f"{num(v) if kind is float else v} is not allowed; expected {expected}")
    return v


def refuse_decimal_comma(text: str, one: str, two: str) -> None:
    """Refuse a comma list of bare integers such as ``"2,4"`` (ArgumentTypeError): in many locales it is one
    number with a decimal comma (2,4 = 2.4), so the list must be written with decimal points (``two``, e.g.
    2.0,4.0) and the single value with a point (``one``, e.g. 2.4)."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) >= 2 and all(p.isdigit() for p in parts):
        raise argparse.ArgumentTypeError(
            f"{text!r} is ambiguous: a decimal comma ({'.'.join(parts[:2])}?) or a list of whole numbers; "
            f"write decimal points: {one} for one value, {two} for a list")


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _bounded(text, float, "a number > 0", lo=0, lo_open=True)


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    return _bounded(text, float, "a number >= 0", lo=0)


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _bounded(text, int, "an integer >= 1", lo=1)


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    return _bounded(text, int, "an integer >= 0", lo=0)


def seed(text: str) -> int:
    """A noise seed, 0 .. 2^31-1."""
    return _bounded(text, int, "an integer in [0, 2147483647]", lo=0, hi=2**31 - 1)


def port(text: str) -> int:
    """A TCP port, 1 .. 65535."""
    return _bounded(text, int, "a port number in [1, 65535]", lo=1, hi=65535)


def speeds_rpm(text: str) -> np.ndarray:
    """Spin speeds (rpm), sorted: ``start:stop:count`` (count >= 1) or a comma list, each finite and >= 0."""
    expected = "expected start:stop:count (count >= 1) or a comma-separated list of speeds >= 0 rpm"
    try:
        if ":" in text:
            a, b, n = text.split(":")
            count = int(n)
            if count < 1:
                raise argparse.ArgumentTypeError(f"{text!r}: count {count} is not allowed; {expected}")
            speeds = np.linspace(float(a), float(b), count)
        else:
            speeds = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not understood; {expected}") from None
    if not np.all(np.isfinite(speeds)) or np.any(speeds < 0):
        raise argparse.ArgumentTypeError(f"{text!r} holds a negative or non-finite speed; {expected}")
    return np.sort(speeds)

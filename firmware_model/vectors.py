"""Test-bench vectors: write a stimulus/response set, re-check one against the model.

Format (documented in DATAPATH.md, "Vector files"): a directory with

``header.json``
    format name and version, datapath version, tick count, column names
    and their formats, the register array loaded (``registers``, NREG
    ints, with names), the state before tick 0 (``initial_state``),
    parameter provenance and free ``meta``.
``vectors.csv``
    one header line of column names, then one line per tick of decimal
    integers: ``tick``, 8 ADC codes, 4 duties, then the NSTATE state
    registers *after* the tick.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_model import formats as fm
from firmware_model import regmap as rm
from firmware_model.kernel import fw_run, make_counters, make_state
from firmware_model.params import DEFAULT_AMPLIFIER, Amplifier, build_registers, load_params, register_names
from twin.checks import read_json, read_text
from twin.errors import InputError

FORMAT_NAME = "amb-twin-firmware-vectors"
FORMAT_VERSION = 1
ADC_COLUMNS = [f"adc_pos_{c}" for c in fm.CHANNEL_NAMES] + [f"adc_cur_{c}" for c in fm.CHANNEL_NAMES]
DUTY_COLUMNS = [f"duty_{c}" for c in fm.CHANNEL_NAMES]


def columns() -> list[str]:
    """All CSV column names in order."""
    return ["tick"] + ADC_COLUMNS + DUTY_COLUMNS + rm.state_names()


def write_vectors(out_dir, params_path, adc_codes: np.ndarray, meta: dict, *,
                  force: bool = False, initial_state: np.ndarray | None = None,
                  amp: Amplifier = DEFAULT_AMPLIFIER) -> Path:
    """Run the fixed-point model over ADC codes and write a vector set.

    Parameters
    ----------
    out_dir : str or Path
        Target directory; created. Must be empty or absent unless ``force``.
    params_path : str or Path
        Parameter-set TOML file.
    adc_codes : numpy.ndarray
        int64 ``(N, 8)`` ADC codes per tick (e.g. recorded by the simulator).
    meta : dict
        Free JSON-serialisable provenance (scenario, seed, ...).
    force : bool
        Overwrite the files of a non-empty directory.
    initial_state : numpy.ndarray, optional
        int64 ``(NSTATE,)`` state before tick 0 (zeros by default).
    amp : Amplifier
        The amplifier the registers are compiled for (tick, volts per count, duty
        limit); recorded in the header as ``amplifier``.

    Returns
    -------
    Path
        ``out_dir``.

    Raises
    ------
    FileExistsError
        If ``out_dir`` is non-empty and ``force`` is false.
    """
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()) and not force:
        raise FileExistsError(f"{out} is not empty (use --force to overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    rs = build_registers(load_params(params_path), amp)
    adc = np.ascontiguousarray(adc_codes, dtype=np.int64)
    if adc.ndim != 2 or adc.shape[1] != fm.NADC:
        raise ValueError(f"adc_codes must be (N, {fm.NADC}), got {adc.shape}")
    if adc.min(initial=0) < fm.ADC_MIN or adc.max(initial=0) > fm.ADC_MAX:
        raise ValueError("adc_codes outside the signed 16-bit range")
    n = adc.shape[0]
    state0 = make_state() if initial_state is None else np.array(initial_state, dtype=np.int64)
    state = state0.copy()
    counters = make_counters()
    duty = np.zeros((n, fm.NCHANNEL), np.int64)
    trace = np.zeros((n, rm.NSTATE), np.int64)
    fw_run(rs.regs, state, counters, adc, duty, trace)
    table = np.hstack([np.arange(n, dtype=np.int64)[:, None], adc, duty, trace])
    header = make_header(rs.regs, state0, counters, amp, str(params_path), rs.params.name, meta)
    write_table(out, header, table)
    return out


def make_header(regs, initial_state, counters, amp: Amplifier, params_file: str, params_name: str,
                meta: dict) -> dict:
    """The ``header.json`` of a vector set (DATAPATH.md section 6) as a dict."""
    fmts = rm.state_formats()
    fq = rm.state_formats_comp()
    nv2 = rm.NSTATE_V2
    return {
        "format": FORMAT_NAME, "format_version": FORMAT_VERSION,
        "datapath_version": rm.DATAPATH_VERSION, "ticks": None,
        "columns": columns(),
        "column_formats": {"tick": f"tick index, {amp.dt_s * 1e6:g} us each",
                           **{c: "s16 ADC code" for c in ADC_COLUMNS},
                           **{c: "s16 PWM compare, FPGA counts (100 MHz), |duty| <= duty_max"
                              for c in DUTY_COLUMNS},
                           **{n_: (fmts[i % rm.NSTATE_CH] if i < nv2 else fq[(i - nv2) % rm.NSTATE_COMP_CH])
                              for i, n_ in enumerate(rm.state_names())}},
        "state_columns_are": "state registers after the tick",
        "registers": [int(r) for r in regs],
        "amplifier": {"supply_voltage_v": amp.supply_voltage_v, "main_cycle_hz": amp.main_cycle_hz,
                      "max_mean_voltage_v": amp.max_mean_voltage_v, "counts_per_cycle": amp.counts_per_cycle,
                      "duty_max": amp.duty_max},
        "register_names": register_names(),
        "initial_state": [int(s) for s in initial_state],
        "counters_final": dict(zip(rm.COUNTER_NAMES, map(int, counters))),
        "params_file": params_file, "params_name": params_name,
        "meta": meta,
    }


def write_table(out_dir, header: dict, table: np.ndarray) -> None:
    """Write ``header.json`` (``ticks`` set from ``table``) and ``vectors.csv`` into ``out_dir``."""
    out = Path(out_dir)
    header = dict(header, ticks=int(table.shape[0]))
    (out / "header.json").write_text(json.dumps(header, indent=1) + "\n")
    with (out / "vectors.csv").open("w") as fh:
        fh.write(",".join(columns()) + "\n")
        np.savetxt(fh, table, fmt="%d", delimiter=",")


@dataclass
class CheckResult:
    """Outcome of :func:`check_vectors`."""
    ticks: int
    mismatches: int                 # number of mismatching (tick, column) cells
    first_tick: int | None = None
    first_column: str | None = None
    expected: int | None = None     # model value at the first mismatch
    found: int | None = None        # file value at the first mismatch

    @property
    def ok(self) -> bool:
        """True if every cell matched."""
        return self.mismatches == 0


def read_vectors(vec_dir) -> tuple[dict, np.ndarray]:
    """Read a vector set; returns ``(header, table int64 (N, ncol))``."""
    d = Path(vec_dir)
    header = read_json(d / "header.json")
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise InputError(str(d / "header.json"), "format", f"not a {FORMAT_NAME} header")
    csv = d / "vectors.csv"
    lines = read_text(csv, kind="CSV").splitlines()
    if lines[0].strip().split(",") != header.get("columns"):
        raise InputError(str(csv), "(header line)", "CSV columns differ from header.json")
    if len(lines) < 2:
        raise InputError(str(csv), "(file)", "no vector rows after the header line")
    try:
        table = np.loadtxt(lines[1:], dtype=np.int64, delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InputError(str(csv), "(file)", f"not a table of integers: {exc}") from None
    if table.shape[1] != len(header["columns"]):
        raise InputError(str(csv), "(file)", f"rows hold {table.shape[1]} values, header.json names "
                                             f"{len(header['columns'])} columns")
    return header, table


def load_checked(vec_dir) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Read a vector set and check it before any work: ``(header, table, regs, initial_state, adc)``.

    Refuses (:class:`twin.errors.InputError`, naming file, entry and range) another datapath
    version, registers or an initial state outside their allowed ranges (DATAPATH.md
    sections 4, 5) and ADC codes outside s16. A version-2 set (62 registers, 60 state
    words) is read as version 3 with the compensation off (:func:`regmap.upgrade_v2`);
    its table keeps its 60 state columns.
    """
    header, table = read_vectors(vec_dir)
    src = str(Path(vec_dir) / "header.json")
    ver = header.get("datapath_version")
    if ver not in (rm.DATAPATH_VERSION, rm.DATAPATH_VERSION_V2):
        raise InputError(src, "datapath_version", f"{ver!r}: this model implements datapath version "
                                                  f"{rm.DATAPATH_VERSION} (and reads {rm.DATAPATH_VERSION_V2}; DATAPATH.md)")
    regs_in, state_in = header.get("registers", []), header.get("initial_state", [])
    if ver == rm.DATAPATH_VERSION_V2:
        if len(regs_in) != rm.NREG_V2 or len(state_in) != rm.NSTATE_V2:
            raise InputError(src, "registers", f"a datapath version {ver} header holds {rm.NREG_V2} registers and "
                                               f"{rm.NSTATE_V2} state words, found {len(regs_in)} and {len(state_in)}")
        if regs_in[rm.R_VERSION] != ver:
            raise InputError(src, "registers[0] (version)", f"{regs_in[rm.R_VERSION]!r}, the header says {ver}")
        regs_in, state_in = (list(map(int, v)) for v in rm.upgrade_v2(regs_in, state_in))
    rm.check_registers(regs_in, src)
    rm.check_state(state_in, src)
    regs = np.array(regs_in, dtype=np.int64)
    state = np.array(state_in, dtype=np.int64)
    adc = np.ascontiguousarray(table[:, 1:1 + fm.NADC])
    if adc.size and (adc.min() < fm.ADC_MIN or adc.max() > fm.ADC_MAX):
        k, j = np.argwhere((adc < fm.ADC_MIN) | (adc > fm.ADC_MAX))[0]
        raise InputError(str(Path(vec_dir) / "vectors.csv"), f"tick {int(table[k, 0])}, {ADC_COLUMNS[j]}",
                         f"{int(adc[k, j])} outside the s16 ADC range [{fm.ADC_MIN}, {fm.ADC_MAX}]")
    return header, table, regs, state, adc


def check_vectors(vec_dir) -> CheckResult:
    """Re-run the model on a vector set's ADC codes and compare every column.

    The registers and initial state are taken from ``header.json`` (what
    the RTL was loaded with), so a dump from an RTL simulation in the same
    format can be checked directly.
    """
    header, table, regs, state, adc = load_checked(vec_dir)
    n = table.shape[0]
    duty = np.zeros((n, fm.NCHANNEL), np.int64)
    trace = np.zeros((n, rm.NSTATE), np.int64)
    fw_run(regs, state, make_counters(), adc, duty, trace)
    expect = np.hstack([np.arange(n, dtype=np.int64)[:, None], adc, duty, trace])[:, :table.shape[1]]
    bad = expect != table
    count = int(bad.sum())
    if count == 0:
        return CheckResult(n, 0)
    k, j = np.argwhere(bad)[0]
    return CheckResult(n, count, int(k), header["columns"][j], int(expect[k, j]), int(table[k, j]))

"""``docs/rig-and-scenarios.md`` generated from the file readers themselves.

Every key of a rig, scenario or controller file is read through :class:`twin.tomlread.Table`, whose
methods carry the key's type, allowed range and default. This module records those calls while the
readers load the shipped files (the reference rig, the plain-rotor example, every scenario and every
controller set), and writes one table per file kind: key, type, unit (from the key's suffix), allowed
range, default. ``python -m twin.docs_inputs > docs/rig-and-scenarios.md`` writes the page;
``tests/test_docs.py`` checks that every key the readers read is on it.
"""
from __future__ import annotations

import contextlib
import io
import re
import sys
from pathlib import Path

from twin import tomlread
from twin.checks import num

ROOT = Path(__file__).resolve().parents[1]

#: unit of a key by its suffix (the file format's rule: SI units in every key name)
SUFFIX_UNITS = (
    ("_n_m_s_per_rad", "N m s/rad"), ("_n_m_per_rad", "N m/rad"), ("_n_s_per_m", "N s/m"),
    ("_n_per_m", "N/m"), ("_w_per_kg", "W/kg"), ("_w_per_k", "W/K"), ("_w_per_m_k", "W/(m K)"),
    ("_j_per_kg_k", "J/(kg K)"), ("_j_per_k", "J/K"), ("_kg_per_s", "kg/s"), ("_kg_m3", "kg/m^3"),
    ("_kg_m2", "kg m^2"), ("_w_per_n2m2", "W/(N m)^2"), ("_n_m_per_a", "N m/A"), ("_a_s_per_m", "A s/m"),
    ("_a_per_m_s", "A/(m s)"), ("_a_per_m", "A/m"), ("_v_per_a_s", "V/(A s)"), ("_v_per_a", "V/A"),
    ("_s_per_m", "S/m"), ("_per_k", "1/K"), ("_m2", "m^2"), ("_g_mm", "g mm"), ("_rpm", "rpm"), ("_deg", "deg"), ("_hz", "Hz"), ("_ohm", "Ohm"),
    ("_pa", "Pa"), ("_kg", "kg"), ("_m", "m"), ("_s", "s"), ("_v", "V"), ("_a", "A"), ("_h", "H"),
    ("_t", "T"), ("_w", "W"), ("_c", "°C"), ("_um", "um"),
)

KIND_TEXT = {"number": "number", "integer": "integer", "string": "string", "boolean": "true/false",
             "numbers": "array of numbers", "strings": "array of strings", "table": "table",
             "tables": "array of tables"}


def unit_of(key: str) -> str:
    leaf = key.rsplit(".", 1)[-1]
    for suffix, unit in SUFFIX_UNITS:
        if leaf.endswith(suffix):
            return unit
    return ""


def _range(kind: str, kw: dict) -> str:
    if kw.get("choices"):
        return ", ".join(f"`{c}`" for c in kw["choices"])
    lo, hi = kw.get("lo"), kw.get("hi")
    if lo is None and hi is None:
        return ""
    if kind == "integer":
        lo, hi = (None if v is None else str(int(v)) for v in (lo, hi))
        return f">= {lo}" if hi is None else f"[{lo}, {hi}]"
    if hi is None:
        return f"{'>' if kw.get('lo_open') else '>='} {num(lo)}"
    if lo is None:
        return f"<= {num(hi)}"
    return f"{'(' if kw.get('lo_open') else '['}{num(lo)}, {num(hi)}]"


def _default(kind: str, kw: dict) -> str:
    if kind in ("table", "tables"):
        return "optional" if kw.get("required") is False else "required"
    if "default" not in kw or kw["default"] is None:
        return "required" if kind not in ("numbers", "strings") else ""
    d = kw["default"]
    if isinstance(d, bool):
        return "true" if d else "false"
    if isinstance(d, (list, tuple)):
        return "[" + ", ".join(num(v) for v in d) + "]"
    return f"`{d}`" if isinstance(d, str) else num(d)


def file_kind(source: str) -> str:
    """``rig``, ``controller`` or ``scenario``: which reader a file belongs to, by where it lies."""
    parts = Path(source).resolve().parts
    if "params" in parts and "firmware_model" in parts:
        return "controller"
    return "rig" if "rigs" in parts else "scenario"


class _Recorder:
    """Wraps the :class:`Table` readers and collects ``(file kind, key) -> (kind, kwargs)``."""

    METHODS = ("number", "integer", "string", "boolean", "numbers", "strings", "table", "tables")

    def __init__(self):
        self.keys: dict[tuple[str, str], tuple[str, dict]] = {}

    @contextlib.contextmanager
    def active(self):
        saved = {m: getattr(tomlread.Table, m) for m in self.METHODS}
        rec = self

        def wrap(method, original):
            def call(table, name, **kw):
                key = re.sub(r"\[\d+\]", "[]", table.key(name))
                rec.keys.setdefault((file_kind(table.source), key), (method, kw))
                return original(table, name, **kw)
            return call
        try:
            for m, f in saved.items():
                setattr(tomlread.Table, m, wrap(m, f))
            yield self
        finally:
            for m, f in saved.items():
                setattr(tomlread.Table, m, f)


#: a plain rotor on linear supports (the minimal rig form)
PLAIN_RIG = ROOT / "scenarios" / "rigs" / "examples" / "plain_rotor.toml"


def collect() -> dict[tuple[str, str], tuple[str, dict]]:
    """Load every shipped rig, scenario and controller file with the readers recorded."""
    from firmware_model.params import load_params
    from twin.inputs.rig import load_rig
    from twin.inputs.scenario import load_scenario
    from twin.thermal.params import load_thermal_rig
    rec = _Recorder()
    with rec.active(), contextlib.redirect_stderr(io.StringIO()):   # plausibility warnings stay quiet
        for path in (ROOT / "scenarios" / "rigs" / "reference.toml", PLAIN_RIG):
            if path.exists():
                load_rig(path)
        load_thermal_rig(ROOT / "scenarios" / "rigs" / "reference.toml")
        for path in sorted((ROOT / "scenarios").glob("*.toml")) + sorted((ROOT / "scenarios").glob("faults/*.toml")):
            load_scenario(path)
        for path in sorted((ROOT / "firmware_model" / "params").glob("*.toml")):
            load_params(path)
    return rec.keys


INTRO = """# Rig, scenario and controller files

All three are TOML files read by strict readers: every key is checked against its type and allowed
range, unknown keys are errors (this is how a wrong unit suffix, `length_mm` for `length_m`, is
caught), and every error is one line naming the file, the key and the allowed range (exit status 2),
before anything runs. SI units are in every key name (`_m`, `_hz`, `_n_per_m`, ...); `rpm`, `deg` and
`g_mm` only where the key says so. Paths inside a file are relative to that file.

This page is generated from the readers (`python -m twin.docs_inputs > docs/rig-and-scenarios.md`)
while they load every shipped file, so it lists what the code accepts. `[]` in a key stands for an
entry of an array of tables (`[[rotor.elements]]`). "required" means the key has no default; a required
key of an optional table is required only when the table is there.

## Rig files

`scenarios/rigs/reference.toml` is the reference rig, every value commented with its source
([reference-rig.md](reference-rig.md)); `scenarios/rigs/examples/plain_rotor.toml` the minimal form, a
plain rotor on linear supports for cross-checks with other rotordynamics codes. `twin run`,
`twin sensitivity`, `twin design` and the closed-loop Campbell diagram need a rig with `[amb]`,
`[sensors]`, `[amplifier]`, `[stator]` and the locations of paper Fig. 2; `twin thermal` and
`twin plan` need `[losses]` and `[thermal]` too.

Values that are allowed but implausible for a high-speed AMB spindle print a warning with the plausible
range and the usual unit slip (`twin/inputs/rig.py`, `PLAUSIBLE_*`): for example a density outside
[1000, 22000] kg/m^3 (g/cm^3 written as kg/m^3?) or a diameter outside [0.001, 0.5] m.

Conventions: z along the shaft from node 0; degrees of freedom per node `[x, phi_y, y, phi_x]` with
`phi_y = dx/dz`, `phi_x = -dy/dz` (paper Eq. 1); positive spin turns x towards y; relative deflections
are rotor minus stator. A location is `{ node = i }` or `{ z_m = z }`.
"""

SCENARIO_TEXT = """
## Scenario files

A scenario names its rig and its first controller set and describes the run: the speed profile
(`[[speed]]` ramps and holds, or a fatigue `[cycle]`), controller switches (`[[switch]]` at a time or a
speed), faults (`[[fault]]`) and what the simulation includes (`[simulation]`). `name` becomes the
output file names, so it may hold letters, digits and `_ - . +` only. A switch or fault that could
never fire (a speed the profile never reaches, a time at or after the end) is an error. The shipped
scenarios are listed in [simulator.md](simulator.md).

Fault kinds: `sensor_lost` (with `channel`), `supply_dip` (with `supply_voltage_v`), `unbalance_jump`
(with `unbalance_g_mm`, `phase_deg`, `location`), `controller_off` (an amplifier trip); each with
`at_time_s` and optional `duration_s` (default: to the end).
"""

CONTROLLER_TEXT = """
## Controller parameter sets

`firmware_model/params/*.toml`: the 22 parameters of paper Fig. 10A and the bias current, quantised into
the FPGA's registers for the rig's amplifier ([firmware.md](firmware.md);
`firmware_model/params.py` and `firmware_model/DATAPATH.md` section 4 give the register ranges a set
must also fit). `twin design` writes such files.
"""


#: allowed values that depend on the file's other contents (the shipped file's numbers would mislead)
DEPENDENT = (
    (r"^rotor\.(disks|unbalances)\[\]\.z_m$|^rotor\.locations\.\w+\.z_m$",
     "on the rotor: 0 .. its length (or give `node` instead)"),
    (r"\.node$", "a rotor node: 0 .. the last node (or give `z_m` instead)"),
    (r"^stator\.(attachment\.\w+|default_body)$", "a `stator.bodies[].name`"),
    (r"^stator\.springs\[\]\.between$", "two of `stator.bodies[].name` or `ground`"),
    (r"^(cycle\.(low|high)_rpm|speed\[\]\.to_rpm|switch\[\]\.at_speed_rpm)$", "0 .. the rig's `rig.max_speed_rpm`"),
    (r"^fault\[\]\.supply_voltage_v$", "0 .. the rig's `amplifier.supply_voltage_v`"),
    (r"^(fault|switch)\[\]\.at_time_s$", "0 .. before the end of the speed profile"),
)
#: keys the shipped files never exercise (an alternative form), stated by hand
EXTRA = {"scenario": {"switch[].at_time_s": ("number", {"lo": 0.0})}}
#: keys whose default is another key's value, stated by hand
DEFAULT_OF = {"controller": {"lower_bias_current_a": "`bias_current_a`"}}


def _table(keys, kind_of_file: str) -> list[str]:
    rows = ["| key | type | unit | allowed | default |", "| --- | --- | --- | --- | --- |"]
    entries = {key: v for (f, key), v in keys.items() if f == kind_of_file}
    for key, v in EXTRA.get(kind_of_file, {}).items():
        entries.setdefault(key, v)
    for key, (kind, kw) in sorted(entries.items()):
        allowed = next((text for rx, text in DEPENDENT if re.search(rx, key)), None) or _range(kind, kw)
        default = _default(kind, kw)
        if key.endswith(".name") and kind == "string" and kw.get("default"):
            default = "the file's name"
        if key.endswith(".at_time_s") or key.endswith(".at_speed_rpm"):
            default = "one of the two"
        default = DEFAULT_OF.get(kind_of_file, {}).get(key, default)
        rows.append(f"| `{key}` | {KIND_TEXT[kind]} | {unit_of(key)} | {allowed} | {default} |")
    return rows


def render() -> str:
    keys = collect()
    out = [INTRO, *_table(keys, "rig"), SCENARIO_TEXT, *_table(keys, "scenario"), CONTROLLER_TEXT,
           *_table(keys, "controller")]
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":
    sys.stdout.write(render())

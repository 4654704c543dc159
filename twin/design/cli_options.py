"""The options the ``twin design`` commands share, and their parsing into the keywords of the design.

Each ``add_*`` function adds a group of options to a subcommand's parser; each function of the
same group without ``add_`` turns the parsed values into keywords of
:func:`twin.design.procedure.design` (and so of the sweep's and the map's designs) or into checked
inputs, raising :class:`twin.errors.InputError` that names the option before anything runs. The
command modules (``cli_single``, ``cli_sweep``, ``cli_map``, ``cli_explain``, ``cli_bench``,
``cli_gamma``) import from here; this module imports none of them.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from twin import checks
from twin.errors import InputError

#: the optimisers of Eq. 22 (as :data:`twin.design.optimize.METHODS`; kept here so ``twin --help`` stays light)
METHODS, DEFAULT_METHOD = ("sqp", "lse", "trust"), "trust"

#: speed-set rounds per design in a sweep (a continued design starts from its neighbour's speed sets)
SWEEP_MAX_ROUNDS = 6
#: the trust method's relative tolerance in a sweep's chain and redo designs: with 1e-6 a warm polish
#: crawls (measured at 2.5 A from the shipped 2.4 A set with a 90 s budget: 1e-6 spent it in one round,
#: gamma 1.1592, Gamma up to 1.185, 109 s; 1e-5 had time for a second round: gamma 1.1584, Gamma flat, 94 s)
SWEEP_TRUST_FTOL = 1e-5

#: the rig positional's help in every command but ``twin design single``
RIG_HELP = "rig file (TOML) with [amb], sensors and amplifier"


# --- values ---------------------------------------------------------------------------------------------------

def bias(text: str, option: str = "--bias-a") -> float:
    """A bias current in A, in ``(0, BIAS_MAX_A]``."""
    from firmware_model.params import BIAS_MAX_A
    try:
        v = float(text)
    except ValueError:
        raise InputError("command line", option, f"{text!r} is not a number; expected a bias current in A") from None
    if not 0.0 < v <= BIAS_MAX_A:
        raise InputError("command line", option, f"{v!r} A is outside the allowed range (0, {BIAS_MAX_A:g}] A")
    return v


def refuse_decimal_comma(text: str, option: str, one: str) -> None:
    """:func:`twin.checks.refuse_decimal_comma` (lists written ``2.0,4.0``) as an error naming ``option``."""
    try:
        checks.refuse_decimal_comma(text, one, "2.0,4.0")
    except argparse.ArgumentTypeError as exc:
        raise InputError("command line", option, str(exc)) from None


def bias_range(text: str, option: str = "--bias-a") -> list[float]:
    """``FROM:TO:STEP`` (A, inclusive) or a comma list ``2.4,2.6,3.0`` -> the bias currents."""
    if "," in text or ":" not in text:
        refuse_decimal_comma(text, option, "2.4")
        vals = [bias(v.strip(), option) for v in text.split(",") if v.strip()]
        if not vals:
            raise InputError("command line", option, "empty list; expected FROM:TO:STEP or A,B,...")
        return vals
    parts = text.split(":")
    if len(parts) != 3:
        raise InputError("command line", option, f"{text!r}: expected FROM:TO:STEP in A, e.g. 1.5:6.5:0.1")
    lo, hi = bias(parts[0], option), bias(parts[1], option)
    try:
        step = float(parts[2])
    except ValueError:
        raise InputError("command line", option, f"step {parts[2]!r} is not a number") from None
    if not step > 0:
        raise InputError("command line", option, f"step {step!r} A must be > 0")
    if hi < lo:
        raise InputError("command line", option, f"{text!r} is an inverted range (TO {hi!r} < FROM {lo!r})")
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return [round(lo + k * step, 9) for k in range(n)]


def speed_list(text: str, option: str) -> list[float]:
    """``"0,9700,21500,31000"`` -> speeds in rpm (each in 0 .. 40,000 rpm, at least one)."""
    vals = []
    for part in text.split(","):
        part = part.strip().replace("_", "")
        if not part:
            continue
        try:
            v = float(part)
        except ValueError:
            raise InputError("command line", option, f"{part!r} is not a number; expected speeds in rpm, "
                             "e.g. 0,9700,21500,31000") from None
        if not 0.0 <= v <= 40_000.0:
            raise InputError("command line", option, f"{v:g} rpm is outside the allowed range 0 .. 40,000 rpm")
        vals.append(v)
    if not vals:
        raise InputError("command line", option, "empty list; expected speeds in rpm, e.g. 0,31000")
    return sorted(set(vals))


def given_speeds(a) -> dict[str, list[float]]:
    """``--g-speeds-rpm`` / ``--s-speeds-rpm`` as far as given: ``{"G": [...], "S": [...]}`` (rpm)."""
    return {k: speed_list(v, f"--{k.lower()}-speeds-rpm") for k, v in (("G", a.g_speeds_rpm), ("S", a.s_speeds_rpm))
            if v is not None}


def _pair(text: str, option: str, lo: float, hi: float, unit: str) -> tuple[float, float]:
    """``"V"`` or ``"U,L"`` -> ``(upper, lower)`` in ``[lo, hi]``."""
    parts = [v.strip() for v in text.split(",") if v.strip()]
    if len(parts) not in (1, 2):
        raise InputError("command line", option, f"{text!r}: expected one value or upper,lower")
    vals = []
    for v in parts:
        try:
            x = float(v)
        except ValueError:
            raise InputError("command line", option, f"{v!r} is not a number ({unit})") from None
        if not lo <= x <= hi:
            raise InputError("command line", option, f"{x:g} {unit} is outside the allowed range [{lo:g}, {hi:g}]")
        vals.append(x)
    return (vals[0], vals[-1])


def check_comp_from_rpm(rpm: float) -> None:
    """``--comp-from-rpm`` checked: the notch's start speed in [0, 40,000] rpm."""
    if not 0.0 <= rpm <= 40_000.0:
        raise InputError("command line", "--comp-from-rpm", f"{rpm:g} rpm is outside 0 .. 40,000 rpm")


# --- inputs read from files -----------------------------------------------------------------------------------

def design_rig(path: str):
    """Load a rig and check that it can serve a design, before any output exists."""
    from twin.inputs.rig import load_rig, require_controlled_rig
    rig = load_rig(path)
    require_controlled_rig(rig, "a controller design")
    if len(rig.rotor.unbalances) != 4:
        raise InputError(path, "rotor.unbalances", f"the design's unbalance input needs the four unbalance planes "
                         f"of paper Fig. 9; the rig has {len(rig.rotor.unbalances)}")
    return rig


def resumed(path: str, bias_a: float):
    """Parameters, design speeds and whether the firmware's Tustin loops were in Eq. 22 (``tustin``
    ``in_objective``) of an earlier design's JSON, checked before anything runs."""
    from twin.design import structure as S
    d = checks.read_json(path, "--resume")
    if not isinstance(d, dict) or not isinstance(d.get("parameters"), dict):
        raise InputError(path, "parameters", "missing: not a design file written by `twin design`")
    if d.get("bias_current_a") is None or abs(float(d["bias_current_a"]) - bias_a) > 1e-9:
        raise InputError(path, "bias_current_a", f"{d.get('bias_current_a')!r} A, but --bias-a is {bias_a:g} A")
    missing = [n for n in S.NAMES if not isinstance(d["parameters"].get(n), (int, float))]
    if missing:
        raise InputError(path, "parameters", f"missing or not a number: {', '.join(missing)}")
    lp = d.get("current_lowpass_enabled", [True, True])
    speeds = {k: d.get(f"design_speeds_{k}_rpm") for k in ("G", "S")}
    for k, v in speeds.items():
        if not isinstance(v, list) or not all(isinstance(x, (int, float)) and 0 <= x <= 40_000 for x in v):
            raise InputError(path, f"design_speeds_{k}_rpm", "a list of speeds in 0 .. 40,000 rpm")
    theta = np.array([float(d["parameters"][n]) for n in S.NAMES])
    st = S.Structure(bias_a, (bool(lp[0]), bool(lp[1])))
    from twin.design.sweep import continuation
    return S.to_params(theta, st, name="resumed"), speeds, continuation(d)[1]


def output_dir(text: str, names: tuple[str, ...] = (), *, overwrite: bool = False) -> Path:
    """``--out`` checked (and, with ``names``, that none of those outputs exists unless ``overwrite``), then
    created."""
    out = checks.check_output_dir(text, "--out")
    if names:
        checks.check_new_outputs([out / n for n in names], "--out", overwrite=overwrite)
    out.mkdir(parents=True, exist_ok=True)
    return out


def progress(prefix=""):
    """A ``log(*msg)`` that prints one line to stderr."""
    def show(*msg):
        print(prefix + " ".join(str(m) for m in msg), file=sys.stderr, flush=True)
    return show


# --- option groups --------------------------------------------------------------------------------------------

def add_evaluation_budget(p: argparse.ArgumentParser) -> None:
    p.add_argument("--max-evaluations", type=checks.positive_int, metavar="N",
                   help="per design: start no new start, round or repeated optimisation after N objective "
                   "evaluations (unlike --max-minutes, the same result on any machine and load)")


def evaluation_budget(a) -> dict:
    """The ``design()`` keyword of :func:`add_evaluation_budget` for a sweep's or a map's designs, only when given
    (the cache keys of those without it stay)."""
    return {} if a.max_evaluations is None else {"max_evaluations": a.max_evaluations}


def add_cluster(p: argparse.ArgumentParser) -> None:
    """Where the Dask tasks of a sweep or a map run (:mod:`twin.batch.cluster`)."""
    p.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("--workers", type=checks.positive_int, default=2, help="local worker processes (default 2)")


def batch_outputs(a) -> tuple[Path, str, str]:
    """A sweep's or a map's ``--out`` checked and created and its ``--scheduler`` checked (something must answer
    there): the output folder, and the absolute paths of the rig and of that folder that the workers are given."""
    out = output_dir(a.out)
    if a.scheduler:
        from twin.batch import cluster
        cluster.check_scheduler(a.scheduler)
    return out, str(Path(a.rig).resolve()), str(out.resolve())


class Workers:
    """The Dask client of :func:`add_cluster`'s options: opened at the first :meth:`client` (a local cluster of
    ``--workers`` processes, or ``--scheduler``'s), closed on leaving the ``with`` block."""

    def __init__(self, a):
        self._scheduler, self._workers = a.scheduler, a.workers
        self._client = self._local = None

    def client(self):
        from twin.batch import cluster
        if self._client is None:
            self._client, self._local = cluster.client_for(self._scheduler, self._workers)
        return self._client

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc) -> None:
        from twin.batch import cluster
        cluster.close(self._client, self._local)


def add_levers(p: argparse.ArgumentParser, *, lower_bias: bool = True) -> None:
    """The levers below the paper's bias (its Section 5): synchronous compensation, less position noise, and
    (``lower_bias``) a different bias in the lower bearing."""
    if lower_bias:
        p.add_argument("--lower-bias-a", metavar="A", help="bias current of the lower bearing where it differs "
                       "from --bias-a, which is then the upper one's (A, in (0, 9.5]; dissimilar bias)")
    p.add_argument("--compensation", choices=("off", "force-free"), default="off",
                   help="the firmware's synchronous notch in the design model: force-free (the 1x of the position "
                   "signals removed before the controller, at every speed from --comp-from-rpm; default off)")
    p.add_argument("--comp-gain-per-s", default="60", metavar="K[,K]",
                   help="with --compensation: notch gain k of the upper[,lower] bearing (1/s, in [0, 4000]; "
                   "default 60, the shipped force-free set's)")
    p.add_argument("--comp-phase-deg", default="-30,-60", metavar="XI[,XI]",
                   help="with --compensation: notch phase xi of the upper[,lower] bearing (deg, in [-180, 180]; "
                   "default -30,-60, the shipped force-free set's)")
    p.add_argument("--comp-from-rpm", type=float, default=13_000.0, metavar="R",
                   help="with --compensation: the notch runs from this speed up (rpm, in [0, 40,000]; default "
                   "13,000: above the rigid-body criticals, which the run-up passes with the bearings' 1x force)")
    p.add_argument("--position-noise-um", type=checks.positive_float, metavar="U",
                   help="position noise level n_q,max of Eq. 14 (µm; default the paper's 1.0, which includes the "
                   "sensor target's scratches; 0.4 is the paper's sensor noise without them)")


def levers(a) -> dict:
    """The ``design()`` keywords of :func:`add_levers` (only those given: cache keys stay as they were)."""
    opts = {}
    if getattr(a, "lower_bias_a", None) is not None:
        opts["lower_bias_a"] = bias(a.lower_bias_a, "--lower-bias-a")
    if a.compensation != "off":
        check_comp_from_rpm(a.comp_from_rpm)
        opts["compensation"] = {"mode": "force_free",
                                "gain_per_s": list(_pair(a.comp_gain_per_s, "--comp-gain-per-s", 0.0, 4000.0, "1/s")),
                                "phase_deg": list(_pair(a.comp_phase_deg, "--comp-phase-deg", -180.0, 180.0, "deg")),
                                "from_rpm": float(a.comp_from_rpm)}
    if a.position_noise_um is not None:
        opts["position_noise_m"] = a.position_noise_um * 1e-6
    return opts


def add_s_objective(p: argparse.ArgumentParser) -> None:
    p.add_argument("--s-objective", choices=("full", "diagonal"), default="full",
                   help="W_S S in Eq. 22: the full matrix (the paper's, default) or its diagonal W_S S_ii "
                   "with the full ||W_S S|| bounded by --s-full-bound")
    p.add_argument("--s-full-bound", type=checks.positive_float, default=1.6, metavar="B",
                   help="with --s-objective diagonal: the full ||W_S S|| weighted by 1/this in Eq. 22, so "
                   "||W_S S|| <= this whenever gamma <= 1 and about gamma x this at an optimum (default 1.6, the "
                   "largest value of the paper's designs; for a hard limit L at a gamma g give L/g)")


def s_objective(a) -> dict:
    """The ``design()`` keywords of :func:`add_s_objective`."""
    return {"s_objective": a.s_objective, "s_bound": a.s_full_bound}

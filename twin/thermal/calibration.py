"""Calibration of ``[losses]``/``[thermal]`` values to the paper's Section 4 facts (``twin calibrate-thermal``).

The rotordynamic ``twin calibrate`` (:mod:`twin.calibrate`) evaluates its
targets on the linear closed loop; these targets are temperatures over cycles,
so this is a small least squares of its own with the same kind of file (each
target with the paper's value, tolerance, weight and source; each tunable with
bounds, prior and reason), the same residuals (``weight (model - value) /
tolerance``, a bound fitted one tolerance inside, zero when met; a prior
``prior_weight (v - v_start) / prior_sigma``), ``scipy.optimize.least_squares``
(trust-region reflective) over the tunables scaled to [0, 1], the same report
(target / paper / before / after) and the rig written back with
:func:`twin.calibrate.write.edit_line` (only the calibrated lines change, each
commented with the targets it serves and its old value).

Calibration file::

    [calibration]
    name = "thermal_section4"
    initial_acceleration_s = 150.0   # 0 -> 15,000 rpm before the cycling (cycles counted after it)
    prior_weight = 0.1

    [[tunable]]
    name = "losses.amb_rotor_loss_factor"    # losses.<key>, thermal.<key>, thermal.rotor_nodes[i].<key>
    lo = 0.05
    hi = 5.0
    reason = "..."

    [[target]]
    name = "cycles_to_94c_at_3p5a"
    quantity = "cycles_to_c"      # cycles_to_c (needs temperature_c) | steady_upper_c
    bias_current_a = 3.5
    t30k_s = 2.0
    t15k_s = 2.0
    temperature_c = 94.0
    compare = "equal"             # equal | at_least | at_most
    value = 387.0
    tolerance = 10.0
    weight = 1.0
    source = "paper Section 4, Fig. 15"
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from twin.errors import InputError
from twin.tomlread import load_toml

QUANTITIES = ("cycles_to_c", "steady_upper_c")
COMPARE = ("equal", "at_least", "at_most")
MAX_CYCLES = 20000
_TUNABLE = re.compile(r"^(losses|thermal)\.(?:rotor_nodes\[(\d+)\]\.)?([a-z0-9_]+)$")


@dataclass(frozen=True)
class Target:
    name: str
    quantity: str
    bias_current_a: float
    t30k_s: float
    t15k_s: float
    temperature_c: float | None
    compare: str
    value: float
    tolerance: float
    weight: float
    source: str

    def residual(self, model: float) -> float:
        d = (model - self.value) / self.tolerance
        if self.compare == "at_least":
            d = min(0.0, d - 1.0)
        elif self.compare == "at_most":
            d = max(0.0, d + 1.0)
        return self.weight * d

    def met(self, model: float) -> bool:
        if self.compare == "equal":
            return abs(model - self.value) <= self.tolerance
        return model >= self.value if self.compare == "at_least" else model <= self.value


@dataclass(frozen=True)
class Tunable:
    name: str
    lo: float
    hi: float
    prior_sigma: float
    reason: str


@dataclass(frozen=True)
class Calibration:
    name: str
    source: str
    initial_acceleration_s: float
    prior_weight: float
    tunables: tuple[Tunable, ...]
    targets: tuple[Target, ...]


def load_calibration(path) -> Calibration:
    """Read a thermal calibration file; InputError naming file, key and allowed range."""
    top = load_toml(path)
    c = top.table("calibration")
    name = c.string("name")
    c.string("description", default="")
    acc = c.number("initial_acceleration_s", lo=0, hi=3600, default=150.0)
    pw = c.number("prior_weight", lo=0, hi=100, default=0.1)
    c.done()
    tunables = []
    for t in top.tables("tunable", min_count=1):
        nm = t.string("name")
        if not _TUNABLE.match(nm):
            raise t.error("name", f"{nm!r}: expected losses.<key>, thermal.<key> or thermal.rotor_nodes[i].<key>")
        lo = t.number("lo")
        hi = t.number("hi")
        if hi <= lo:
            raise t.error("hi", f"must be above lo = {lo:g}")
        tunables.append(Tunable(nm, lo, hi, t.number("prior_sigma", lo=0, lo_open=True, default=(hi - lo) / 2),
                                t.string("reason", default="")))
        t.done()
    targets = []
    for t in top.tables("target", min_count=1):
        q = t.string("quantity", choices=QUANTITIES)
        targets.append(Target(
            name=t.string("name"), quantity=q,
            bias_current_a=t.number("bias_current_a", lo=0, lo_open=True, hi=20),
            t30k_s=t.number("t30k_s", lo=0, lo_open=True, hi=3600),
            t15k_s=t.number("t15k_s", lo=0, lo_open=True, hi=3600),
            temperature_c=t.number("temperature_c", lo=-50, hi=1000) if q == "cycles_to_c" else None,
            compare=t.string("compare", choices=COMPARE, default="equal"),
            value=t.number("value"), tolerance=t.number("tolerance", lo=0, lo_open=True),
            weight=t.number("weight", lo=0, default=1.0), source=t.string("source")))
        t.done()
    top.done()
    return Calibration(name, str(path), acc, pw, tuple(tunables), tuple(targets))


def get_value(trig, name: str) -> float:
    """Current value of a tunable in a :class:`twin.thermal.params.ThermalRig`."""
    table, idx, key = _TUNABLE.match(name).groups()
    obj = trig.losses if table == "losses" else trig.thermal
    if idx is not None:
        obj = obj.rotor_nodes[int(idx)]
    v = getattr(obj, key)
    if v is None or isinstance(v, (tuple, str)):
        raise InputError(name, "name", "not a numeric value of the rig (set it in the rig file first)")
    return float(v)


def set_value(trig, name: str, value: float):
    """A copy of the rig with one tunable changed."""
    table, idx, key = _TUNABLE.match(name).groups()
    if table == "losses":
        return replace(trig, losses=replace(trig.losses, **{key: value}))
    th = trig.thermal
    if idx is not None:
        nodes = list(th.rotor_nodes)
        nodes[int(idx)] = replace(nodes[int(idx)], **{key: value})
        return replace(trig, thermal=replace(th, rotor_nodes=tuple(nodes)))
    return replace(trig, thermal=replace(th, **{key: value}))


def evaluate(trig, cal: Calibration) -> list[float]:
    """Model value of every target."""
    from twin.thermal import cycle as C
    from twin.thermal.losses import loss_model
    from twin.thermal.network import build_network
    net = build_network(trig)
    models = {}

    def model(i_b):
        if i_b not in models:
            models[i_b] = loss_model(trig, i_b)
        return models[i_b]

    out = []
    for t in cal.targets:
        cyc = C.CycleTimes.paper(t.t30k_s, t.t15k_s)
        if t.quantity == "steady_upper_c":
            out.append(C.steady_upper_c(net, model(t.bias_current_a), cyc))
            continue
        prefix = ((cal.initial_acceleration_s, 0.0, cyc.low_rad_s, t.bias_current_a),) \
            if cal.initial_acceleration_s > 0 else ()
        n = 1000
        while True:
            res = C.simulate(net, lambda b, tb=t.bias_current_a: model(tb), cyc, n, prefix=prefix)
            k = C.cycles_to_limit(res.upper_c, t.temperature_c)
            if k is not None or n >= MAX_CYCLES or res.steady_c[net.upper] < t.temperature_c:
                break
            n *= 4
        # never reached: continue smoothly with the distance of the steady state below the temperature
        out.append(k if k is not None else MAX_CYCLES * (1.0 + t.temperature_c - float(res.steady_c[net.upper])))
    return out


@dataclass
class Fit:
    before: list[float]
    after: list[float]
    metrics_before: list[float]
    metrics_after: list[float]
    nfev: int
    serves: dict
    trig_after: object
    cost: float = 0.0               # half the sum of squared residuals at the optimum
    jac_values: object = None       # d residual / d tunable value at the optimum (targets, then priors)
    residuals: object = None


def calibrate(trig, cal: Calibration, *, max_evals: int = 200, start=None) -> Fit:
    """Least squares of the tunables against the targets (see the module docstring).

    ``start``: the tunables' values to start from (default the rig's); the priors stay centred on the rig's.
    """
    from scipy.optimize import least_squares
    names = [t.name for t in cal.tunables]
    lo = np.array([t.lo for t in cal.tunables])
    hi = np.array([t.hi for t in cal.tunables])
    v0 = np.array([get_value(trig, n) for n in names])
    for t, v in zip(cal.tunables, v0):
        if not t.lo <= v <= t.hi:
            raise InputError(cal.source, f"tunable {t.name}", f"the rig's value {v:g} is outside [{t.lo:g}, {t.hi:g}]")
    sig = np.array([t.prior_sigma for t in cal.tunables])

    def setup(x):
        s = trig
        for n, v in zip(names, lo + x * (hi - lo)):
            s = set_value(s, n, float(v))
        return s

    def resid(x):
        m = evaluate(setup(x), cal)
        r = [t.residual(v) for t, v in zip(cal.targets, m)]
        v = lo + x * (hi - lo)
        r += list(cal.prior_weight * (v - v0) / sig)
        return np.array(r)

    x0 = (v0 - lo) / (hi - lo) if start is None else (np.asarray(start, dtype=float) - lo) / (hi - lo)
    sol = least_squares(resid, x0, bounds=(0.0, 1.0), diff_step=1e-3, max_nfev=max_evals, x_scale=1.0)
    after = setup(sol.x)
    v1 = lo + sol.x * (hi - lo)
    # which targets each tunable moves most: those it moves at least 0.2 x as much as the tunable that moves them most
    # (elasticities: d residual / d ln v, so that the tunables' ranges do not decide)
    jac = np.abs(sol.jac[:len(cal.targets)] / (hi - lo) * np.maximum(np.abs(lo + sol.x * (hi - lo)), 1e-12))
    share = jac / np.maximum(jac.max(axis=1, keepdims=True), 1e-300)
    serves = {}
    for j, n in enumerate(names):
        order = [i for i in np.argsort(-share[:, j]) if share[i, j] >= 0.2][:3]
        serves[n] = [cal.targets[i].name for i in order]
    return Fit(list(v0), list(v1), evaluate(trig, cal), evaluate(after, cal), int(sol.nfev), serves, after,
               cost=float(sol.cost), jac_values=sol.jac / (hi - lo)[None, :], residuals=sol.fun)


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.4e}"


def report_rows(cal: Calibration, before: list[float], after: list[float] | None) -> list[dict]:
    rows = []
    for k, t in enumerate(cal.targets):
        a = None if after is None else after[k]
        rows.append({"target": t.name, "compare": t.compare, "paper": t.value, "tolerance": t.tolerance,
                     "before": float(before[k]), "after": None if a is None else float(a),
                     "met": bool(t.met(a if a is not None else before[k])),
                     "source": t.source})
    return rows


def text_table(rows: list[dict], fit: Fit | None, cal: Calibration) -> str:
    sym = {"equal": "=", "at_least": ">=", "at_most": "<="}
    lines = [f"{'target':34s} {'paper':>12s} {'before':>9s} {'after':>9s}  met", "-" * 72]
    for r in rows:
        lines.append(f"{r['target']:34s} {sym[r['compare']] + ' ' + _fmt(r['paper']) + ' +- ' + _fmt(r['tolerance']):>12s} "
                     f"{_fmt(r['before']):>9s} {_fmt(r['after']):>9s}  {'yes' if r['met'] else 'no'}")
    if fit is not None:
        lines += ["", f"{'tunable':48s} {'bounds':>16s} {'before':>9s} {'after':>9s}  serves most"]
        for t, a, b in zip(cal.tunables, fit.before, fit.after):
            lines.append(f"{t.name:48s} {'[' + _fmt(t.lo) + ', ' + _fmt(t.hi) + ']':>16s} {_fmt(a):>9s} "
                         f"{_fmt(b):>9s}  {', '.join(fit.serves[t.name])}")
    return "\n".join(lines)


def markdown(rows, fit: Fit | None, cal: Calibration) -> str:
    md = [f"# Thermal calibration `{cal.name}`", "", f"Calibration file: `{cal.source}`", "",
          "| target | paper | before | after | met |", "| --- | --- | --- | --- | --- |"]
    sym = {"equal": "", "at_least": ">= ", "at_most": "<= "}
    for r in rows:
        md.append(f"| `{r['target']}` | {sym[r['compare']]}{_fmt(r['paper'])} +- {_fmt(r['tolerance'])} | "
                  f"{_fmt(r['before'])} | {_fmt(r['after'])} | {'yes' if r['met'] else '**no**'} |")
    md += ["", "Sources:", ""] + [f"- `{r['target']}`: {r['source']}" for r in rows]
    if fit is not None:
        md += ["", "| tunable | bounds | before | after | serves most | why tunable |", "| --- | --- | --- | --- | --- | --- |"]
        for t, a, b in zip(cal.tunables, fit.before, fit.after):
            bound = " **On its bound**: the targets would move it further; the bound is physical (see the reason)." \
                if min(b - t.lo, t.hi - b) < 1e-3 * (t.hi - t.lo) else ""
            md.append(f"| `{t.name}` | [{_fmt(t.lo)}, {_fmt(t.hi)}] | {_fmt(a)} | {_fmt(b)} | "
                      f"{', '.join(fit.serves[t.name])} | {t.reason}{bound} |")
        for k, st in enumerate(getattr(fit, "starts", [])):
            md.append(("" if k else "\nStarts of the least squares (cost = half the sum of squared residuals):\n\n")
                      + f"- start {k + 1}: " + ", ".join(_fmt(v) for v in st["start"]) + " -> "
                      + ", ".join(_fmt(v) for v in st["after"]) + f", cost {st['cost']:.4g}, {st['nfev']} evaluations")
    return "\n".join(md) + "\n"


def rig_text(text: str, cal: Calibration, fit: Fit) -> str:
    """The rig file's text with the calibrated values (comments kept, old values noted)."""
    from twin.calibrate.write import _old_value, edit_line
    for t, v in zip(cal.tunables, fit.after):
        table, idx, key = _TUNABLE.match(t.name).groups()
        occ = 0
        if idx is not None:
            table, occ = "thermal.rotor_nodes", int(idx)
        old = _old_value(text, table, key, occ)
        note = "calibrated" + (f" for {', '.join(fit.serves[t.name])}" if fit.serves[t.name] else "") + f" (was {old})"
        text = edit_line(text, table, key, f"{v:.4g}", note, occ)
    return text


def run_calibration(args, posterior=None) -> int:
    """``twin calibrate-thermal``; ``posterior(trig, cal, fit) -> dict`` samples the posterior for ``--posterior``
    (:func:`twin.thermal.uncertainty.importance_posterior`, passed in by the command)."""
    from twin import checks
    from twin.thermal.params import load_thermal_rig
    trig = load_thermal_rig(args.rig)
    cal = load_calibration(args.targets)
    for t in cal.tunables:
        get_value(trig, t.name)
    if args.out:
        checks.check_output_file(args.out, "--out", overwrite=args.overwrite)
    if getattr(args, "posterior", None):
        checks.check_output_file(args.posterior, "--posterior", overwrite=args.overwrite)
        if args.evaluate:
            raise InputError("command line", "--posterior", "needs a fit (drop --evaluate)")
    rep = None
    if args.report:
        rep = checks.check_output_dir(args.report, "--report")
        checks.check_new_outputs([rep / f"{cal.name}.calibration.{e}" for e in ("json", "md")], "--report",
                                 overwrite=args.overwrite)
    before = evaluate(trig, cal)
    fit = None
    if args.evaluate:
        rows = report_rows(cal, before, None)
    else:
        print(f"calibrating {len(cal.tunables)} tunables against {len(cal.targets)} targets ...", flush=True)
        fit = calibrate(trig, cal)
        starts = [{"start": [float(v) for v in fit.before], "after": [float(v) for v in fit.after],
                   "cost": fit.cost, "nfev": fit.nfev}]
        if getattr(args, "second_start", False):
            lo = np.array([t.lo for t in cal.tunables])
            hi = np.array([t.hi for t in cal.tunables])
            x2 = np.clip(lo + hi - np.asarray(fit.after), lo, hi)
            print("second start " + ", ".join(f"{v:.4g}" for v in x2) + " ...", flush=True)
            fit2 = calibrate(trig, cal, start=x2)
            starts.append({"start": x2.tolist(), "after": [float(v) for v in fit2.after], "cost": fit2.cost,
                           "nfev": fit2.nfev})
            print(f"  first start: cost {fit.cost:.4g} at " + ", ".join(f"{v:.4g}" for v in fit.after))
            print(f"  second start: cost {fit2.cost:.4g} at " + ", ".join(f"{v:.4g}" for v in fit2.after))
            if fit2.cost < fit.cost:
                fit = fit2
        fit.starts = starts
        rows = report_rows(cal, fit.metrics_before, fit.metrics_after)
    print(text_table(rows, fit, cal))
    if fit is not None:
        print(f"({fit.nfev} evaluations)")
    if rep is not None:
        rep.mkdir(parents=True, exist_ok=True)
        extra = {} if fit is None else {"tunables": [
            {"tunable": t.name, "lo": t.lo, "hi": t.hi, "before": float(a), "after": float(b), "serves": fit.serves[t.name],
             "reason": t.reason, "on_bound": bool(min(b - t.lo, t.hi - b) < 1e-3 * (t.hi - t.lo))}
            for t, a, b in zip(cal.tunables, fit.before, fit.after)], "nfev": fit.nfev,
            "starts": getattr(fit, "starts", [])}
        (rep / f"{cal.name}.calibration.json").write_text(json.dumps(
            {"calibration": cal.name, "source": cal.source, "rig": str(args.rig), "targets": rows, **extra}, indent=1))
        (rep / f"{cal.name}.calibration.md").write_text(markdown(rows, fit, cal))
        print(f"wrote {rep / (cal.name + '.calibration.json')}, .md")
    if getattr(args, "posterior", None) and fit is not None:
        if posterior is None:
            raise InputError("command line", "--posterior", "this entry point has no posterior sampler")
        print("sampling the posterior (importance sampling with the full model) ...", flush=True)
        post = posterior(trig, cal, fit)
        print(f"posterior ({post['proposals']} proposals, effective sample size {post['effective_sample_size']:.1f}): "
              + ", ".join(f"{n} {m:.4g} +- {s:.2g}" for n, m, s in
                          zip(post["tunables"], post["posterior_mean"], post["posterior_sd"])))
        for name, c in post["target_check"].items():
            print(f"  {name:34s} posterior {c['samples_mean']:.4g} +- {c['samples_sd']:.2g} "
                  f"(paper {c['paper']:g} +- {c['tolerance']:g})")
        post["calibration"] = cal.name
        Path(args.posterior).write_text(json.dumps(post, indent=1))
        print(f"wrote {args.posterior}")
    if args.out and fit is not None:
        text = rig_text(Path(args.rig).read_text(), cal, fit)
        part = Path(args.out).with_name(Path(args.out).name + ".part")
        part.write_text(text)
        try:
            load_thermal_rig(part)
            part.replace(args.out)
        finally:
            if part.exists():
                part.unlink()
        print(f"wrote {args.out}")
    return 0

"""What the Section-4 calibration knows: a posterior of the thermal tunables and its bands on the plan.

Posterior (Laplace, Gauss-Newton; Bishop, *Pattern Recognition and Machine Learning* 2006, Sec. 4.4):
the targets' tolerances are their reading uncertainty (1 sigma, e.g. "approximately 91.5 C"
read as +-0.3 K), each tunable has a Gaussian prior (the rig's value, ``prior_sigma`` of the
calibration file, from its literature range) and its bounds. About the calibrated optimum
``v*`` the negative log posterior is ``1/2 |r(v)|^2`` with the residuals ``r`` of
:func:`twin.thermal.calibration.calibrate`; with the Jacobian ``J_t`` of the target residuals
(the optimiser's last one) the posterior precision is ``J_t^T J_t + diag(1 / sigma_prior^2)``,
its inverse the covariance. Samples are drawn from that Gaussian and kept inside the bounds
(rejection). :func:`check_samples` evaluates the targets at a few of them (the full nonlinear model)
so the report can show that their spread matches the reading uncertainty.

Bands (:func:`plan_bands`): the planner's ``t_15k`` for every sample (the same Brent search), its
cycle time and test days; the band is the 5-95 % range of the samples.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from twin.errors import InputError

BAND_LEVEL = (5.0, 95.0)


def laplace_posterior(cal, fit, *, samples: int = 200, seed: int = 1) -> dict:
    """The Laplace posterior about ``fit`` (a :class:`twin.thermal.calibration.Fit`): JSON-ready."""
    nt = len(cal.targets)
    names = [t.name for t in cal.tunables]
    lo = np.array([t.lo for t in cal.tunables])
    hi = np.array([t.hi for t in cal.tunables])
    sig = np.array([t.prior_sigma for t in cal.tunables])
    jt = np.asarray(fit.jac_values)[:nt]
    prec = jt.T @ jt + np.diag(1.0 / sig ** 2)
    cov = np.linalg.inv(prec)
    cov = 0.5 * (cov + cov.T)
    opt = np.asarray(fit.after, dtype=float)
    # the quadratic model about the optimum with its gradient: the priors at full weight (the fit's
    # prior_weight only regularises) and a tunable held by its bound (the gradient does not vanish there)
    # shift the Gaussian's centre by one Gauss-Newton step, -H^-1 g; the bounds then truncate it
    r_t = np.zeros(nt) if getattr(fit, "residuals", None) is None else np.asarray(fit.residuals)[:nt]
    v_prior = np.asarray(fit.before, dtype=float) if hasattr(fit, "before") else opt
    grad = jt.T @ r_t + (opt - v_prior) / sig ** 2
    mean = opt - cov @ grad
    rng = np.random.default_rng(seed)
    chol = np.linalg.cholesky(cov)
    out, tries = [], 0
    while len(out) < samples and tries < 200 * samples:
        v = mean + chol @ rng.standard_normal(len(names))
        tries += 1
        if np.all(v >= lo) and np.all(v <= hi):
            out.append(v)
    samp = np.asarray(out) if out else np.zeros((0, len(names)))
    sd = np.sqrt(np.diag(cov))
    on_bound = [n for n, v, a, b in zip(names, opt, lo, hi) if min(v - a, b - v) < 1e-3 * (b - a)]
    identified = {n: bool(s < 0.5 * p) for n, s, p in zip(names, sd, sig)}
    return {"method": "Laplace (Gauss-Newton) about the calibrated optimum; targets' tolerances as 1-sigma reading "
                      "uncertainty; Gaussian priors (prior_sigma) and the bounds (rejection)",
            "tunables": names, "optimum": opt.tolist(), "centre": mean.tolist(), "sd": sd.tolist(),
            "cov": cov.tolist(), "samples_mean": samp.mean(axis=0).tolist() if len(samp) else None,
            "samples_sd": samp.std(axis=0, ddof=1).tolist() if len(samp) > 1 else None,
            "prior_sigma": sig.tolist(), "lo": lo.tolist(), "hi": hi.tolist(),
            "identified_by_targets": identified, "on_bound": on_bound,
            "acceptance": len(out) / max(tries, 1), "samples": [v.tolist() for v in out]}


def check_samples(trig, cal, post: dict, k: int = 12) -> dict:
    """Evaluate the targets at the first ``k`` samples: their mean and spread against the tolerances."""
    from twin.thermal.calibration import evaluate, set_value
    vals = []
    for v in post["samples"][:k]:
        s = trig
        for n, x in zip(post["tunables"], v):
            s = set_value(s, n, float(x))
        vals.append(evaluate(s, cal))
    vals = np.asarray(vals)
    return {t.name: {"paper": t.value, "tolerance": t.tolerance, "compare": t.compare,
                     "samples_mean": float(vals[:, i].mean()), "samples_sd": float(vals[:, i].std(ddof=1)),
                     "samples": vals[:, i].tolist()} for i, t in enumerate(cal.targets)}


def load_posterior(path, trig) -> dict:
    """A posterior file of ``twin calibrate-thermal --posterior``; InputError naming file and key."""
    from twin.thermal.calibration import _TUNABLE, get_value
    p = Path(path)
    try:
        d = json.loads(p.read_text())
        names, samples = list(d["tunables"]), [list(map(float, s)) for s in d["samples"]]
    except FileNotFoundError:
        raise InputError(str(path), "--posterior", "no such file (write one with twin calibrate-thermal "
                                                   "--posterior)") from None
    except (ValueError, KeyError, TypeError):
        raise InputError(str(path), "samples", "not a posterior file (needs tunables and samples lists)") from None
    for n in names:
        try:
            ok = bool(_TUNABLE.match(n)) and get_value(trig, n) is not None
        except (AttributeError, IndexError, InputError):
            ok = False
        if not ok:
            raise InputError(str(path), "tunables", f"{n!r} is not a numeric losses./thermal. value of the rig")
    if len(samples) < 10 or any(len(s) != len(names) for s in samples):
        raise InputError(str(path), "samples", f"needs at least 10 samples of {len(names)} values each")
    return {"tunables": names, "samples": samples, "source": str(path), "method": d.get("method", "")}


def sample_rigs(trig, post: dict, k: int | None = None):
    """The rig at each of the first ``k`` samples."""
    from twin.thermal.calibration import set_value
    for v in post["samples"][:k]:
        s = trig
        for n, x in zip(post["tunables"], v):
            s = set_value(s, n, float(x))
        yield s


def band(values) -> list[float]:
    """The 5-95 % range of ``values`` (None entries are the samples for which the limit was out of reach)."""
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return [math.nan, math.nan]
    return [float(np.percentile(v, BAND_LEVEL[0])), float(np.percentile(v, BAND_LEVEL[1]))]


def plan_bands(trig, post: dict, biases, *, max_c: float, cycles: int, t30k_s: float, k: int | None = 100) -> dict:
    """Per bias: the band of ``t15k_s`` (exact, and rounded up to 0.1 s), ``cycle_s`` and ``test_days`` over
    the posterior samples. A bias is one number (A) or a pair ``(upper, lower)`` (a tuple: a dissimilar bias,
    :func:`twin.thermal.planner.plan_bias`). Returns ``{bias: {...}}``, keyed by the biases as given."""
    from twin.thermal.network import build_network
    from twin.thermal.planner import plan_bias
    per = {b: [] for b in biases}
    unreachable = {b: 0 for b in biases}
    for s in sample_rigs(trig, post, k):
        net = build_network(s)
        for b in biases:
            try:
                r = plan_bias(s, b, max_c=max_c, cycles=cycles, t30k_s=t30k_s, net=net, integrate=False)
                per[b].append(r)
            except InputError:
                unreachable[b] += 1
    out = {}
    for b in biases:
        rows = per[b]
        n = len(rows) + unreachable[b]
        out[b] = {"level_percent": list(BAND_LEVEL), "samples": n, "limit_out_of_reach": unreachable[b],
                  "t15k_exact_s": band([r["t15k_exact_s"] if r["limit_binding"] else r["t15k_s"] for r in rows]),
                  "t15k_s": band([r["t15k_s"] for r in rows]),
                  "cycle_s": band([r["cycle_s"] for r in rows]),
                  "test_days": band([r["test_days"] for r in rows]),
                  "t15k_whole_s": band([r["t15k_whole_s"] for r in rows]),
                  "test_days_whole_s": band([r["test_days_whole_s"] for r in rows])}
    return out


def importance_posterior(trig, cal, fit, *, proposals: int = 120, samples: int = 200, inflate: float = 1.5,
                         seed: int = 1) -> dict:
    """The posterior sampled with the full model: proposals from the Laplace Gaussian about the optimum
    (covariance x ``inflate``^2, inside the bounds), each weighted by its exact posterior over the proposal
    density (importance sampling; Bishop 2006, Sec. 11.1.4): ``-2 ln p = sum_targets r^2 + sum ((v - v_0) /
    sigma_prior)^2`` (the targets' residuals with their tolerance as 1 sigma; the priors at full weight,
    centred on the rig's values before calibration). ``samples`` equally weighted draws (with replacement)
    carry it to the planner; the effective sample size says how well the proposals covered it.
    """
    from twin.thermal.calibration import evaluate, set_value
    lap = laplace_posterior(cal, fit, samples=0)
    names = lap["tunables"]
    lo, hi, sig = np.array(lap["lo"]), np.array(lap["hi"]), np.array(lap["prior_sigma"])
    opt = np.asarray(fit.after, dtype=float)
    v0 = np.asarray(fit.before, dtype=float)
    cov = np.asarray(lap["cov"]) * inflate ** 2
    chol = np.linalg.cholesky(cov)
    icov = np.linalg.inv(cov)
    rng = np.random.default_rng(seed)
    props, logw, tvals = [], [], []
    tries = 0
    while len(props) < proposals and tries < 100 * proposals:
        tries += 1
        v = opt + chol @ rng.standard_normal(len(names))
        if np.any(v < lo) or np.any(v > hi):
            continue
        s = trig
        for n, x in zip(names, v):
            s = set_value(s, n, float(x))
        m = evaluate(s, cal)
        r = np.array([t.residual(x) for t, x in zip(cal.targets, m)])
        log_p = -0.5 * (r @ r + np.sum(((v - v0) / sig) ** 2))
        d = v - opt
        log_q = -0.5 * d @ icov @ d                # truncation is the same for every accepted proposal
        props.append(v)
        logw.append(log_p - log_q)
        tvals.append(m)
    props, tvals = np.asarray(props), np.asarray(tvals)
    w = np.exp(np.asarray(logw) - max(logw))
    w /= w.sum()
    ess = float(1.0 / np.sum(w ** 2))
    pick = rng.choice(len(props), size=samples, replace=True, p=w)
    mean = w @ props
    sd = np.sqrt(w @ (props - mean) ** 2)
    tmean = w @ tvals
    tsd = np.sqrt(w @ (tvals - tmean) ** 2)
    check = {t.name: {"paper": t.value, "tolerance": t.tolerance, "compare": t.compare,
                      "samples_mean": float(tmean[i]), "samples_sd": float(tsd[i])}
             for i, t in enumerate(cal.targets)}
    on_bound = [n for n, v, a, b in zip(names, opt, lo, hi) if min(v - a, b - v) < 1e-3 * (b - a)]
    return {"method": "importance sampling of the exact posterior (targets' tolerances as 1-sigma reading "
                      "uncertainty, Gaussian priors at full weight about the rig's values before calibration, "
                      f"the bounds) with {len(props)} proposals from the Laplace Gaussian about the optimum "
                      f"(x {inflate:g} in sd); {samples} draws with replacement",
            "tunables": names, "optimum": opt.tolist(), "prior_mean": v0.tolist(), "prior_sigma": sig.tolist(),
            "lo": lo.tolist(), "hi": hi.tolist(), "laplace_sd": lap["sd"],
            "posterior_mean": mean.tolist(), "posterior_sd": sd.tolist(),
            "effective_sample_size": ess, "proposals": len(props), "on_bound": on_bound,
            "target_check": check, "samples": [props[k].tolist() for k in pick]}

"""The minimum-bias sweep (paper Section 3.3, Fig. 12): one Dask task per design (:mod:`twin.batch.cluster`).

A finished task's files are its cache: a rerun skips every design whose ``.design.json`` exists with
the same inputs (rig text, bias, starts, seed, time budget, source), so an interrupted sweep resumes.

Continuation (default): the designs are local optima of a nonconvex problem, so neighbouring biases
can land in different ones (measured: gamma 1.09, 1.17, 1.14, 1.01 at 3.0, 3.1, 3.2, 3.3 A). Passes
of continuation over the bias (:class:`Redo`, :func:`refine_task`) redesign every bias whose Fig. 12
value (:func:`figure_value`) lies more than 1 % above the mean of its two neighbours' (``--redo-rule
bump``, the default) or, by the neighbour rule (``neighbour``), whose neighbour reached a gamma more than
2 % lower, starting from the better neighbour's set as it was after the pass before, and keep the better
of the two designs; passes repeat (at most ``--refine-passes``) while they find new pairs, so an
improvement travels along the bias both ways.
A bias's pass starts as soon as it and its two neighbours have finished the one before, queued after
the chains not yet started (longest work first) and so beside the last chains when a worker is free
(the decisions are those of whole passes one after another).

Continuation along the bias (default, :func:`chain_task`): one full design at an anchor bias (the
paper's 4.3 A, or the range's bias nearest to it) with the PID and random starts, then two chains
outwards from it, one up and one down the bias range, each on its own worker: every design starts
from its neighbour's set and speed sets (no random starts), so it begins near its optimum and its
speed-set iteration near its end; it is minimised warm (``design(warm=True)``: the trust method alone,
no repeated optimisation), as are the redo designs. The redo passes above then run both ways over the
result.

Several anchors (``--anchor-a 2.4,4.3,5.5``) split the range into more, shorter chains (:func:`chains`):
a chain is one worker's sequence, so with one anchor the longer chain is the sweep's critical path
(measured, 51 biases on 2 workers: the down chain took 54 min while the up chain ended after 29 min).
Between two anchors the biases are shared at the midpoint; the anchors run first, then the chains
longest first, one task per worker thread at a time (the longest-processing-time rule of list
scheduling, Graham, SIAM J. Appl. Math. 17, 1969).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

from twin.design import switches


#: what a sweep keeps of each design
RECORD_KEYS = ("bias_current_a", "gamma", "gamma_exact", "feasible", "Gamma_max", "Gamma_min", "wall_time_s",
               "cache_key", "refined_from", "continued_from")


def bias_tag(bias_a: float) -> str:
    """``2.4 -> "opt_ib_2p4"``, ``4.0 -> "opt_ib_4p0"``, ``2.45 -> "opt_ib_2p45"`` (a design's file stem)."""
    text = f"{bias_a:.2f}"
    if text.endswith("0"):
        text = text[:-1]
    return "opt_ib_" + text.replace(".", "p")


def _source_digest() -> bytes:
    h = hashlib.sha256()
    for src in sorted(Path(__file__).parent.glob("*.py")):
        if not src.name.startswith("cli"):
            h.update(src.read_bytes())
    return h.digest()


#: the design package's source as imported (a worker's key stays that of the code it runs); the command
#: modules (``cli*.py``) are left out: they only turn options into the keyword arguments the key holds
SOURCE_DIGEST = _source_digest()


def design_key(rig_text: str, bias_a: float, starts: int, seed: int, max_minutes: float | None = None,
               mode: str = "independent", opts: dict | None = None) -> str:
    """Cache key of one design task: its inputs and the source of the design package (a changed method reruns).

    ``mode``: "independent" (from the PID and random starts) or "chain from A" (continued from bias A);
    ``opts``: further keyword arguments of :func:`twin.design.procedure.design` (``max_rounds``,
    ``s_objective``, ``s_bound``).
    """
    h = hashlib.sha256(rig_text.encode())
    h.update(f"{bias_a:.6f}|{starts}|{seed}|{max_minutes}".encode())
    if mode != "independent" or opts:
        h.update(f"|{mode}|{json.dumps(opts or {}, sort_keys=True)}".encode())
    on = switches.active()
    if on:                          # a design made with developer switches is another design
        h.update(f"|switches {json.dumps(on, sort_keys=True)}".encode())
    h.update(SOURCE_DIGEST)
    return h.hexdigest()[:16]


def design_task(rig_path: str, bias_a: float, out_dir: str, starts: int, seed: int,
                max_minutes: float | None = None, opts: dict | None = None) -> dict:
    """One design, written to ``out_dir``; returns the record (runs on a worker)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.inputs.rig import load_rig
    rig = load_rig(rig_path)
    name = bias_tag(bias_a)
    with open(Path(out_dir, f"{name}.log"), "w") as fh:
        r = design(rig, bias_a, name=name, starts=starts, seed=seed, **(opts or {}),
                   time_budget_s=None if max_minutes is None else 60.0 * max_minutes, log=_to_file(fh))
    write_design(r, Path(out_dir), rig_source=rig_path,
                 extra={"cache_key": design_key(rig.text, bias_a, starts, seed, max_minutes, opts=opts)})
    return cached(Path(out_dir), bias_a, None)


def continuation(d: dict) -> tuple[dict, bool]:
    """What a design continued from ``d`` (a ``.design.json`` as a dict) takes over: its speed sets
    ``{"G": [...], "S": [...]}`` (rpm) and whether the firmware's Tustin loops were in its Eq. 22."""
    tustin = d.get("tustin")
    return ({"G": d.get("design_speeds_G_rpm"), "S": d.get("design_speeds_S_rpm")},
            bool(isinstance(tustin, dict) and tustin.get("in_objective")))


def chain_task(rig_path: str, biases: list[float], out_dir: str, anchor_a: float, seed: int,
               max_minutes: float | None = None, opts: dict | None = None,
               start: str | None = None) -> list[dict]:
    """Designs at ``biases`` in order, each continued from the one before (the first from ``anchor_a``'s files).

    A design whose files exist with the same key is kept and continued from (an interrupted sweep
    resumes). Returns the records in order. ``start``: a ``.design.json`` (with its ``.toml`` beside it)
    the first design continues from instead (``twin design sweep --anchor-start``).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from firmware_model.params import load_params
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.inputs.rig import load_rig
    rig = load_rig(rig_path)
    prev, out = anchor_a, []
    for k, b in enumerate(biases):
        given = start is not None and k == 0
        src = (Path(start), Path(start[:-len(".design.json")] + ".toml")) if given else \
            (Path(out_dir, f"{bias_tag(prev)}.design.json"), Path(out_dir, f"{bias_tag(prev)}.toml"))
        origin = f"{src[0].resolve()} {hashlib.sha256(src[1].read_bytes()).hexdigest()[:12]}" if given else f"{prev:.6f}"
        key = design_key(rig.text, b, 0, seed, max_minutes, mode=f"chain from {origin}", opts=opts)
        rec = cached(Path(out_dir), b, key)
        if rec is None:
            name, pname = bias_tag(b), src[1].stem
            sets, tustin = continuation(json.loads(src[0].read_text()))
            with open(Path(out_dir, f"{name}.log"), "w") as fh:
                r = design(rig, b, name=name, starts=0, seed=seed, start_params=load_params(src[1]),
                           design_speeds=sets, warm=True, firmware_loops=tustin, **(opts or {}),
                           time_budget_s=None if max_minutes is None else 60.0 * max_minutes, log=_to_file(fh))
            write_design(r, Path(out_dir), rig_source=rig_path, extra={"cache_key": key, "continued_from": pname})
            rec = cached(Path(out_dir), b, None)
        out.append(rec)
        prev = b
    return out


def chains(biases: list[float], anchors: list[float]) -> list[tuple[float, list[float]]]:
    """``(anchor, chain)`` pairs of a continuation sweep, longest chain first (each chain in its order).

    Below the lowest anchor one chain runs down from it, above the highest one runs up; between two
    neighbouring anchors the lower one's chain runs up to their midpoint and the upper one's down to it
    (a bias on the midpoint goes to the lower anchor). Empty chains are left out.
    """
    anchors = sorted(set(anchors))
    out = []
    for k, a in enumerate(anchors):
        lo = -float("inf") if k == 0 else 0.5 * (anchors[k - 1] + a)
        hi = float("inf") if k == len(anchors) - 1 else 0.5 * (a + anchors[k + 1])
        out.append((a, sorted((b for b in biases if lo < b < a), reverse=True)))
        out.append((a, sorted(b for b in biases if a < b <= hi)))
    out = [(a, ch) for a, ch in out if ch]
    return sorted(out, key=lambda c: -len(c[1]))             # stable: ties keep the bias order


def anchor_of(biases: list[float], preferred_a: float = 4.3) -> float:
    """The range's bias nearest to ``preferred_a`` (the paper's reference design at 4.3 A)."""
    return min(biases, key=lambda b: (abs(b - preferred_a), b))


def _to_file(fh):
    """A design's ``log`` callable writing its progress lines to ``fh``."""
    def log(*msg):
        fh.write(" ".join(str(v) for v in msg) + "\n")
        fh.flush()
    return log


def certified_gamma(record: dict) -> float:
    """The larger of the exact norm (continuous loops) and the grid value (which holds the Tustin loops)."""
    if record.get("gamma") is None or record.get("gamma_exact") is None:
        return float("inf")
    return max(float(record["gamma"]), float(record["gamma_exact"]))


def figure_value(record: dict) -> float:
    """What Fig. 12 shows of a design: the larger of its certified gamma and ``Gamma_max`` over the speed range
    (``inf`` where ``Gamma`` is unknown: a speed the set does not stabilise). A design whose speed-set rounds
    ended on the budget has a ``Gamma`` that is not flat (measured: 1.59 at 2.0 A against gamma 1.39). A record
    without the key (a summary that never had a ``Gamma``) counts by its gamma alone."""
    g = certified_gamma(record)
    if "Gamma_max" not in record:
        return g
    return max(g, float("inf") if record["Gamma_max"] is None else float(record["Gamma_max"]))


def rule_value(rule: str):
    """The value a redo rule compares designs by: the certified gamma ("neighbour") or the
    Fig. 12 value (:func:`figure_value`, "bump")."""
    if rule not in REDO_RULES:
        raise ValueError(f"redo rule {rule!r}: one of {', '.join(REDO_RULES)}")
    return certified_gamma if rule == "neighbour" else figure_value


#: a design more than 2 % worse than a neighbour's is redesigned from the neighbour's set (the neighbour rule)
REFINE_GAIN = 0.98
#: the redo rules (``--redo-rule``): "neighbour" (more than 2 % worse than a neighbour, by the
#: certified gamma); "bump", by the Fig. 12 value (:func:`figure_value`): more than :data:`BUMP_TOLERANCE`
#: above the mean of its two neighbours (the curve's second difference), the range's two ends more than 2 %
#: worse than their neighbour
REDO_RULES = ("neighbour", "bump")
#: measured on the 51-bias full-S Fig. 12 (docs/design.md): 23.3 min against 27.3, 6 redos against 14, no bump left
#: against two (``Gamma_max`` 18.9 % above its neighbours' mean at 1.8 A, 1.4 % at 3.5 A), gamma at most 0.6 %
#: higher where the neighbour rule's extra redos had gained that much
DEFAULT_REDO_RULE = "bump"
#: the bump rule's margin over the neighbours' mean
BUMP_TOLERANCE = 0.01


def _neighbours(biases: list[float], k: int) -> list[float]:
    """The biases either side of ``biases[k]``."""
    return [biases[j] for j in (k - 1, k + 1) if 0 <= j < len(biases)]


def redo_neighbour(own: dict, neighbours: dict, *, gain: float = REFINE_GAIN, rule: str = DEFAULT_REDO_RULE) -> float | None:
    """The neighbour (bias -> record, either side) a design with the record ``own`` is redone from, or None.

    The better neighbour, if its gamma is below ``gain`` x the design's own (``rule`` "neighbour"), or, with
    ``rule`` "bump" and a neighbour on either side, if the design's Fig. 12 value (:func:`figure_value`) is more
    than :data:`BUMP_TOLERANCE` above the mean of both (equally spaced biases: the curve's second difference; a
    smooth convex curve never has one, and where gamma falls 3-6 % per 0.1 A the neighbour rule fires whatever
    the design). Left out when the design was continued from that neighbour (``continued_from``) and neither
    has been redone since (``refined_from``): the redo would repeat the chain's own computation, the same start,
    speed sets and options. Measured on the 51-bias sweep: 9 of the 13 redo designs of the first pass were such
    repeats.
    """
    value = rule_value(rule)
    if not neighbours:
        return None
    nb = min(neighbours, key=lambda v: (value(neighbours[v]), v))
    g = value(own)
    if rule == "bump" and len(neighbours) == 2:
        if g <= (1.0 + BUMP_TOLERANCE) * sum(value(r) for r in neighbours.values()) / 2.0:
            return None
    elif value(neighbours[nb]) >= gain * g:
        return None
    repeat = (own.get("continued_from") == bias_tag(nb) and not own.get("refined_from")
              and not neighbours[nb].get("refined_from"))
    return None if repeat else nb


def refine_plan(biases: list[float], records: dict, *, gain: float = REFINE_GAIN,
                rule: str = DEFAULT_REDO_RULE) -> list[tuple[float, float]]:
    """``(bias, neighbour)`` pairs of one pass over ``biases`` (:func:`redo_neighbour` for each): the rule of a
    whole pass, which :class:`Redo` runs per bias (and is tested against)."""
    plan = []
    for k, b in enumerate(biases):
        nb = redo_neighbour(records[b], {v: records[v] for v in _neighbours(biases, k)}, gain=gain, rule=rule)
        if nb is not None:
            plan.append((b, nb))
    return plan


class Redo:
    """The redo passes as a dataflow: pass ``p`` of a bias starts once it and its neighbours have finished pass ``p-1``.

    The decisions are those of whole passes run one after another (:func:`refine_plan` on every bias's record
    after pass ``p-1``, the neighbour's files as they were then, a ``(bias, neighbour, neighbour's gamma)`` pair
    tried once), so a sweep is as deterministic as its designs; but no pass waits for the slowest design of the
    one before, and a free worker takes a redo while the last chains still run elsewhere in the range. Pass 0 is
    the design as the chain (or the independent design) left it, :meth:`settle`-d when nothing will read or write
    its files any more.
    """

    def __init__(self, biases: list[float], passes: int, *, gain: float = REFINE_GAIN, rule: str = DEFAULT_REDO_RULE):
        self.value = rule_value(rule)
        self.biases, self.passes, self.gain, self.rule = list(biases), int(passes), gain, rule
        self.state = {b: {} for b in self.biases}          # bias -> pass -> (record, toml text, design.json text)
        self.busy, self.tried = set(), set()
        self.redone = 0

    def settle(self, bias_a: float, npass: int, out: Path) -> None:
        """The files of ``bias_a`` on disk are its result of pass ``npass``."""
        self.busy.discard(bias_a)
        if not self.passes:                                # nothing will be redone: nothing to keep
            self.state[bias_a][npass] = None
            return
        name = bias_tag(bias_a)
        text = Path(out, f"{name}.design.json").read_text()
        d = json.loads(text)
        self.state[bias_a][npass] = ({k: d.get(k) for k in RECORD_KEYS}, Path(out, f"{name}.toml").read_text(), text)

    def last(self, bias_a: float) -> int:
        return max(self.state[bias_a], default=-1)

    def next_redos(self) -> list[tuple[float, float, int, str, str]]:
        """``(bias, neighbour, pass, neighbour's toml, neighbour's design.json)`` of every redo that can start now.

        A bias whose pass needs no redo passes through it at once (which may let its neighbours go on).
        """
        out, moved = [], True
        while moved:
            moved = False
            for k, b in enumerate(self.biases):
                p = self.last(b)
                if b in self.busy or p < 0 or p >= self.passes:
                    continue
                nbs = _neighbours(self.biases, k)
                if any(p not in self.state[v] for v in nbs):
                    continue                                # a neighbour has not finished pass p
                recs = {v: self.state[v][p][0] for v in nbs}
                nb = redo_neighbour(self.state[b][p][0], recs, gain=self.gain, rule=self.rule)
                pair = None if nb is None else (b, nb, self.value(recs[nb]))
                if pair is None or pair in self.tried:
                    self.state[b][p + 1] = self.state[b][p]
                    moved = True
                    continue
                self.tried.add(pair)
                self.busy.add(b)
                out.append((b, nb, p + 1, self.state[nb][p][1], self.state[nb][p][2]))
        return out

    def tasks(self, rig_path: str, out: Path, max_minutes: float | None, opts: dict) -> list:
        """:func:`run_queue` items (:func:`refine_task`) of every redo that can start now (:meth:`next_redos`)."""
        return [((f"redo{p}-{bias_tag(b)}", "redo", b), refine_task,
                 (rig_path, b, str(out.resolve()), nb, max_minutes, bias_tag(nb) + ".toml", toml, opts, design,
                  self.rule))
                for b, nb, p, toml, design in self.next_redos()]

    def finished(self, bias_a: float, out: Path) -> None:
        """A redo of ``bias_a`` has ended (its files hold the better design)."""
        self.settle(bias_a, self.last(bias_a) + 1, out)
        self.redone += 1

    def done(self) -> bool:
        return not self.busy and all(self.last(b) >= self.passes for b in self.biases)


def refine_task(rig_path: str, bias_a: float, out_dir: str, neighbour_a: float, max_minutes: float | None,
                start_name: str | None = None, start_text: str | None = None, opts: dict | None = None,
                start_design: str | None = None, rule: str = DEFAULT_REDO_RULE) -> dict:
    """Redesign at ``bias_a`` from the neighbour's set and speed sets (warm); keep whichever design is better
    by the redo rule's value (:func:`rule_value`: the certified gamma, or with "bump" the Fig. 12 value).

    The speed sets are the neighbour's (with 0 and the overshoot speed), as in :func:`chain_task`: a
    redesign on ``{0, 31,000}`` alone has a lower Eq. 22 than a chain design on the dense sets without
    being a better controller (measured at 1.6 A: 0.834 with ``Gamma`` up to 2.99, replacing 1.474).

    ``start_text``: the neighbour's parameter file as read when the pass was planned (so concurrent
    tasks of one pass do not see each other's results and a pass is deterministic); ``start_design``:
    its ``.design.json`` as read then (the speed sets and the Tustin choice).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from firmware_model.params import load_params
    from twin.design.procedure import design
    from twin.design.report import write_design
    from twin.inputs.rig import load_rig
    rig = load_rig(rig_path)
    name = bias_tag(bias_a)
    old = json.loads(Path(out_dir, f"{name}.design.json").read_text())
    if start_text is not None:
        sp = Path(out_dir, f"{name}.refine_start.toml")
        sp.write_text(start_text)
        start = load_params(sp)
    else:
        start = load_params(Path(out_dir, f"{bias_tag(neighbour_a)}.toml"))
    sets, tustin = continuation(json.loads(start_design if start_design is not None else   # comparable
                                           Path(out_dir, f"{bias_tag(neighbour_a)}.design.json").read_text()))
    with open(Path(out_dir, f"{name}.refine.log"), "w") as fh:
        r = design(rig, bias_a, name=name, starts=0, start_params=start, warm=True, design_speeds=sets,
                   firmware_loops=tustin, **(opts or {}),
                   time_budget_s=None if max_minutes is None else 60.0 * max_minutes, log=_to_file(fh))
    new = {"gamma": r.gamma, "gamma_exact": r.gamma_exact,
           "Gamma_max": r.curve.Gamma_max if math.isfinite(r.curve.Gamma_max) else None}
    value = rule_value(rule)
    better = value(new) < value(old)
    if better:
        write_design(r, Path(out_dir), rig_source=rig_path,
                     extra={"cache_key": old.get("cache_key"), "refined_from": bias_tag(neighbour_a)})
    rec = cached(Path(out_dir), bias_a, None)
    rec["refined"], rec["redo_wall_time_s"] = better, r.wall_time_s   # the record is the kept design's
    return rec


def cached_design(path: Path, key: str | None) -> dict | None:
    """A finished design's ``.design.json`` as a dict, if it exists and was made with the inputs ``key``
    (any inputs: ``key`` None), else None."""
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    if key is not None and d.get("cache_key") != key:
        return None
    return d


def cached(out_dir: Path, bias_a: float, key: str | None) -> dict | None:
    """The finished record of a design, if its files exist with the same inputs (any inputs: ``key`` None)."""
    d = cached_design(Path(out_dir, f"{bias_tag(bias_a)}.design.json"), key)
    return None if d is None else {k: d.get(k) for k in RECORD_KEYS}


def run_continuation(client, rig_text: str, rig_path: str, out: Path, biases: list[float], *,
                     anchors_a: list[float], anchor_starts: list[str | None], starts: int, seed: int,
                     max_minutes: float | None, opts: dict, progress, refine_passes: int = 0,
                     redo_rule: str = DEFAULT_REDO_RULE) -> dict:
    """The anchor designs, the chains between and beyond them (:func:`chains`, :func:`chain_task`), and the redos.

    ``anchors_a``: the preferred anchors (each taken as the range's nearest bias, :func:`anchor_of`);
    ``anchor_starts``: per anchor a ``.design.json`` to continue it from, or None for a full design
    (:func:`design_task`, skipped when its files are cached). ``refine_passes``: passes of redos (:class:`Redo`,
    :func:`refine_task`, by ``redo_rule``: :data:`REDO_RULES`); a bias's first starts once its chain (an
    anchor's: all its chains) has finished.
    ``progress(done, total, tag, record)`` as each design's file appears and as each redo ends. Returns every
    bias's record.

    The order is kept here, not left to Dask (:func:`run_queue`): the anchors first, then the chains whose
    anchor has finished, longest first, then the redos as they become possible.
    """
    if len(anchor_starts) != len(anchors_a):
        raise ValueError(f"{len(anchor_starts)} anchor starts for {len(anchors_a)} anchors")
    given = {}
    for pref, st in zip(anchors_a, anchor_starts):
        a = anchor_of(biases, pref)
        if a in given:
            raise ValueError(f"anchors {pref:g} A and another both fall on {a:g} A of the range")
        given[a] = st
    plan = chains(biases, list(given))
    print(f"{len(biases)} designs: anchors at {', '.join(f'{a:g}' for a in sorted(given))} A, then "
          f"{len(plan)} chains (" + ", ".join(f"{a:g} -> {ch[-1]:g} A" for a, ch in plan) + ")", file=sys.stderr)
    where = str(out.resolve())
    redo = Redo(biases, refine_passes, rule=redo_rule)
    open_chains = {a: sum(1 for c, _ in plan if c == a) for a in given}   # an anchor's files are read until 0
    todo = []
    for k, (a, st) in enumerate(sorted(given.items())):
        if st:
            todo.append(((f"anchor{k}", "anchor", a), chain_task, (rig_path, [a], where, a, seed, max_minutes, opts,
                                                                   str(Path(st).resolve()))))
        elif cached(out, a, design_key(rig_text, a, starts, seed, max_minutes, opts=opts)) is None:
            todo.append(((f"anchor{k}", "anchor", a), design_task, (rig_path, a, where, starts, seed, max_minutes,
                                                                    opts)))
    waiting = list(enumerate(plan))         # chains whose anchor has not finished, longest first
    ready = set(given) - {t[0][2] for t in todo}
    seen, n = {}, len(biases)
    stamp = {b: _mtime(out / f"{bias_tag(b)}.design.json") for b in biases}

    def release():
        nonlocal waiting
        now = [(k, a, ch) for k, (a, ch) in waiting if a in ready]
        waiting = [(k, (a, ch)) for k, (a, ch) in waiting if a not in ready]
        todo.extend(((f"chain{k}", "chain", (a, ch)), chain_task, (rig_path, ch, where, a, seed, max_minutes, opts))
                    for k, a, ch in now)    # after the anchors; among themselves in plan order (longest first)
        for a in [a for a in ready if open_chains.get(a) == 0]:
            open_chains.pop(a)
            redo.settle(a, 0, out)
        todo.extend(redo.tasks(rig_path, out, max_minutes, opts))

    def on_done(tag, result):
        _, kind, what = tag
        if kind == "anchor":
            ready.add(what)
        elif kind == "chain":
            a, ch = what
            open_chains[a] -= 1
            for b in ch:
                redo.settle(b, redo.last(b) + 1, out)
        else:
            redo.finished(what, out)
            progress(redo.redone, None, bias_tag(what), result)

    def poll():
        for b in biases:
            if b not in seen and _mtime(out / f"{bias_tag(b)}.design.json") != stamp[b]:
                r = cached(out, b, None)
                if r is not None:
                    seen[b] = r
                    progress(len(seen), n, bias_tag(b), r)

    run_queue(client, todo, on_done, release, poll)
    if waiting or not redo.done():
        raise RuntimeError("the sweep's queue ran dry with chains or redos left (a scheduling fault)")
    return {b: cached(out, b, None) for b in biases}


def run_redos(client, rig_path: str, out: Path, biases: list[float], *, passes: int, max_minutes: float | None,
              opts: dict, progress, rule: str = DEFAULT_REDO_RULE) -> dict:
    """The redo passes (:class:`Redo`, by ``rule``) over designs that exist (``twin design sweep --independent``)."""
    redo = Redo(biases, passes, rule=rule)
    for b in biases:
        redo.settle(b, 0, out)
    todo = []

    def on_done(tag, result):
        redo.finished(tag[2], out)
        progress(redo.redone, None, bias_tag(tag[2]), result)

    run_queue(client, todo, on_done, lambda: todo.extend(redo.tasks(rig_path, out, max_minutes, opts)), lambda: None)
    return {b: cached(out, b, None) for b in biases}


class TaskFailed(RuntimeError):
    """A sweep task failed on its worker (after Dask's retries): which task, and the error's first line."""

    def __init__(self, tag, error: BaseException):
        self.tag, self.error = tag, error
        kind, what = (tag[1], tag[2]) if isinstance(tag, tuple) and len(tag) == 3 else ("task", tag)
        where = (f"the chain {what[0]:g} -> {what[1][-1]:g} A" if kind == "chain"
                 else f"the {kind} design at {what:g} A" if isinstance(what, float) else f"the {kind} {what}")
        first = next((ln.strip() for ln in str(error).splitlines() if ln.strip()), "")
        super().__init__(f"{where} failed: {type(error).__name__}: {first}")


def run_queue(client, todo: list, on_done, refill, poll, *, interval_s: float = 5.0) -> None:
    """Run ``todo`` (``(tag, fn, args)``, in list order) with at most one task per worker thread out at a time.

    ``on_done(tag, result)`` as each task finishes, then ``refill()`` (which may append to ``todo``; it is called
    first too, and once for tasks that finish together); ``poll()`` every ``interval_s``. A task that fails (on
    its third try) stops the queue: nothing new goes out, the tasks still running finish (their designs are
    written, so a rerun resumes from them), then :class:`TaskFailed` names the first failure.
    Submitted all at once, the few long tasks were placed on workers when submitted and waited there behind a
    running chain while the other worker idled (measured: 7 and 9 min idle in two 4-anchor sweeps, with and
    without the anchor as a dependency; Dask's queuing does not take tasks that are not root-ish,
    dask/distributed#7197).
    """
    slots = max(1, sum(client.nthreads().values()))
    running, failed = [], None
    refill()
    while True:
        finished = [r for r in running if r[0].done()]
        for item in finished:
            running.remove(item)
            try:
                result = item[0].result()
            except Exception as e:              # the worker's error, after its retries
                failed = failed or TaskFailed(item[1], e)
                continue
            on_done(item[1], result)
        if finished and failed is None:
            refill()
        while failed is None and todo and len(running) < slots:
            tag, fn, args = todo.pop(0)
            running.append((client.submit(fn, *args, key=f"{tag[0]}-{os.getpid()}", retries=2, pure=False), tag))
        poll()
        if not running and (not todo or failed is not None):
            break
        time.sleep(interval_s)
    if failed is not None:
        raise failed


def _mtime(path: Path):
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None

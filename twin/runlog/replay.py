"""Turn a run log into a Rerun recording (.rrd) with richer views than the raw MCAP.

The recording holds:

* the view streams of the log, imported by Rerun's own MCAP loader with the
  log time as a **duration** timeline ``message_log_time`` (full-rate ``/full/*``
  topics are left out: they are for analysis);
* ``/replay/orbit/{upper,lower}``: orbits at the position sensors (y vs x, mm),
  one line strip of the last ``orbit_window_s`` every ``orbit_every_s``;
* ``/replay/shape``: the rotor deflection shape along the shaft as a 3D line
  strip (x, y exaggerated so the largest deflection is 10 % of the shaft length);
* ``/replay/envelope/...``: peak |deflection| per node and peak |control current|
  per axis in speed bins, on the sequence timeline ``speed_rpm`` (select that
  timeline to see them against speed);
* ``/replay/campbell``: STFT magnitude of a sensor signal vs speed (columns)
  and frequency (rows, 0 at the bottom) as an image, with the 1x and 2x
  rotational orders drawn over it.

Bulk data goes through ``rr.send_columns``; the view streams through
``rr.send_chunks``. Everything the viewer gets is decimated: 1 kHz view
envelopes, orbits at 10 Hz, shapes at their logged rate, one image.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from twin.runlog.reader import log_info, read_log, read_shapes

TIMELINE = "message_log_time"


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def view_stream(path, *, t_from: float | None = None, t_to: float | None = None, indexed: bool = True):
    """Rerun chunks of a log's view topics, log time as a duration timeline."""
    import rerun.chunk as rrc

    return rrc.McapReader(
        str(path), timeline_type="duration_ns", exclude_topic_regex=["^/full/"], recover=not indexed,
        start_time_ns=None if t_from is None else int(t_from * 1e9),
        end_time_ns=None if t_to is None else int(t_to * 1e9)).stream()


def useful_chunks(stream):
    """Drop the always-empty JointState ``velocity``/``effort`` entities of the view topics."""
    for chunk in stream:
        ep = chunk.entity_path
        if ep.startswith("/view/") and ep.endswith(("/velocity", "/effort")):
            continue
        yield chunk


def _scalars(chunk) -> tuple[np.ndarray, np.ndarray] | None:
    """``(log_time_ns (n,), values (n, k))`` of a chunk holding ``Scalars``, else None."""
    rb = chunk.to_record_batch()
    names = rb.schema.names
    col = next((n for n in names if n.endswith("Scalars:scalars")), None)
    if col is None or TIMELINE not in names:
        return None
    t = rb.column(TIMELINE).cast("int64").to_numpy()
    lists = rb.column(col)
    flat = lists.flatten().to_numpy(zero_copy_only=False)
    k = len(flat) // max(len(t), 1)
    if len(flat) != k * len(t):
        return None
    return t, flat.reshape(len(t), k)


def _stft_campbell(x: np.ndarray, speed_rad_s: np.ndarray, fs_hz: float, *, fmax_hz: float = 1000.0,
                   nbins: int = 400):
    """Campbell-style magnitude map.

    Returns
    -------
    image : ndarray (nfreq, nbins)
        Peak STFT magnitude (dB) per frequency (row, ascending) and speed bin (column).
    freq_hz : ndarray (nfreq,)
    rpm_edges : ndarray (nbins + 1,)
    """
    # decimate by block averaging to about 4 * fmax
    q = max(1, int(fs_hz // (4 * fmax_hz)))
    n = len(x) // q * q
    xd = x[:n].reshape(-1, q).mean(axis=1)
    sd = speed_rad_s[:n].reshape(-1, q).mean(axis=1)
    fs = fs_hz / q
    nseg = 2048 if len(xd) >= 4096 else max(16, 1 << int(np.log2(max(len(xd) // 2, 16))))
    hop = nseg // 2
    starts = np.arange(0, len(xd) - nseg + 1, hop)
    win = np.hanning(nseg)
    segs = np.stack([xd[s:s + nseg] for s in starts]) if len(starts) else np.zeros((0, nseg))
    mag = np.abs(np.fft.rfft((segs - segs.mean(axis=1, keepdims=True)) * win, axis=1)) * 2 / win.sum()
    freq = np.fft.rfftfreq(nseg, 1 / fs)
    keep = freq <= fmax_hz
    mag, freq = mag[:, keep], freq[keep]
    rpm = np.array([sd[s:s + nseg].mean() for s in starts]) * 60 / (2 * np.pi)
    lo, hi = (float(rpm.min()), float(rpm.max())) if len(rpm) else (0.0, 1.0)
    hi = hi if hi > lo else lo + 1.0
    edges = np.linspace(lo, hi, nbins + 1)
    col = np.clip(np.searchsorted(edges, rpm, side="right") - 1, 0, nbins - 1)
    img = np.full((len(freq), nbins), np.nan)
    for j in range(len(rpm)):
        img[:, col[j]] = np.fmax(img[:, col[j]], mag[j])
    # fill empty speed bins from the nearest filled one
    filled = np.where(~np.isnan(img[0]))[0] if len(freq) else np.array([], int)
    if len(filled):
        nearest = filled[np.abs(np.arange(nbins)[:, None] - filled[None, :]).argmin(axis=1)]
        img = img[:, nearest]
    db = 20 * np.log10(np.maximum(np.nan_to_num(img, nan=0.0), 1e-12))
    return db, freq, edges


def _colormap(db: np.ndarray, span_db: float = 60.0) -> np.ndarray:
    """Map dB values to an RGB uint8 image (top row = highest frequency)."""
    from matplotlib import colormaps

    top = np.nanmax(db) if db.size else 0.0
    u = np.clip((db - (top - span_db)) / span_db, 0, 1)
    rgb = (colormaps["viridis"](u)[..., :3] * 255).astype(np.uint8)
    return rgb[::-1]


def replay_blueprint(channels, limits):
    """Blueprint of a replay recording: the log's view tabs plus a replay tab."""
    import rerun.blueprint as rrb

    from twin.runlog.blueprint import make_blueprint

    replay = rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(name="orbit upper sensor [mm]", origin="/replay/orbit/upper"),
            rrb.Spatial2DView(name="orbit lower sensor [mm]", origin="/replay/orbit/lower"),
            rrb.Spatial3DView(name="deflection shape (x, y exaggerated)", origin="/replay/shape"),
        ),
        rrb.Horizontal(
            rrb.TimeSeriesView(name="peak |deflection| vs speed [mm] (timeline speed_rpm)",
                               origin="/replay/envelope/deflection"),
            rrb.TimeSeriesView(name="peak |control current| vs speed [A] (timeline speed_rpm)",
                               origin="/replay/envelope/control_current"),
            rrb.Spatial2DView(name="Campbell: STFT magnitude, frequency vs speed", origin="/replay/campbell"),
        ),
        name="replay",
    )
    return make_blueprint(channels, limits, extra_tabs=[replay], active_tab="replay")


def replay(path, out, *, t_from: float | None = None, t_to: float | None = None,
           orbit_every_s: float = 0.1, orbit_window_s: float = 0.05, campbell_field: str = "upper_x",
           progress: Callable[[str], None] = _progress) -> Path:
    """Write a Rerun recording of a run log.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` log.
    out : str or Path
        Output ``.rrd``.
    t_from, t_to : float, optional
        Time window (s from the start of the run).
    orbit_every_s, orbit_window_s : float
        Period of the orbit strips and length of the data in each (s).
    campbell_field : str
        Field of ``sensor_position`` analysed for the Campbell map.
    progress : callable
        Called with a line of progress text.

    Returns
    -------
    Path
        ``out``.
    """
    import rerun as rr

    from twin.runlog.blueprint import application_id

    path, out = Path(path), Path(out)
    t_start = time.perf_counter()
    info = log_info(path)
    channels = info.channel_objects()
    limits = info.limits()
    tick_s = info.tick_ns * 1e-9
    rec = rr.RecordingStream(application_id(path), recording_id=f"{path.stem}-replay")
    rec.save(str(out))

    # 1. view streams through Rerun's MCAP loader; keep the scalars needed below
    progress(f"[1/5] importing view streams of {path.name}")
    kept: dict[str, list] = {}
    n = 0
    wanted = ("/view/deflection/", "/view/control_current/position", "/view/speed/position")
    for chunk in useful_chunks(view_stream(path, t_from=t_from, t_to=t_to, indexed=info.indexed)):
        rr.send_chunks(chunk, recording=rec)
        ep = chunk.entity_path
        if ep.startswith(wanted) and ep.endswith("/position") and "/limits/" not in ep:
            s = _scalars(chunk)
            if s is not None:
                kept.setdefault(ep, []).append(s)
        n += 1
        if n % 200 == 0:
            progress(f"      {n} chunks")
    series = {ep: (np.concatenate([a for a, _ in v]), np.concatenate([b for _, b in v])) for ep, v in kept.items()}

    # 2. orbits from the full-rate sensor positions
    progress("[2/5] orbits")
    have = {c.name for c in channels}
    pos = None
    if "sensor_position" in have:
        ticks, pos = read_log(path, "sensor_position", t_from, t_to)
        fields = next(c for c in channels if c.name == "sensor_position").fields
        if len(ticks):
            every, win = max(1, int(orbit_every_s / tick_s)), max(2, int(orbit_window_s / tick_s))
            step = max(1, win // 1000)  # at most ~1000 points per strip
            ends = np.arange(win, len(ticks) + 1, every)
            t_end = ticks[ends - 1] * tick_s
            for side in ("upper", "lower"):
                ix, iy = fields.index(f"{side}_x"), fields.index(f"{side}_y")
                strips = [np.stack([pos[e - win:e:step, ix], pos[e - win:e:step, iy]], 1) * 1e3 for e in ends]
                if strips:
                    rr.send_columns(f"/replay/orbit/{side}", indexes=[rr.TimeColumn(TIMELINE, duration=t_end)],
                                    columns=rr.LineStrips2D.columns(strips=[[s] for s in strips])
                                    .partition([1] * len(strips)), recording=rec)
                gap = 0.4  # nominal AMB air gap (mm), reference circle
                a = np.linspace(0, 2 * np.pi, 121)
                rec.log(f"/replay/orbit/{side}/air_gap", rr.LineStrips2D([np.stack([gap * np.cos(a), gap * np.sin(a)], 1)],
                                                                         colors=[(230, 40, 40)]), static=True)

    # 3. deflection shapes
    progress("[3/5] deflection shapes")
    st, z, x, y = read_shapes(path)
    if len(st):
        keep = np.ones(len(st), bool)
        if t_from is not None:
            keep &= st * tick_s >= t_from
        if t_to is not None:
            keep &= st * tick_s < t_to
        st, z, x, y = st[keep], z[keep], x[keep], y[keep]
    if len(st):
        length = float(np.ptp(z[0])) or 1.0
        peak = float(np.max(np.hypot(x, y))) or 1.0
        k = 0.1 * length / peak
        pts = np.stack([x * k, y * k, z], axis=2)
        rr.send_columns("/replay/shape", indexes=[rr.TimeColumn(TIMELINE, duration=st * tick_s)],
                        columns=rr.LineStrips3D.columns(strips=[[p] for p in pts]).partition([1] * len(st)),
                        recording=rec)
        rec.log("/replay/shape/axis", rr.LineStrips3D([[[0, 0, float(z[0].min())], [0, 0, float(z[0].max())]]],
                                                       colors=[(128, 128, 128)]), static=True)
        rec.log("/replay/shape/scale", rr.TextDocument(f"x, y exaggerated {k:.3g}x"), static=True)

    # 4. envelopes over speed (from the 1 kHz min/max view envelopes: true peaks)
    progress("[4/5] envelopes over speed")
    sp = series.get("/view/speed/position")
    if sp is not None:
        t_sp, rpm = sp[0], sp[1][:, 0]
        bins = np.arange(np.floor(rpm.min() / 100) * 100, rpm.max() + 100, 100)
        for ep, (t, v) in series.items():
            if ep == "/view/speed/position":
                continue
            r = np.interp(t, t_sp, rpm)
            b = np.clip(np.searchsorted(bins, r, side="right") - 1, 0, len(bins) - 1)
            peak = np.abs(v).reshape(len(v), -1, 2).max(axis=2)  # per field: max(|max|, |min|)
            env = np.full((len(bins), peak.shape[1]), np.nan)
            for j in range(peak.shape[1]):
                np.fmax.at(env[:, j], b, peak[:, j])
            ok = ~np.isnan(env[:, 0])
            name = ep[len("/view/"):-len("/position")]
            rr.send_columns(f"/replay/envelope/{name}",
                            indexes=[rr.TimeColumn("speed_rpm", sequence=bins[ok].astype(np.int64))],
                            columns=rr.Scalars.columns(scalars=env[ok]), recording=rec)

    # 5. Campbell map of one sensor signal
    progress("[5/5] Campbell map")
    if pos is not None and len(pos) > 256 and "speed" in have:
        _, speed = read_log(path, "speed", t_from, t_to)
        fields = next(c for c in channels if c.name == "sensor_position").fields
        db, freq, edges = _stft_campbell(pos[:, fields.index(campbell_field)].astype(float), speed[:, 0],
                                         1.0 / tick_s)
        img = _colormap(db)
        h, w = img.shape[:2]
        rec.log("/replay/campbell/image", rr.Image(img), static=True)
        # 1x and 2x orders in pixel coordinates (row 0 = top = fmax)
        rpm = np.linspace(edges[0], edges[-1], 50)
        px = (rpm - edges[0]) / (edges[-1] - edges[0]) * w
        strips = []
        for order in (1, 2):
            f = order * rpm / 60
            py = h - f / max(freq[-1], 1e-9) * h
            sel = py >= 0
            strips.append(np.stack([px[sel], py[sel]], 1))
        rec.log("/replay/campbell/orders", rr.LineStrips2D(strips, colors=[(255, 255, 255), (255, 160, 60)],
                                                           labels=["1x", "2x"]), static=True)
        rec.log("/replay/campbell/axes", rr.TextDocument(
            f"columns: {edges[0]:.0f} .. {edges[-1]:.0f} rpm, rows: 0 .. {freq[-1]:.0f} Hz (bottom to top), "
            f"signal sensor_position.{campbell_field}"), static=True)

    rr.send_blueprint(replay_blueprint(channels, limits), recording=rec)
    rec.flush()
    rr.disconnect(recording=rec)
    progress(f"wrote {out} in {time.perf_counter() - t_start:.1f} s")
    return out

"""``twin view`` and ``twin replay``: look at run logs in Rerun.

``twin view LOG`` sends the log's view layer (``LOG.view.rrd``, see
``twin/runlog/viewlayer.py``; written by ``twin run``, built here once for
older logs) to a Rerun viewer: the whole run, decimated so that every peak is
kept. ``--from/--to`` adds the full-rate data of a window. ``--web`` serves
the web viewer and prints the address that loads the data. ``twin replay
LOG`` writes a Rerun recording from the log's 1 kHz view topics with orbits,
the 3D deflection shape, envelopes over speed and a Campbell map (see
``twin/runlog/replay.py``).

The raw log also opens without this module: ``rerun RUN.mcap RUN.rbl``.
"""
from __future__ import annotations

import argparse
import sys
import time
import urllib.parse
from pathlib import Path

from twin.errors import InputError


def _check_log(path: Path) -> None:
    if not path.exists():
        raise InputError(str(path), "LOG", "file does not exist")
    with open(path, "rb") as f:
        if f.read(8) != bytes([137, 77, 67, 65, 80, 48, 13, 10]):
            raise InputError(str(path), "LOG", "not an MCAP file (bad magic)")


def _window(args) -> tuple[float | None, float | None]:
    t0, t1 = args.t_from, args.t_to
    for key, t in (("--from", t0), ("--to", t1)):
        if t is not None and t < 0:
            raise InputError("command line", key, f"must be >= 0 s, got {t}")
    if t0 is not None and t1 is not None and t1 <= t0:
        raise InputError("command line", "--to", f"must be after --from ({t0} s), got {t1} s")
    return t0, t1


def view_layer_for(path: Path, *, rebuild: bool = False) -> Path:
    """The log's view layer (``<stem>.view.rrd``), built once if it is missing or older than the log."""
    from twin.runlog.viewlayer import build_view_layer, view_path
    from twin.runlog.viewrrd import stored_blueprint_params

    out = view_path(path)
    if (rebuild or not out.exists() or out.stat().st_mtime < path.stat().st_mtime
            or stored_blueprint_params(out) is None):
        print(f"building the view layer {out.name} (once per log) ...", file=sys.stderr)
        build_view_layer(path, out)
    return out


def web_address(web_port: int, grpc_uri: str) -> str:
    """Address of the web viewer that loads the data from ``grpc_uri`` (not Rerun's welcome screen)."""
    return f"http://localhost:{web_port}/?url={urllib.parse.quote(grpc_uri, safe='')}"


def cmd_view(args) -> int:
    """Open a log's view layer in the Rerun viewer (or the web viewer with ``--web``).

    The whole run is shown from its view layer (built once beside the log);
    ``--from/--to`` adds the full-rate data of that window in its own tab.
    """
    import rerun as rr
    import rerun.chunk as rrc

    from twin.runlog.blueprint import application_id
    from twin.runlog.reader import log_info
    from twin.runlog.viewblueprint import view_blueprint
    from twin.runlog.viewrrd import send_full_window, stored_blueprint_params

    path = Path(args.log)
    _check_log(path)
    t0, t1 = _window(args)
    info = log_info(path)
    if not info.complete:
        print(f"note: {path} is incomplete (the run did not finish cleanly); showing what was written")
    rrd = view_layer_for(path, rebuild=args.rebuild)
    tick = time.perf_counter()
    extra = []
    rec = rr.RecordingStream(application_id(path), recording_id=f"{path.stem}-view")
    if args.web:
        uri = rec.serve_grpc(grpc_port=args.grpc_port, server_memory_limit="4GiB")
    else:
        rec.spawn(memory_limit="75%")
    rec.send_chunks(rrc.RrdReader(str(rrd)).stream())
    if t0 is not None or t1 is not None:
        print(f"sending the full-rate data of {t0 or 0:g} .. {'the end' if t1 is None else f'{t1:g} s'}",
              file=sys.stderr)
        extra.append(send_full_window(rec, path, info, t0, t1))
    rec.send_blueprint(view_blueprint(stored_blueprint_params(rrd), extra_tabs=extra))
    rec.flush()
    print(f"sent {rrd.name} ({rrd.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - tick:.1f} s",
          file=sys.stderr)
    if args.web:
        address = web_address(args.web_port, uri)
        rr.serve_web_viewer(web_port=args.web_port, open_browser=not args.no_browser, connect_to=uri)
        print(f"web viewer with the data: {address}  (Ctrl-C to stop)", flush=True)
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    rec.disconnect()
    return 0


def cmd_replay(args) -> int:
    """Write a Rerun recording (.rrd) of a log with the richer replay views."""
    from twin.runlog.replay import replay

    path = Path(args.log)
    _check_log(path)
    t0, t1 = _window(args)
    out = Path(args.rrd) if args.rrd else path.with_suffix(".rrd")
    if out.exists() and not args.overwrite:
        raise InputError(str(out), "--rrd", "exists; pass --overwrite to replace it")
    replay(path, out, t_from=t0, t_to=t1)
    if args.spawn:
        import subprocess
        from twin.runlog import rerun_cli
        subprocess.Popen([rerun_cli(), str(out)])
    return 0


def register(subparsers) -> None:
    """Add the ``view`` and ``replay`` subcommands to the ``twin`` CLI."""
    p = subparsers.add_parser("view", help="open a run log (.mcap) in the Rerun viewer",
                              description=cmd_view.__doc__)
    p.add_argument("log", metavar="LOG", help="run log (.mcap)")
    p.add_argument("--web", action="store_true", help="serve the web viewer instead of the native one")
    p.add_argument("--web-port", type=int, default=9090, help="port of the web viewer (default 9090)")
    p.add_argument("--grpc-port", type=int, default=None, help="with --web: port of the data server (default 9876)")
    p.add_argument("--rebuild", action="store_true", help="rebuild the view layer even if it is up to date")
    p.add_argument("--no-browser", action="store_true", help="with --web: do not open a browser")
    p.add_argument("--from", dest="t_from", type=float, default=None, metavar="T", help="start time (s)")
    p.add_argument("--to", dest="t_to", type=float, default=None, metavar="T", help="end time (s)")
    p.set_defaults(func=cmd_view)

    p = subparsers.add_parser("replay", help="turn a run log into a Rerun recording (.rrd) with richer views",
                              description=cmd_replay.__doc__)
    p.add_argument("log", metavar="LOG", help="run log (.mcap)")
    p.add_argument("--rrd", metavar="OUT", default=None, help="output recording (default LOG with .rrd)")
    p.add_argument("--from", dest="t_from", type=float, default=None, metavar="T", help="start time (s)")
    p.add_argument("--to", dest="t_to", type=float, default=None, metavar="T", help="end time (s)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    p.add_argument("--spawn", action="store_true", help="open the recording in the Rerun viewer afterwards")
    p.set_defaults(func=cmd_replay)

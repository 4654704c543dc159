"""``twin view`` and ``twin replay``: look at run logs in Rerun.

``twin view LOG`` streams the log's view topics (not the full-rate blocks) into
a Rerun viewer with the log's blueprint, the log time shown as a duration from
the start of the run. ``--web`` serves the web viewer instead. ``twin replay
LOG`` writes a Rerun recording with orbits, the 3D deflection shape, envelopes
over speed and a Campbell map (see ``twin/runlog/replay.py``).

The raw log also opens without this module: ``rerun RUN.mcap RUN.rbl``.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from twin import checks
from twin.errors import InputError


def _window(args) -> tuple[float | None, float | None]:
    t0, t1 = args.t_from, args.t_to
    if t0 is not None and t1 is not None and t1 <= t0:
        raise InputError("command line", "--to", f"must be after --from ({t0} s), got {t1} s")
    return t0, t1


def cmd_view(args) -> int:
    """Open a log in the Rerun viewer (or the web viewer with ``--web``)."""
    import rerun as rr

    from twin.runlog.blueprint import application_id, make_blueprint
    from twin.runlog.replay import useful_chunks, view_stream

    path = Path(args.log)
    info = checks.check_run_log(path)
    t0, t1 = _window(args)
    if not info.complete:
        print(f"note: {path} is incomplete (the run did not finish cleanly); showing what was written")
    blueprint = make_blueprint(info.channel_objects(), info.limits())
    rr.init(application_id(path), recording_id=f"{path.stem}-view")
    if args.web:
        uri = rr.serve_grpc(default_blueprint=blueprint)
        rr.serve_web_viewer(connect_to=uri, open_browser=not args.no_browser, web_port=args.web_port)
    else:
        rr.spawn(default_blueprint=blueprint)
    rr.send_chunks(useful_chunks(view_stream(path, t_from=t0, t_to=t1, indexed=info.indexed)))
    rr.send_blueprint(blueprint)
    if args.web:
        print(f"serving the web viewer on http://localhost:{args.web_port}  (Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1)
        except KeyboardInterrupt:
            pass
    rr.disconnect()
    return 0


def cmd_replay(args) -> int:
    """Write a Rerun recording (.rrd) of a log with the richer replay views."""
    from twin.runlog.replay import replay

    path = Path(args.log)
    checks.check_run_log(path)
    t0, t1 = _window(args)
    out = checks.check_output_file(args.rrd if args.rrd else path.with_suffix(".rrd"), "--rrd",
                                   overwrite=args.overwrite)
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
    p.add_argument("--web-port", type=checks.port, default=9090, help="port of the web viewer (default 9090)")
    p.add_argument("--no-browser", action="store_true", help="with --web: do not open a browser")
    p.add_argument("--from", dest="t_from", type=checks.nonnegative_float, default=None, metavar="T",
                   help="start time (s)")
    p.add_argument("--to", dest="t_to", type=checks.nonnegative_float, default=None, metavar="T", help="end time (s)")
    p.set_defaults(func=cmd_view)

    p = subparsers.add_parser("replay", help="turn a run log into a Rerun recording (.rrd) with richer views",
                              description=cmd_replay.__doc__)
    p.add_argument("log", metavar="LOG", help="run log (.mcap)")
    p.add_argument("--rrd", metavar="OUT", default=None, help="output recording (default LOG with .rrd)")
    p.add_argument("--from", dest="t_from", type=checks.nonnegative_float, default=None, metavar="T",
                   help="start time (s)")
    p.add_argument("--to", dest="t_to", type=checks.nonnegative_float, default=None, metavar="T", help="end time (s)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing OUT")
    p.add_argument("--spawn", action="store_true", help="open the recording in the Rerun viewer afterwards")
    p.set_defaults(func=cmd_replay)

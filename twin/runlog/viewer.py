"""Send a log's view layer to a Rerun viewer (native, or the web viewer through a gRPC server).

Used by ``twin view``, ``twin replay`` (to a file) and the headless browser check
(``twin.runlog.screenshot``).
"""
from __future__ import annotations

import sys
import time
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path


def view_layer_for(path: Path, *, rebuild: bool = False) -> Path:
    """The log's view layer (``<stem>.view.rrd``), built once if missing, older than the log or of an old layout."""
    from twin.runlog.viewlayer import build_view_layer, view_path
    from twin.runlog.viewrrd import stored_blueprint_params

    out = view_path(path)
    if (rebuild or not out.exists() or out.stat().st_mtime < path.stat().st_mtime
            or stored_blueprint_params(out) is None):
        print(f"building the view layer {out.name} (once per log) ...", file=sys.stderr)
        build_view_layer(path, out)
    return out


def start_relay(rec, *, grpc_port: int | None, memory_limit: str) -> str:
    """Host a Rerun relay (a gRPC server buffering ``memory_limit`` of data) in this process for ``rec``;
    returns its URI. rerun-sdk 0.47 renamed ``serve_grpc`` to ``serve_relay``; both are served."""
    serve = getattr(rec, "serve_relay", None) or rec.serve_grpc
    return serve(grpc_port=grpc_port, server_memory_limit=memory_limit)


def web_address(web_port: int, grpc_uri: str) -> str:
    """Address of the web viewer that loads the data from ``grpc_uri`` (not Rerun's welcome screen)."""
    return f"http://localhost:{web_port}/?url={urllib.parse.quote(grpc_uri, safe='')}"


@dataclass
class ViewSession:
    """A recording stream holding a view layer, and what is needed to re-send its blueprint."""

    rec: object
    params: dict
    extra_tabs: list = field(default_factory=list)
    grpc_uri: str | None = None

    def show_tab(self, index: int) -> None:
        """Make tab ``index`` the active one (re-sends the blueprint)."""
        from twin.runlog.viewblueprint import view_blueprint
        self.rec.send_blueprint(view_blueprint(self.params, extra_tabs=self.extra_tabs, active_tab=index))

    def tab_names(self) -> list[str]:
        from twin.runlog.viewblueprint import TAB_NAMES
        return list(TAB_NAMES) + [t.name for t in self.extra_tabs]


def open_view(path, *, sink, t_from: float | None = None, t_to: float | None = None,
              grpc_port: int | None = None, rebuild: bool = False) -> ViewSession:
    """Send the view layer of ``path`` (plus the full-rate window ``[t_from, t_to)`` if given).

    ``sink``: ``"web"`` (a gRPC server of this process, ``grpc_uri``, for the web viewer),
    ``"spawn"`` (a native viewer) or a path (an ``.rrd`` file).
    """
    import rerun as rr
    import rerun.chunk as rrc

    from twin.runlog.blueprint import application_id
    from twin.runlog.reader import log_info
    from twin.runlog.viewrrd import send_full_window, stored_blueprint_params

    path = Path(path)
    info = log_info(path)
    if not info.complete:
        print(f"note: {path} is incomplete (the run did not finish cleanly); showing what was written",
              file=sys.stderr)
    rrd = view_layer_for(path, rebuild=rebuild)
    tick = time.perf_counter()
    rec = rr.RecordingStream(application_id(path), recording_id=f"{path.stem}-view")
    uri = None
    if sink == "web":
        uri = start_relay(rec, grpc_port=grpc_port, memory_limit="4GiB")
    elif sink == "spawn":
        rec.spawn(memory_limit="75%")
    else:
        rec.save(str(sink))
    rec.send_chunks(rrc.RrdReader(str(rrd)).stream())
    session = ViewSession(rec, stored_blueprint_params(rrd), grpc_uri=uri)
    if t_from is not None or t_to is not None:
        print(f"sending the full-rate data of {t_from or 0:g} s .. {'the end' if t_to is None else f'{t_to:g} s'}",
              file=sys.stderr)
        session.extra_tabs.append(send_full_window(rec, path, info, t_from, t_to))
    session.show_tab(0)
    rec.flush()
    print(f"sent {rrd.name} ({rrd.stat().st_size / 1e6:.1f} MB) in {time.perf_counter() - tick:.1f} s",
          file=sys.stderr)
    return session

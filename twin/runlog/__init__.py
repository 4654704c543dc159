"""Run logs: MCAP files of a simulated run that open directly in Rerun.

The simulator writes a log with :class:`RunLogWriter` (one ``append`` per block
of ticks); analysis reads it back with :func:`read_log`; ``twin view`` and
``twin replay`` (``twin/runlog/cli.py``) show it in Rerun. See
``twin/runlog/writer.py`` for the topics and schemas.
"""
from twin.runlog.channels import AIR_GAP_M, standard_channels, standard_limits
from twin.runlog.reader import LogInfo, log_info, read_events, read_log, read_shapes, read_view
from twin.runlog.writer import EVENT_KINDS, Channel, RunLogWriter

def rerun_cli() -> str:
    """Path of the ``rerun`` command: the one installed beside this Python (a venv not on PATH), else PATH's."""
    import shutil
    import sys
    from pathlib import Path
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else (shutil.which("rerun") or "rerun")


__all__ = ["rerun_cli", "AIR_GAP_M", "EVENT_KINDS", "Channel", "LogInfo", "RunLogWriter", "log_info", "read_events",
           "read_log", "read_shapes", "read_view", "standard_channels", "standard_limits"]

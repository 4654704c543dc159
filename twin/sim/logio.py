"""Bridge from the kernel's block outputs to the run log (``twin.runlog``)."""
from __future__ import annotations

import platform
from pathlib import Path

import numpy as np

from twin.inputs.rig import RigSpec
from twin.inputs.scenario import Scenario
from twin.sim import state


def open_log(path: Path, scn: Scenario, rig: RigSpec, *, overwrite: bool, extra_channels=()):
    """A :class:`twin.runlog.RunLogWriter` with the twin's channels (and ``extra_channels``), metadata and attachments."""
    from firmware_model.params import load_params
    from twin.runlog import RunLogWriter, standard_channels, standard_limits
    from twin.runlog.channels import lower_bias_channel

    # software versions and the git revision are recorded by the writer itself (twin.run metadata)
    tick_ns = int(round(1e9 / rig.amplifier.main_cycle_hz))  # the rig's main cycle (25,000 ns at 40 kHz)
    meta = {
        "scenario": scn.name, "rig": rig.name, "seed": str(scn.seed), "python": platform.python_version(),
        "tick_s": f"{tick_ns * 1e-9:.9g}", "time": f"log_time = tick x {tick_ns:,} ns from the start of the run",
    }
    attachments = {Path(scn.source).name: scn.text.encode(), Path(rig.source).name: rig.text.encode()}
    for p in {scn.controller, *(s.controller for s in scn.switches)}:
        attachments[Path(p).name] = Path(p).read_bytes()
    # a run with a dissimilar bias also logs the lower bearing's (bias_current is the upper one's)
    own = (lower_bias_channel(),) if any(load_params(p).dissimilar for p in (scn.controller, *(
        s.controller for s in scn.switches))) else ()
    return RunLogWriter(path, channels=standard_channels() + own + tuple(extra_channels), tick_ns=tick_ns, metadata=meta, attachments=attachments,
                        overwrite=overwrite, limits=standard_limits())


class BlockLogger:
    """Callable for :func:`twin.sim.runner.simulate`: hands each block to the writer.

    ``tap`` (e.g. :class:`twin.runlog.liveview.LiveView`) gets the same blocks, shapes and events
    as the writer, after it; the block arrays are new for every block and not modified afterwards.
    """

    def __init__(self, writer, tap=None):
        self.w = writer
        self.tap = tap
        self.extra: dict[str, np.ndarray] = {}   # rows of extra channels for the next block (open_log)

    def __call__(self, out: state.BlockOut, first: int, n: int, m) -> None:
        f = out.log_f[:n]
        block = {
            "sensor_adc": out.log_adc[:n].astype(np.int16),
            "sensor_position": f[:, state.LF_POS, :].astype(np.float32),
            "control_current": f[:, state.LF_IC, :].astype(np.float32),
            "current_ripple": f[:, state.LF_RIPPLE, :].astype(np.float32),
            "coil_voltage": f[:, state.LF_U, :].astype(np.float32),
            "duty": out.log_duty[:n].astype(np.int16),
            "deflection": out.log_defl[:n].astype(np.float32),
            "speed": out.log_speed[:n, 0:1].astype(np.float64),
            "bias_current": out.log_speed[:n, 1:2].astype(np.float32),
            "amb_rotor_loss": out.log_rloss[:n].astype(np.float32),
            **({"lower_bias_current": out.log_speed[:n, 2:3].astype(np.float32)}
               if np.any(m.set_bias_a[:, 0] != m.set_bias_a[:, 1]) else {}),
            **self.extra,
        }
        self.w.append(first, block)
        tap = self.tap
        if tap is not None:
            tap.block(first, block)
        nn = m.shape_z_m.shape[0]
        for k in range(out.nshape[0]):
            q = m.shape_map @ out.shape_xi[k]
            self.w.shape(int(out.shape_tick[k]), m.shape_z_m, q[:nn], q[nn:])
            if tap is not None:
                tap.shape(int(out.shape_tick[k]), m.shape_z_m, q[:nn], q[nn:])
        for row in out.events[:out.nevents[0]]:
            kind = state.EVENT_NAMES[int(row[1])]
            text = _event_text(kind, int(row[2]), float(row[3]))
            self.w.event(int(row[0]), kind, text, float(row[3]))
            if tap is not None:
                tap.event(int(row[0]), kind, text, float(row[3]))


def _event_text(kind: str, channel: int, value: float) -> str:
    axes = ("upper_x", "upper_y", "lower_x", "lower_y")
    if kind == "touchdown_contact":
        return f"contact at {('touchdown_upper', 'touchdown_lower', 'specimen')[channel]}, force {value:.1f} N"
    if kind == "current_limit":
        return f"|I_c| > I_B on {axes[channel]} ({value:.3f} A)"
    if kind == "voltage_limit":
        return f"duty at its limit on {axes[channel]} ({value:.2f} V)"
    if kind == "fixed_point_overflow":
        return f"{int(value)} firmware saturation/overflow counter increments"
    if kind == "scenario_step":
        return f"controller set {channel} loaded, I_B = {value:g} A"
    return f"fault {('sensor_lost', 'supply_dip', 'unbalance_jump', 'controller_off', 'watchdog_trip')[channel]} starts"

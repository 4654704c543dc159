"""The channel set the simulator logs, with view groups, units and limits.

Order of the bearing axes everywhere: upper_x, upper_y, lower_x, lower_y.
"""
from __future__ import annotations

import math

from twin.runlog.writer import Channel

AXES = ("upper_x", "upper_y", "lower_x", "lower_y")
#: rotor nodes whose deflection is logged and their radial air gap (m)
DEFLECTION_NODES = (2, 3, 6, 8, 9)
AIR_GAP_M = {2: 0.2e-3, 3: 0.4e-3, 6: 0.4e-3, 8: 0.2e-3, 9: 2.0e-3}
RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


def standard_channels() -> tuple[Channel, ...]:
    """Return the channels of a twin run, in logging order."""
    nodes = DEFLECTION_NODES
    return (
        Channel("sensor_adc", tuple(f"pos_{a}" for a in AXES) + tuple(f"cur_{a}" for a in AXES), "1",
                "int16", groups=(("position", tuple(f"pos_{a}" for a in AXES)),
                                 ("current", tuple(f"cur_{a}" for a in AXES)))),
        Channel("sensor_position", AXES, "m", "float32", view_unit="mm", view_scale=1e3),
        Channel("control_current", AXES, "A", "float32"),
        # PWM ripple of the control current within each main cycle (peak-to-peak)
        Channel("current_ripple", AXES, "A", "float32"),
        Channel("coil_voltage", AXES, "V", "float32"),
        Channel("duty", AXES, "1", "int16"),
        Channel("deflection", tuple(f"n{n}_{a}" for n in nodes for a in "xy"), "m", "float32",
                groups=tuple((f"n{n}", (f"n{n}_x", f"n{n}_y")) for n in nodes),
                view_unit="mm", view_scale=1e3),
        Channel("speed", ("speed",), "rad/s", "float64", envelope=False, view_unit="rpm",
                view_scale=RPM_PER_RAD_S),
        Channel("bias_current", ("bias_current",), "A", "float32", envelope=False),
        # AMB rotor remagnetisation loss from the run's own pole fluxes (twin.thermal.rotorloss; 0: rig without [losses])
        Channel("amb_rotor_loss", ("upper", "lower"), "W", "float32"),
    )


def lower_bias_channel() -> Channel:
    """The lower bearing's bias, logged beside ``bias_current`` (then the upper bearing's) by a run whose
    parameter sets give the lower bearing a bias of its own (``lower_bias_current_a``)."""
    return Channel("lower_bias_current", ("lower_bias_current",), "A", "float32", envelope=False)


def standard_limits() -> dict[str, object]:
    """Limit lines: the air gap of every deflection node and +/-I_B for the control currents."""
    lim: dict[str, object] = {f"deflection/n{n}": (-g, g) for n, g in AIR_GAP_M.items()}
    lim["control_current"] = "bias_current"
    return lim

"""Rig files: the hand-written description of a spindle, read into frozen specs.

A rig file is TOML with SI units in every key name. The minimal form (a
plain rotor on linear supports, for cross-checks with other rotordynamics
codes) needs only ``[[rotor.elements]]``, optionally ``[[rotor.disks]]``
and ``[[supports]]``. The full form adds the stator, the magnetic bearings,
the PMSM, the sensor chain and the amplifier. docs/rig-and-scenarios.md lists every key.

Everything is validated here, before any computation: a missing key, an
unknown key (which is also how a wrong unit suffix shows up), a value out of
range or a node that does not exist raises :class:`twin.errors.InputError`
naming the file, the key and the allowed range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.checks import num, warn
from twin.errors import InputError
from twin.tomlread import Table, load_toml
from twin import units

#: names of the paper's Fig. 2 locations and their node labels there
PAPER_LOCATIONS = {
    "sensor_upper": 1, "touchdown_upper": 2, "amb_upper": 3, "pmsm_upper": 4,
    "pmsm_lower": 5, "amb_lower": 6, "sensor_lower": 7, "touchdown_lower": 8, "specimen": 9,
}
_Z_TOL_M = 1e-6

#: what the closed-loop models and the simulator need beyond a plain rotor: tables, then rotor locations
CONTROLLED_RIG_TABLES = ("amb", "sensors", "amplifier", "stator")
CONTROLLED_RIG_LOCATIONS = ("sensor_upper", "touchdown_upper", "amb_upper", "amb_lower", "sensor_lower",
                            "touchdown_lower", "specimen")

#: plausible ranges for a high-speed AMB spindle (values outside get a warning, not an error):
#: (low, high, the unit slip that usually explains a value outside)
PLAUSIBLE_DENSITY = (1000.0, 22000.0, "CFRP 1600, steel 7850, tungsten 19300 kg/m3; "
                                      "a density in g/cm3 written as kg/m3?")
PLAUSIBLE_DIAMETER = (1e-3, 0.5, "a diameter in cm or mm written as m?")
PLAUSIBLE_YOUNGS = (1e10, 6e11, "steel 2.1e11 Pa; a modulus in GPa or MPa written as Pa?")
PLAUSIBLE_MASS = (0.0, 100.0, "a mass in g written as kg?")
PLAUSIBLE_STATOR_MASS = (0.1, 5000.0, "a mass in g written as kg?")
# hard limits of a lumped disk: beyond them the mass matrix is no longer a rotor's (1e308 kg
# overflows the assembly and the eigen-solver fails); a 10 t disk of 1 m radius has 5e3 kg m2
MAX_DISK_MASS_KG = 1e4
MAX_DISK_INERTIA_KG_M2 = 1e4
PLAUSIBLE_GAP = (1e-5, 3e-3, "a gap in mm written as m?")
PLAUSIBLE_ROTOR_LENGTH_M = (0.02, 3.0)


def require_controlled_rig(rig: "RigSpec", purpose: str) -> None:
    """Raise :class:`InputError` unless ``rig`` has what the closed loop needs (AMBs, sensors, amplifier,
    stator and the rotor locations of the paper's Fig. 2); ``purpose`` names the command."""
    missing = [f"[{name}]" for name in CONTROLLED_RIG_TABLES if getattr(rig, name) is None]
    if missing:
        raise InputError(rig.source, ", ".join(missing),
                         f"missing; {purpose} needs a rig with {', '.join(f'[{n}]' for n in CONTROLLED_RIG_TABLES)} "
                         "(a plain rotor on linear supports serves twin campbell only)")
    locs = [loc for loc in CONTROLLED_RIG_LOCATIONS if loc not in rig.rotor.locations]
    if locs:
        raise InputError(rig.source, "rotor.locations", f"{', '.join(locs)} missing; {purpose} needs "
                                                        f"{', '.join(CONTROLLED_RIG_LOCATIONS)}")


@dataclass(frozen=True)
class ElementSpec:
    """One Timoshenko element between node i and i+1 (SI)."""
    length_m: float
    outer_diameter_m: float
    inner_diameter_m: float
    youngs_modulus_pa: float
    shear_modulus_pa: float
    density_kg_m3: float
    #: mass without stiffness carried on the element (kg/m) and its diametral inertia per length (kg m)
    added_mass_per_length_kg_m: float = 0.0
    added_inertia_per_length_kg_m: float = 0.0
    #: polar inertia per length of the added mass (kg m); 2x diametral for a thin-walled tube slice
    added_polar_inertia_per_length_kg_m: float = 0.0


@dataclass(frozen=True)
class DiskSpec:
    """A lumped rigid body at a node, without stiffness."""
    node: int
    mass_kg: float
    polar_inertia_kg_m2: float
    diametral_inertia_kg_m2: float
    name: str = ""


@dataclass(frozen=True)
class SupportSpec:
    """An isotropic linear bearing between a rotor node and ground (or the stator)."""
    node: int
    stiffness_n_per_m: float
    damping_n_s_per_m: float


@dataclass(frozen=True)
class UnbalanceSpec:
    """An unbalance ``m e`` (kg m) at a node with its angular position (rad)."""
    node: int
    unbalance_kg_m: float
    phase_rad: float


@dataclass(frozen=True)
class RotorSpec:
    """The rotor: elements in order from node 0, lumped bodies, named nodes, unbalance."""
    elements: tuple[ElementSpec, ...]
    disks: tuple[DiskSpec, ...]
    node_z_m: tuple[float, ...]
    locations: dict[str, int] = field(default_factory=dict)
    unbalances: tuple[UnbalanceSpec, ...] = ()
    #: modal damping ratio per reference mode pair (sorted by frequency), then the default
    modal_damping_ratios: tuple[float, ...] = ()
    default_modal_damping_ratio: float = 0.0
    #: factor on the frequency of each reference mode pair (model updating, see
    #: :func:`twin.rotor.structure.rotor_stiffness_update`); () or 1.0: the FE model as built
    modal_frequency_factors: tuple[float, ...] = ()

    @property
    def nnodes(self) -> int:
        return len(self.node_z_m)


@dataclass(frozen=True)
class StatorBodySpec:
    """A rigid stator body: mass, transverse inertia about its CG, CG position."""
    name: str
    mass_kg: float
    transverse_inertia_kg_m2: float
    cg_z_m: float


@dataclass(frozen=True)
class StatorSpringSpec:
    """Spring-damper between two stator bodies (or a body and ground) at axial position z.

    Translational stiffness acts on the relative displacement at ``z_m``;
    rotational stiffness on the relative tilt.
    """
    body_a: str  # "ground" allowed
    body_b: str
    z_m: float
    stiffness_n_per_m: float
    rotational_stiffness_n_m_per_rad: float
    damping_n_s_per_m: float
    rotational_damping_n_m_s_per_rad: float


@dataclass(frozen=True)
class StatorSpec:
    """Rigid-body stator on springs; each rotor location's counterpart sits on one body."""
    bodies: tuple[StatorBodySpec, ...]
    springs: tuple[StatorSpringSpec, ...]
    attachment: dict[str, str]  # rotor location name -> stator body name
    default_body: str


@dataclass(frozen=True)
class SensorSpec:
    """Position and current sensor chain (paper Section 2.3)."""
    delay_s: float
    analog_lowpass_hz: float
    digital_lowpass_hz: float
    antialias_lowpass_hz: float
    position_noise_m: float
    current_noise_a: float


@dataclass(frozen=True)
class RunoutSpec:
    """Runout of the two position-sensor targets: one geometric pattern per target (paper 3.1).

    The target's radius deviation at body angle ``theta`` (rad, from the rotor's
    zero mark) is ``r(theta) = sum_h a_h cos(h theta + beta_h)``, h = 1, 2, ...
    (h = 1: eccentricity of the target; h >= 2: form errors and scratches). A
    sensor at stator angle ``alpha`` (x: 0, y: pi/2) faces the body angle
    ``alpha - phi`` (``phi`` the spin angle) and reads the rotor ``r(alpha - phi)``
    closer, i.e. adds ``r(alpha - phi)`` to its displacement. The x and y sensors
    of a plane thus see the same pattern a quarter turn apart.
    """
    amplitudes_m: tuple[float, ...]          # a_h, h = 1..n (m), both targets
    upper_phases_rad: tuple[float, ...]      # beta_h of the upper target (rad)
    lower_phases_rad: tuple[float, ...]      # beta_h of the lower target (rad)


@dataclass(frozen=True)
class EncoderSpec:
    """The drive's rotor angle encoder as the controller's FPGA reads it (synchronous compensation).

    The FPGA receives an angle word ``floor(frac(phi(t - delay_s) / 2 pi) 2^resolution_bits)``
    per main cycle (left-aligned in the 32-bit angle register, DATAPATH.md step 0b):
    ``resolution_bits`` per revolution and the transfer's latency ``delay_s``. Defaults [est]:
    a 16-bit absolute encoder whose word arrives one 25 us main cycle late.
    """
    resolution_bits: int = 16
    delay_s: float = 25.0e-6


@dataclass(frozen=True)
class AmplifierSpec:
    """PWM amplifier timing (paper Section 2.2)."""
    supply_voltage_v: float
    max_mean_voltage_v: float
    main_cycle_hz: float
    acquisition_s: float
    compute_s: float

    @property
    def delay_s(self) -> float:
        """Mean delay from sampling to applied voltage: acquisition + compute + half the window (paper: 14 us)."""
        window = 1.0 / self.main_cycle_hz - self.acquisition_s - self.compute_s
        return self.acquisition_s + self.compute_s + 0.5 * window


@dataclass(frozen=True)
class RigSpec:
    """A whole rig, as read from one file."""
    name: str
    source: str
    text: str
    rotor: RotorSpec
    supports: tuple[SupportSpec, ...]
    max_speed_rad_s: float
    stator: StatorSpec | None = None
    amb: object | None = None          # twin.magnetics.spec.AmbSpec
    pmsm: object | None = None         # twin.magnetics.pmsm.PmsmSpec
    sensors: SensorSpec | None = None
    amplifier: AmplifierSpec | None = None
    runout: RunoutSpec | None = None
    encoder: EncoderSpec = EncoderSpec()
    touchdown_gaps_m: dict[str, float] = field(default_factory=dict)
    #: contact law of the touchdown bearings and the specimen catcher (docs/physics.md 4)
    contact_stiffness_n_per_m: float = 1.0e8
    contact_damping_n_s_per_m: float = 2.0e3
    friction_coefficient: float = 0.2
    touchdown_race_inertia_kg_m2: float = 2.0e-5
    reference_support_stiffness_n_per_m: float = 1.0e6
    reduction_cutoff_hz: float = 5000.0

    @property
    def is_full(self) -> bool:
        """True when the rig has magnetic bearings (not only linear supports)."""
        return self.amb is not None


def load_rig(path: str | Path) -> RigSpec:
    """Read and validate a rig file; raises :class:`InputError` on any problem."""
    path = Path(path)
    top = load_toml(path)
    text = top.text
    rig_t = top.table("rig", required=False)
    name = path.stem
    max_speed_rpm = 40000.0
    if rig_t is not None:
        name = rig_t.string("name", default=name)
        rig_t.string("description", default="")
        max_speed_rpm = rig_t.number("max_speed_rpm", lo=0, lo_open=True, hi=200000, default=max_speed_rpm)
        rig_t.done()

    rotor = _read_rotor(top.table("rotor"))
    supports = tuple(_read_support(t, rotor) for t in top.tables("supports", required=False))

    stator = None
    st = top.table("stator", required=False)
    if st is not None:
        stator = _read_stator(st, rotor)

    amb = pmsm = None
    amb_t = top.table("amb", required=False)
    if amb_t is not None:
        from twin.magnetics.spec import AmbSpec
        amb = AmbSpec.from_table(amb_t)
        for loc in ("amb_upper", "amb_lower"):
            if loc not in rotor.locations:
                raise InputError(str(path), f"rotor.locations.{loc}", "required when [amb] is given")
    pmsm_t = top.table("pmsm", required=False)
    if pmsm_t is not None:
        from twin.magnetics.pmsm import PmsmSpec
        pmsm = PmsmSpec.from_table(pmsm_t)
        for loc in ("pmsm_upper", "pmsm_lower"):
            if loc not in rotor.locations:
                raise InputError(str(path), f"rotor.locations.{loc}", "required when [pmsm] is given")

    sensors = None
    sen_t = top.table("sensors", required=False)
    if sen_t is not None:
        sensors = SensorSpec(
            delay_s=sen_t.number("delay_s", lo=0, hi=25e-6),
            analog_lowpass_hz=sen_t.number("analog_lowpass_hz", lo=100, hi=1e7),
            digital_lowpass_hz=sen_t.number("digital_lowpass_hz", lo=100, hi=1e7),
            antialias_lowpass_hz=sen_t.number("antialias_lowpass_hz", lo=100, hi=1e7),
            position_noise_m=sen_t.number("position_noise_m", lo=0, hi=1e-4),
            current_noise_a=sen_t.number("current_noise_a", lo=0, hi=1.0),
        )
        sen_t.done()

    amplifier = None
    amp_t = top.table("amplifier", required=False)
    if amp_t is not None:
        amplifier = AmplifierSpec(
            supply_voltage_v=amp_t.number("supply_voltage_v", lo=0, lo_open=True, hi=1000),
            max_mean_voltage_v=amp_t.number("max_mean_voltage_v", lo=0, lo_open=True, hi=1000),
            main_cycle_hz=amp_t.number("main_cycle_hz", lo=1000, hi=1e6),
            acquisition_s=amp_t.number("acquisition_s", lo=0, hi=1e-3),
            compute_s=amp_t.number("compute_s", lo=0, hi=1e-3),
        )
        if amplifier.max_mean_voltage_v > amplifier.supply_voltage_v:
            raise amp_t.error("max_mean_voltage_v",
                              f"must not exceed supply_voltage_v = {num(amplifier.supply_voltage_v)}")
        if amplifier.acquisition_s + amplifier.compute_s >= 1.0 / amplifier.main_cycle_hz:
            raise amp_t.error("compute_s", "acquisition_s + compute_s must be shorter than one main cycle")
        amp_t.done()

    runout = None
    ro_t = top.table("runout", required=False)
    if ro_t is not None:
        amps = tuple(ro_t.numbers("amplitudes_m", lo=0, hi=1e-4))
        if not 1 <= len(amps) <= 12:
            raise ro_t.error("amplitudes_m", f"{len(amps)} harmonics given; allowed 1..12 (h = 1, 2, ..., 12)")
        phases = []
        for key in ("upper_phases_deg", "lower_phases_deg"):
            ph = ro_t.numbers(key, lo=-360, hi=360)
            if len(ph) != len(amps):
                raise ro_t.error(key, f"{len(ph)} values; must have one per harmonic of amplitudes_m ({len(amps)})")
            phases.append(tuple(math.radians(v) for v in ph))
        ro_t.done()
        runout = RunoutSpec(amps, phases[0], phases[1])

    gaps: dict[str, float] = {}
    contact = {}
    td_t = top.table("touchdown", required=False)
    if td_t is not None:
        contact = dict(
            contact_stiffness_n_per_m=td_t.number("contact_stiffness_n_per_m", lo=0, lo_open=True, hi=1e11),
            contact_damping_n_s_per_m=td_t.number("contact_damping_n_s_per_m", lo=0, hi=1e7),
            friction_coefficient=td_t.number("friction_coefficient", lo=0, hi=2.0),
            touchdown_race_inertia_kg_m2=td_t.number("race_inertia_kg_m2", lo=0, hi=10.0))
        for loc in ("touchdown_upper", "touchdown_lower", "specimen"):
            key = f"{loc}_gap_m"
            if td_t.has(key):
                if loc not in rotor.locations:
                    raise td_t.error(key, f"rotor.locations.{loc} is not defined")
                gaps[loc] = td_t.number(key, lo=0, lo_open=True, hi=0.05, plausible=PLAUSIBLE_GAP)
        td_t.done()

    encoder = EncoderSpec()
    enc_t = top.table("encoder", required=False)
    if enc_t is not None:
        encoder = EncoderSpec(resolution_bits=enc_t.integer("resolution_bits", lo=8, hi=32, default=16),
                              delay_s=enc_t.number("delay_s", lo=0.0, hi=1e-3, default=25.0e-6))
        enc_t.done()

    red_t = top.table("reduction", required=False)
    k_ref, cutoff = 1.0e6, 5000.0
    if red_t is not None:
        k_ref = red_t.number("reference_support_stiffness_n_per_m", lo=0, lo_open=True, hi=1e10, default=k_ref)
        cutoff = red_t.number("cutoff_hz", lo=100, hi=1e5, default=cutoff)
        red_t.done()
    for extra in ("losses", "thermal"):   # read and checked by twin.thermal.params
        top.table(extra, required=False)
    top.done()
    return RigSpec(name=name, source=str(path), text=text, rotor=rotor, supports=supports,
                   max_speed_rad_s=units.rpm_to_rad_s(max_speed_rpm), stator=stator, amb=amb,
                   pmsm=pmsm, sensors=sensors, amplifier=amplifier, runout=runout, encoder=encoder, touchdown_gaps_m=gaps,
                   reference_support_stiffness_n_per_m=k_ref, reduction_cutoff_hz=cutoff, **contact)


def _read_element(t: Table) -> tuple[ElementSpec, int]:
    count = t.integer("count", lo=1, hi=1000, default=1)
    length = t.number("length_m", lo=0, lo_open=True, hi=10.0)
    od = t.number("outer_diameter_m", lo=0, lo_open=True, hi=5.0, plausible=PLAUSIBLE_DIAMETER)
    idm = t.number("inner_diameter_m", lo=0, hi=5.0)
    if idm >= od:
        raise t.error("inner_diameter_m", f"{num(idm)} must be smaller than outer_diameter_m = {num(od)}")
    e = t.number("youngs_modulus_pa", lo=1e6, hi=1e13, plausible=PLAUSIBLE_YOUNGS)
    g = t.number("shear_modulus_pa", lo=1e5, hi=1e13)
    if g > e / 2.0 * (1 + 1e-7):
        raise t.error("shear_modulus_pa",
                      f"{num(g)} implies Poisson's ratio E/(2G)-1 < 0; allowed <= E/2 = {num(e / 2)}")
    rho = t.number("density_kg_m3", lo=1.0, hi=30000.0, plausible=PLAUSIBLE_DENSITY)
    add_mass = add_id = add_ip = 0.0
    if t.has("added_density_kg_m3") or t.has("added_outer_diameter_m") or t.has("added_inner_diameter_m"):
        a_rho = t.number("added_density_kg_m3", lo=0, hi=30000.0,
                         plausible=None if t.data.get("added_density_kg_m3") == 0 else PLAUSIBLE_DENSITY)
        a_od = t.number("added_outer_diameter_m", lo=0, lo_open=True, hi=5.0, plausible=PLAUSIBLE_DIAMETER)
        a_id = t.number("added_inner_diameter_m", lo=0, hi=5.0)
        if a_id >= a_od:
            raise t.error("added_inner_diameter_m",
                          f"{num(a_id)} must be smaller than added_outer_diameter_m = {num(a_od)}")
        area = math.pi / 4 * (a_od**2 - a_id**2)
        i_d = math.pi / 64 * (a_od**4 - a_id**4)
        add_mass, add_id, add_ip = a_rho * area, a_rho * i_d, 2 * a_rho * i_d
    t.done()
    return ElementSpec(length / count, od, idm, e, g, rho, add_mass, add_id, add_ip), count


def _node_of(t: Table, node_z: list[float], key_node="node", key_z="z_m") -> int:
    """A node given by index (``node``) or by axial position (``z_m``)."""
    n = len(node_z)
    if t.has(key_node):
        return t.integer(key_node, lo=0, hi=n - 1)
    if t.has(key_z):
        z = t.number(key_z, lo=node_z[0] - _Z_TOL_M, hi=node_z[-1] + _Z_TOL_M)
        i = int(np.argmin(np.abs(np.asarray(node_z) - z)))
        if abs(node_z[i] - z) > _Z_TOL_M:
            raise t.error(key_z, f"{num(z)} m is not at a node; nearest nodes at "
                                 f"{node_z[max(i - 1, 0)]:.6g}, {node_z[i]:.6g}, {node_z[min(i + 1, n - 1)]:.6g} m")
        return i
    raise t.error(key_node, f"missing: give {key_node} (0..{n - 1}) or {key_z} (m)")


def _read_rotor(t: Table) -> RotorSpec:
    elements: list[ElementSpec] = []
    for et in t.tables("elements", min_count=1):
        spec, count = _read_element(et)
        elements.extend([spec] * count)
    node_z = [0.0]
    for e in elements:
        node_z.append(node_z[-1] + e.length_m)
    lo, hi = PLAUSIBLE_ROTOR_LENGTH_M
    if not lo <= node_z[-1] <= hi:
        warn(t.source, t.key("elements"), f"the rotor is {num(round(node_z[-1], 9))} m long, implausible for "
                                          f"this kind of machine; plausible [{num(lo)}, {num(hi)}] m (lengths in "
                                          "cm or mm written as m?)")

    disks = []
    for dt in t.tables("disks", required=False):
        disks.append(DiskSpec(
            node=_node_of(dt, node_z),
            mass_kg=dt.number("mass_kg", lo=0, hi=MAX_DISK_MASS_KG, plausible=PLAUSIBLE_MASS),
            polar_inertia_kg_m2=dt.number("polar_inertia_kg_m2", lo=0, hi=MAX_DISK_INERTIA_KG_M2),
            diametral_inertia_kg_m2=dt.number("diametral_inertia_kg_m2", lo=0, hi=MAX_DISK_INERTIA_KG_M2),
            name=dt.string("name", default=""),
        ))
        dt.done()

    locations: dict[str, int] = {}
    loc_t = t.table("locations", required=False)
    if loc_t is not None:
        for name in list(loc_t.data):
            sub = loc_t.table(name)
            if name not in PAPER_LOCATIONS and not name.startswith("extra_"):
                raise loc_t.error(name, "unknown location; allowed: " + ", ".join(PAPER_LOCATIONS)
                                  + " (or a name starting with extra_)")
            locations[name] = _node_of(sub, node_z)
            sub.done()
        loc_t.done()

    unbalances = []
    for ut in t.tables("unbalances", required=False):
        unbalances.append(UnbalanceSpec(
            node=_node_of(ut, node_z),
            unbalance_kg_m=units.g_mm_to_kg_m(ut.number("unbalance_g_mm", lo=0, hi=1e5)),
            phase_rad=math.radians(ut.number("phase_deg", lo=-360, hi=360, default=0.0)),
        ))
        ut.done()

    ratios: tuple[float, ...] = ()
    default_ratio = 0.0
    if t.has("modal_damping_ratios"):
        ratios = tuple(t.numbers("modal_damping_ratios", lo=0, hi=0.5))
    if t.has("default_modal_damping_ratio"):
        default_ratio = t.number("default_modal_damping_ratio", lo=0, hi=0.5)
    factors: tuple[float, ...] = ()
    if t.has("modal_frequency_factors"):
        factors = tuple(t.numbers("modal_frequency_factors", lo=0.5, hi=2.0))
    t.done()
    return RotorSpec(tuple(elements), tuple(disks), tuple(node_z), locations, tuple(unbalances),
                     ratios, default_ratio, factors)


def _read_support(t: Table, rotor: RotorSpec) -> SupportSpec:
    s = SupportSpec(node=_node_of(t, list(rotor.node_z_m)),
                    stiffness_n_per_m=t.number("stiffness_n_per_m", lo=0, hi=1e12),
                    damping_n_s_per_m=t.number("damping_n_s_per_m", lo=0, hi=1e9, default=0.0))
    t.done()
    return s


def _read_stator(t: Table, rotor: RotorSpec) -> StatorSpec:
    bodies = []
    for bt in t.tables("bodies", min_count=1):
        bodies.append(StatorBodySpec(
            name=bt.string("name"),
            mass_kg=bt.number("mass_kg", lo=0, lo_open=True, hi=1e6, plausible=PLAUSIBLE_STATOR_MASS),
            transverse_inertia_kg_m2=bt.number("transverse_inertia_kg_m2", lo=0, lo_open=True, hi=1e6),
            cg_z_m=bt.number("cg_z_m", lo=-100, hi=100),
        ))
        bt.done()
    names = [b.name for b in bodies]
    if len(set(names)) != len(names) or "ground" in names:
        raise t.error("bodies", "body names must be unique and not 'ground'")
    springs = []
    for st in t.tables("springs", min_count=1):
        between = st.strings("between", length=2, choices=tuple(names) + ("ground",))
        if between[0] == between[1]:
            raise st.error("between", f"the two ends must differ, got {between!r}")
        springs.append(StatorSpringSpec(
            body_a=between[0], body_b=between[1], z_m=st.number("z_m", lo=-100, hi=100),
            stiffness_n_per_m=st.number("stiffness_n_per_m", lo=0, hi=1e12),
            rotational_stiffness_n_m_per_rad=st.number("rotational_stiffness_n_m_per_rad", lo=0, hi=1e12),
            damping_n_s_per_m=st.number("damping_n_s_per_m", lo=0, hi=1e9, default=0.0),
            rotational_damping_n_m_s_per_rad=st.number("rotational_damping_n_m_s_per_rad", lo=0, hi=1e9,
                                                       default=0.0),
        ))
        st.done()
    att_t = t.table("attachment", required=False)
    attachment: dict[str, str] = {}
    default_body = t.string("default_body", choices=tuple(names))
    if att_t is not None:
        for loc in list(att_t.data):
            if loc not in rotor.locations:
                raise att_t.error(loc, "not a location defined in rotor.locations")
            attachment[loc] = att_t.string(loc, choices=tuple(names))
        att_t.done()
    t.done()
    return StatorSpec(tuple(bodies), tuple(springs), attachment, default_body)

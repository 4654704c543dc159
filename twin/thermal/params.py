"""The rig's ``[losses]`` and ``[thermal]`` tables, read strictly (SI; degrees Celsius only where a key says ``_c``).

The rig reader (:func:`twin.rig.load_rig`) only admits the two tables; their
keys are checked here, through the same :class:`twin.tomlread.Table`, so a
typo, a wrong unit suffix or an out-of-range value names the file, the key
and the allowed range. A rig without either table is refused with one line
naming the table (:func:`load_thermal_rig`).

``[losses]`` (coefficients of :mod:`twin.thermal.losses`)::

    steinmetz_kh_w_per_kg = 0.025      # k_h in p_h = k_h f B^alpha (W/kg at 1 Hz, 1 T)
    steinmetz_alpha = 2.0
    eddy_kc_w_per_kg = 5.3e-5          # k_c in p_c = k_c (f B)^2
    excess_ke_w_per_kg = 1.0e-3        # k_e in p_e = k_e (f B)^1.5
    amb_rotor_loss_factor = 1.5        # rotating / lumped-flux factor on the rotor remagnetisation
    amb_slot_fraction = 0.4            # share of the pole pitch between pole faces
    amb_stack_length_m = 0.04          # rotor lamination stack of one radial AMB
    ...

``[thermal]``: ambient, water, emissivities, ``[[thermal.rotor_nodes]]``
(z ranges of the rotor lumps, each with its material's specific heat and the
stator node it radiates to) and the three stator nodes
``[thermal.stator_amb_upper]``, ``[thermal.stator_pmsm]``,
``[thermal.stator_amb_lower]``. See ``scenarios/rigs/reference.toml``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from twin.errors import InputError
from twin.tomlread import Table, load_toml

STATOR_NODES = ("stator_amb_upper", "stator_pmsm", "stator_amb_lower")
CONTAINMENT = "containment"   # the vacuum chamber wall and liner, held at ambient


@dataclass(frozen=True)
class LossParams:
    """Coefficients of the loss models (SI, W/kg for the Steinmetz/Bertotti terms)."""
    steinmetz_kh_w_per_kg: float
    steinmetz_alpha: float
    eddy_kc_w_per_kg: float
    excess_ke_w_per_kg: float
    amb_rotor_loss_factor: float
    amb_slot_fraction: float
    amb_stack_length_m: float
    amb_stator_iron_mass_kg: float
    amb_control_current_rms_a: float
    thrust_disk_loss_30k_w: float
    thrust_disk_loss_standstill_w: float
    axial_amb_copper_w: float
    pmsm_rotor_loss_30k_w: float
    pmsm_rotor_loss_per_torque2_w_per_n2m2: float
    pmsm_torque_constant_n_m_per_a: float
    pmsm_phase_resistance_ohm: float
    pmsm_pole_pairs: int
    pmsm_stator_iron_mass_kg: float
    pmsm_stator_flux_density_t: float
    # flux-depth AMB rotor model (twin.thermal.fluxdepth)
    amb_rotor_model: str = "flux_depth"          # "flux_depth" | "surface" (the pole-face waveform on the whole stack)
    amb_pole_length_m: float = 0.024
    amb_rotor_outer_diameter_m: float = 0.100
    amb_rotor_inner_diameter_m: float = 0.048
    lamination_thickness_m: float = 0.35e-3
    lamination_conductivity_s_per_m: float = 2.0e6
    shaft_conductivity_s_per_m: float = 4.0e6
    shaft_relative_permeability: float = 300.0
    # temperature dependence (per K, about 20 C)
    lamination_resistivity_temp_coeff_per_k: float = 1.3e-3
    copper_resistance_temp_coeff_per_k: float = 3.93e-3
    magnet_remanence_temp_coeff_per_k: float = -1.2e-3

    def with_value(self, name: str, value: float) -> "LossParams":
        return replace(self, **{name: value})


@dataclass(frozen=True)
class RotorNode:
    """One rotor lump: the rotor between ``z_from_m`` and ``z_to_m`` (rig z), isothermal."""
    name: str
    z_from_m: float
    z_to_m: float
    specific_heat_j_per_kg_k: float
    conductivity_w_per_m_k: float
    faces: str                       # a stator node name or "containment"
    radiating_diameter_m: float      # outer diameter of the lump's cylindrical surface
    radial_gap_m: float
    face_area_m2: float = 0.0        # extra plane faces (disk faces) towards the same stator
    emissivity: float | None = None  # None: the rotor_emissivity
    conductance_to_previous_w_per_k: float | None = None  # None: from the shaft geometry
    face_outer_diameter_m: float | None = None   # outer diameter of the plane faces (windage); None: radiating


@dataclass(frozen=True)
class StatorNode:
    """One water-cooled stator node (a share of the spindle housing)."""
    name: str
    mass_fraction_of_housing: float
    specific_heat_j_per_kg_k: float
    water_conductance_w_per_k: float
    coil_capacity_j_per_k: float = 0.0      # > 0: a coil node of its own (the Pt100s of Fig. A4 sit on the coils)
    coil_to_stator_w_per_k: float = 0.0     # coil to the stator iron and housing (slot insulation, potting)
    coil_view_fraction: float = 0.0         # share of the facing rotor's cylinder that sees the coils (slots)

    @property
    def coil(self) -> bool:
        return self.coil_capacity_j_per_k > 0


@dataclass(frozen=True)
class ThermalParams:
    """The thermal network's parameters (SI; temperatures in deg C at this edge)."""
    ambient_c: float
    water_inlet_c: float
    water_flow_kg_per_s: float
    water_capacity_j_per_k: float
    rotor_emissivity: float
    stator_emissivity: float
    containment_emissivity: float
    upper_measurement_z_m: float
    lower_measurement_z_m: float
    rotor_nodes: tuple[RotorNode, ...]
    stator_nodes: tuple[StatorNode, ...]
    # rarefied gas in the vacuum chamber (twin.thermal.losses.windage_coefficients); 0 Pa: perfect vacuum
    chamber_pressure_pa: float = 0.0
    gas_molar_mass_kg_per_mol: float = 0.02897     # air
    gas_heat_capacity_ratio: float = 1.4
    gas_viscosity_pa_s: float = 1.81e-5            # air, 20 C
    gas_conductivity_w_per_m_k: float = 0.0257     # air, 20 C
    gas_accommodation: float = 0.9                 # tangential momentum and energy, engineering surfaces

    def with_value(self, name: str, value: float) -> "ThermalParams":
        return replace(self, **{name: value})


def _read_losses(t: Table) -> LossParams:
    p = LossParams(
        steinmetz_kh_w_per_kg=t.number("steinmetz_kh_w_per_kg", lo=0, hi=10),
        steinmetz_alpha=t.number("steinmetz_alpha", lo=1.0, hi=3.0),
        eddy_kc_w_per_kg=t.number("eddy_kc_w_per_kg", lo=0, hi=1e-2),
        excess_ke_w_per_kg=t.number("excess_ke_w_per_kg", lo=0, hi=1.0),
        amb_rotor_loss_factor=t.number("amb_rotor_loss_factor", lo=0, lo_open=True, hi=20),
        amb_slot_fraction=t.number("amb_slot_fraction", lo=0, lo_open=True, hi=0.9),
        amb_stack_length_m=t.number("amb_stack_length_m", lo=0, lo_open=True, hi=1.0),
        amb_stator_iron_mass_kg=t.number("amb_stator_iron_mass_kg", lo=0, hi=200),
        amb_control_current_rms_a=t.number("amb_control_current_rms_a", lo=0, hi=20),
        thrust_disk_loss_30k_w=t.number("thrust_disk_loss_30k_w", lo=0, hi=5000),
        thrust_disk_loss_standstill_w=t.number("thrust_disk_loss_standstill_w", lo=0, hi=5000),
        axial_amb_copper_w=t.number("axial_amb_copper_w", lo=0, hi=5000),
        pmsm_rotor_loss_30k_w=t.number("pmsm_rotor_loss_30k_w", lo=0, hi=5000),
        pmsm_rotor_loss_per_torque2_w_per_n2m2=t.number("pmsm_rotor_loss_per_torque2_w_per_n2m2", lo=0, hi=100),
        pmsm_torque_constant_n_m_per_a=t.number("pmsm_torque_constant_n_m_per_a", lo=0, lo_open=True, hi=100),
        pmsm_phase_resistance_ohm=t.number("pmsm_phase_resistance_ohm", lo=0, hi=100),
        pmsm_pole_pairs=t.integer("pmsm_pole_pairs", lo=1, hi=64),
        pmsm_stator_iron_mass_kg=t.number("pmsm_stator_iron_mass_kg", lo=0, hi=500),
        pmsm_stator_flux_density_t=t.number("pmsm_stator_flux_density_t", lo=0, hi=2.5),
        amb_rotor_model=t.string("amb_rotor_model", choices=("flux_depth", "surface"), default="flux_depth"),
        amb_pole_length_m=t.number("amb_pole_length_m", lo=0, lo_open=True, hi=1.0, default=0.024),
        amb_rotor_outer_diameter_m=t.number("amb_rotor_outer_diameter_m", lo=0, lo_open=True, hi=2.0, default=0.100),
        amb_rotor_inner_diameter_m=t.number("amb_rotor_inner_diameter_m", lo=0, lo_open=True, hi=2.0, default=0.048),
        lamination_thickness_m=t.number("lamination_thickness_m", lo=1e-5, hi=5e-3, default=0.35e-3),
        lamination_conductivity_s_per_m=t.number("lamination_conductivity_s_per_m", lo=1e5, hi=1e8, default=2.0e6),
        shaft_conductivity_s_per_m=t.number("shaft_conductivity_s_per_m", lo=1e5, hi=1e8, default=4.0e6),
        shaft_relative_permeability=t.number("shaft_relative_permeability", lo=1, hi=1e5, default=300.0),
        lamination_resistivity_temp_coeff_per_k=t.number("lamination_resistivity_temp_coeff_per_k", lo=0, hi=0.01,
                                                         default=1.3e-3),
        copper_resistance_temp_coeff_per_k=t.number("copper_resistance_temp_coeff_per_k", lo=0, hi=0.01,
                                                    default=3.93e-3),
        magnet_remanence_temp_coeff_per_k=t.number("magnet_remanence_temp_coeff_per_k", lo=-0.01, hi=0,
                                                   default=-1.2e-3),
    )
    if p.amb_rotor_inner_diameter_m >= p.amb_rotor_outer_diameter_m:
        raise t.error("amb_rotor_inner_diameter_m", f"{p.amb_rotor_inner_diameter_m:g} must be below "
                                                    f"amb_rotor_outer_diameter_m = {p.amb_rotor_outer_diameter_m:g}")
    if p.amb_pole_length_m > p.amb_stack_length_m:
        raise t.error("amb_pole_length_m", f"{p.amb_pole_length_m:g} m is longer than the stack "
                                           f"(amb_stack_length_m = {p.amb_stack_length_m:g} m)")
    t.done()
    return p


def _read_thermal(t: Table, node_names_ok) -> ThermalParams:
    eps = dict(lo=0, lo_open=True, hi=1.0)
    amb = t.number("ambient_c", lo=-50, hi=100)
    water = t.number("water_inlet_c", lo=0, hi=100)
    flow = t.number("water_flow_kg_per_s", lo=0, lo_open=True, hi=100)
    wcap = t.number("water_capacity_j_per_k", lo=0, lo_open=True, hi=1e8)
    eps_r = t.number("rotor_emissivity", **eps)
    eps_s = t.number("stator_emissivity", **eps)
    eps_c = t.number("containment_emissivity", **eps)
    z_up = t.number("upper_measurement_z_m", lo=-10, hi=10)
    z_lo = t.number("lower_measurement_z_m", lo=-10, hi=10)
    stators = []
    for name in STATOR_NODES:
        s = t.table(name)
        stators.append(StatorNode(
            name=name,
            mass_fraction_of_housing=s.number("mass_fraction_of_housing", lo=0, lo_open=True, hi=1.0),
            specific_heat_j_per_kg_k=s.number("specific_heat_j_per_kg_k", lo=100, hi=5000),
            water_conductance_w_per_k=s.number("water_conductance_w_per_k", lo=0, hi=1e5),
            coil_capacity_j_per_k=s.number("coil_capacity_j_per_k", lo=0, hi=1e6, default=0.0),
            coil_to_stator_w_per_k=s.number("coil_to_stator_w_per_k", lo=0, hi=1e4, default=0.0),
            coil_view_fraction=s.number("coil_view_fraction", lo=0, hi=1.0, default=0.0)))
        if stators[-1].coil and stators[-1].coil_to_stator_w_per_k <= 0:
            raise s.error("coil_to_stator_w_per_k", "must be > 0 (up to 1e4 W/K) when coil_capacity_j_per_k > 0")
        s.done()
    if sum(s.mass_fraction_of_housing for s in stators) > 1.0 + 1e-12:
        raise t.error(f"{STATOR_NODES[-1]}.mass_fraction_of_housing",
                      "the stator nodes' mass fractions add up to more than 1 (the housing)")
    faces = STATOR_NODES + (CONTAINMENT,)
    rotors = []
    z_prev = None
    for r in t.tables("rotor_nodes", min_count=2):
        name = r.string("name")
        if name in [n.name for n in rotors] or name in faces:
            raise r.error("name", f"{name!r} is used twice; rotor node names must be unique")
        z0 = r.number("z_from_m", lo=-10, hi=10)
        z1 = r.number("z_to_m", lo=-10, hi=10)
        if z1 <= z0:
            raise r.error("z_to_m", f"must be above z_from_m = {z0}")
        if z_prev is not None and abs(z0 - z_prev) > 1e-9:
            raise r.error("z_from_m", f"{z0} leaves a gap or overlap; the rotor nodes must tile the rotor "
                                      f"in order (the previous one ends at {z_prev})")
        z_prev = z1
        rotors.append(RotorNode(
            name=name, z_from_m=z0, z_to_m=z1,
            specific_heat_j_per_kg_k=r.number("specific_heat_j_per_kg_k", lo=100, hi=5000),
            conductivity_w_per_m_k=r.number("conductivity_w_per_m_k", lo=0, lo_open=True, hi=1000),
            faces=r.string("faces", choices=faces),
            radiating_diameter_m=r.number("radiating_diameter_m", lo=0, lo_open=True, hi=5.0),
            radial_gap_m=r.number("radial_gap_m", lo=0, lo_open=True, hi=1.0),
            face_area_m2=r.number("face_area_m2", lo=0, hi=10, default=0.0),
            emissivity=r.number("emissivity", **eps) if r.has("emissivity") else None,
            conductance_to_previous_w_per_k=(r.number("conductance_to_previous_w_per_k", lo=0, lo_open=True,
                                                      hi=1e4) if r.has("conductance_to_previous_w_per_k")
                                             else None),
            face_outer_diameter_m=(r.number("face_outer_diameter_m", lo=0, lo_open=True, hi=5.0)
                                   if r.has("face_outer_diameter_m") else None)))
        r.done()
    node_names_ok(t, rotors, z_up, z_lo)
    gas = dict(
        chamber_pressure_pa=t.number("chamber_pressure_pa", lo=0, hi=100.0, default=0.0),
        gas_molar_mass_kg_per_mol=t.number("gas_molar_mass_kg_per_mol", lo=0.002, hi=0.2, default=0.02897),
        gas_heat_capacity_ratio=t.number("gas_heat_capacity_ratio", lo=1.0, lo_open=True, hi=1.67, default=1.4),
        gas_viscosity_pa_s=t.number("gas_viscosity_pa_s", lo=1e-6, hi=1e-4, default=1.81e-5),
        gas_conductivity_w_per_m_k=t.number("gas_conductivity_w_per_m_k", lo=1e-3, hi=1.0, default=0.0257),
        gas_accommodation=t.number("gas_accommodation", lo=0, lo_open=True, hi=1.0, default=0.9))
    t.done()
    return ThermalParams(ambient_c=amb, water_inlet_c=water, water_flow_kg_per_s=flow, water_capacity_j_per_k=wcap,
                         rotor_emissivity=eps_r, stator_emissivity=eps_s, containment_emissivity=eps_c,
                         upper_measurement_z_m=z_up, lower_measurement_z_m=z_lo,
                         rotor_nodes=tuple(rotors), stator_nodes=tuple(stators), **gas)


def _check_measurement(t: Table, rotors, z_up, z_lo) -> None:
    for key, z in (("upper_measurement_z_m", z_up), ("lower_measurement_z_m", z_lo)):
        if not rotors[0].z_from_m <= z <= rotors[-1].z_to_m:
            raise t.error(key, f"{z} lies outside the rotor nodes [{rotors[0].z_from_m}, {rotors[-1].z_to_m}] m")


def load_losses(path) -> LossParams | None:
    """The rig file's ``[losses]`` (strictly read), or ``None`` if it has none (the running twin's rotor losses)."""
    top = load_toml(path)
    return _read_losses(top.table("losses")) if top.has("losses") else None


@dataclass(frozen=True)
class ThermalRig:
    """A rig with its loss and thermal parameters."""
    rig: object            # twin.rig.RigSpec
    losses: LossParams
    thermal: ThermalParams


def load_thermal_rig(path) -> ThermalRig:
    """Read a rig file with ``[amb]``, ``[pmsm]``, ``[stator]``, ``[losses]`` and ``[thermal]``.

    Raises
    ------
    InputError
        One line naming the file and the missing table (``[losses]`` or
        ``[thermal]``), or the bad key and its allowed range.
    """
    from twin.inputs.rig import load_rig
    rig = load_rig(path)
    top = load_toml(path)
    for name in ("amb", "pmsm", "stator", "losses", "thermal"):
        if not top.has(name):
            raise InputError(str(path), f"[{name}]", "missing: the loss and thermal models need this table "
                                                     "(see scenarios/rigs/reference.toml)")
    losses = _read_losses(top.table("losses"))
    thermal = _read_thermal(top.table("thermal"), _check_measurement)
    housing = [b for b in rig.stator.bodies if b.name == rig.stator.default_body]
    if not housing:
        raise InputError(str(path), "stator.default_body", "the thermal model needs the spindle housing body")
    return ThermalRig(rig=rig, losses=losses, thermal=thermal)

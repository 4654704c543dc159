"""Lumped thermal network of the spindle and its numba integrator (docs/physics.md 8.3). SI: K, W, J/K.

Nodes (``[thermal]`` of the rig): the rotor lumps along z (each isothermal, e.g.
the upper measurement position with the thrust disk, the AMB stacks, the PMSM
rotor, the lower measurement position, the specimen), the three water-cooled
stator nodes (upper AMB with the axial AMB, PMSM, lower AMB) and the cooling
water. Boundaries at fixed temperature: the water inlet and the containment
(vacuum chamber wall and liner, at ambient).

Energy balance of node i (``C_i`` = mass x specific heat; rotor masses from the
rig's elements, their added masses and the disks in the lump's z range,
stator masses as shares of the housing body)::

    C_i dT_i/dt = P_i - sum_j G_ij (T_i - T_j) - gb_i (T_i - Tb_i) - sum_j K_ij (T_i^4 - T_j^4)

* conduction along the shaft between neighbouring rotor lumps, centre to centre,
  ``1/G = int dz / (k(z) A(z))`` over the shaft's cross-section (or the lump's
  ``conductance_to_previous_w_per_k``);
* stator to water ``G_sw`` (estimate); water to the inlet by the flow,
  ``gb = m_dot c_p`` (a well-mixed jacket);
* radiation between a rotor lump and the stator it faces, long concentric cylinders
  (Incropera, Fundamentals of Heat and Mass Transfer, Eq. 13.25):
  ``K = sigma A_1 / (1/eps_1 + (A_1/A_2)(1/eps_2 - 1))``, ``A = pi D L``, plus its plane
  faces as parallel plates (the same with ``A_1 = A_2``).

* each stator node may have a coil node (``coil_capacity_j_per_k > 0``): the AMB copper losses
  heat it, it conducts to its stator through ``coil_to_stator_w_per_k`` (slot liners and potting;
  in vacuum the only path, 0.5-5 W/K [est]) and sees ``coil_view_fraction`` of the facing rotor
  cylinders' radiation (the slots); the paper's Pt100s sit on the coils (Fig. A4);
* gas conduction at the chamber pressure in parallel with the radiation (free molecular to continuum,
  :func:`twin.thermal.losses.windage_coefficients`).

Surface parameters of the reference rig (``[thermal]``, each lump's ``emissivity``; ranges from
Incropera, *Fundamentals of Heat and Mass Transfer*, Table A.11, and docs/physics.md 8.3):
bare shaft and thrust disk (machined/ground steel) 0.35 [0.1, 0.6] (polished 0.07-0.1, oxidised 0.8),
ground lamination stacks 0.6 [0.3, 0.8], PMSM rotor (CFRP sleeve 0.85-0.9 over half, steel over the
rest) 0.75 [0.6, 0.8], FRP specimen 0.9 [0.85, 0.95], stator bores (coated laminations, varnished
coils) 0.7 [0.6, 0.9], containment liner (oxidised steel) 0.8 [0.6, 0.9]; shaft steel 45 W/(m K)
(42CrMo4 40-45), the aluminium taper 150 W/(m K) (7075-T6 130-150).

Time stepping: implicit trapezoidal rule, Newton on the nodal residual (dense,
12 nodes). The discrete energy balance ``sum_i C_i (T_i^1 - T_i^0) = dt/2 (P^0 + P^1
- Q_out^0 - Q_out^1)`` holds to the Newton tolerance: the integrator returns the energy
in (losses) and out (to the inlet water and the containment) of every cycle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from twin.thermal.params import CONTAINMENT, STATOR_NODES

SIGMA = 5.670374419e-8        # Stefan-Boltzmann constant (W/(m^2 K^4)), CODATA 2018
KELVIN = 273.15
WATER_CP = 4186.0             # J/(kg K)
_NEWTON_TOL_K = 1e-11
_NEWTON_STEPS = 12


def concentric_cylinders_k(a1_m2: float, a2_m2: float, eps1: float, eps2: float) -> float:
    """Radiation exchange coefficient ``K`` (W/K^4) of surface 1 enclosed by surface 2: ``Q = K (T1^4 - T2^4)``."""
    return SIGMA * a1_m2 / (1.0 / eps1 + (a1_m2 / a2_m2) * (1.0 / eps2 - 1.0))


@dataclass(frozen=True)
class Network:
    """A compiled thermal network: flat arrays for the kernels (SI, K)."""
    names: tuple[str, ...]
    capacity_j_per_k: np.ndarray          # (n,)
    conductance_w_per_k: np.ndarray       # (n, n) symmetric, zero diagonal
    boundary_w_per_k: np.ndarray          # (n,) to a fixed temperature
    boundary_k: np.ndarray                # (n,) that temperature (K)
    rad_i: np.ndarray                     # radiation pairs: i, j (j = -1: the containment), K (W/K^4)
    rad_j: np.ndarray
    rad_k: np.ndarray
    containment_k: float
    ambient_k: float
    component_node: np.ndarray            # node index of each loss component (losses.COMPONENTS order)
    upper: int                            # the nodes of the two measurement positions
    lower: int

    @property
    def n(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def node_losses(self, components_w: np.ndarray) -> np.ndarray:
        """Per-node losses (W) from per-component losses, shape ``(ncomp, ...)`` -> ``(..., n)``."""
        c = np.asarray(components_w, dtype=float)
        out = np.zeros(c.shape[1:] + (self.n,))
        for k, node in enumerate(self.component_node):
            out[..., node] += c[k]
        return out


def _shaft_area_m2(rig, z: float) -> float:
    zs = rig.rotor.node_z_m
    for e, el in enumerate(rig.rotor.elements):
        if zs[e] <= z <= zs[e + 1]:
            return math.pi / 4 * (el.outer_diameter_m ** 2 - el.inner_diameter_m ** 2)
    raise ValueError(f"z = {z} is outside the rotor")


def _resistance(rig, z0: float, z1: float, k: float, n: int = 200) -> float:
    """``int_z0^z1 dz / (k A(z))`` (K/W) by the midpoint rule over the shaft's sections."""
    if z1 <= z0:
        return 0.0
    h = (z1 - z0) / n
    return sum(h / (k * _shaft_area_m2(rig, z0 + (i + 0.5) * h)) for i in range(n))


def lump_mass_kg(rig, z0: float, z1: float, last: bool) -> float:
    """Rotor mass between z0 and z1 (kg): element material and added mass by overlap, disks at their node."""
    zs = np.asarray(rig.rotor.node_z_m)
    m = 0.0
    for e, el in enumerate(rig.rotor.elements):
        a, b = max(zs[e], z0), min(zs[e + 1], z1)
        if b > a:
            area = math.pi / 4 * (el.outer_diameter_m ** 2 - el.inner_diameter_m ** 2)
            m += (el.density_kg_m3 * area + el.added_mass_per_length_kg_m) * (b - a)
    for d in rig.rotor.disks:
        z = zs[d.node]
        if z0 <= z < z1 or (last and z == z1):
            m += d.mass_kg
    return m


def _lump_of(rotor_nodes, z: float) -> int:
    for i, r in enumerate(rotor_nodes):
        if r.z_from_m <= z < r.z_to_m or (i == len(rotor_nodes) - 1 and z == r.z_to_m):
            return i
    raise ValueError(f"z = {z} m is outside the rotor nodes")


def coil_name(stator: str) -> str:
    """The coil node of a stator node (``stator_amb_upper`` -> ``coil_amb_upper``)."""
    return "coil_" + stator[len("stator_"):]


def build_network(trig, tp=None) -> Network:
    """Compile the network of a :class:`twin.thermal.params.ThermalRig` (``tp`` overrides its ``[thermal]``).

    Nodes: the rotor lumps, the three stator nodes, a coil node for each stator with
    ``coil_capacity_j_per_k > 0`` (its copper losses; it sees ``coil_view_fraction`` of the facing
    rotor cylinders' radiation, the slots between the poles), the water. Gas conduction at the chamber
    pressure (:func:`twin.thermal.losses.windage_coefficients`) in parallel with each lump's radiation.
    """
    from twin.thermal.losses import COMPONENT_NODE, COMPONENTS, component_names, windage_coefficients
    rig = trig.rig
    tp = trig.thermal if tp is None else tp
    rotors = tp.rotor_nodes
    coils = [s for s in tp.stator_nodes if s.coil]
    names = tuple(r.name for r in rotors) + STATOR_NODES + tuple(coil_name(s.name) for s in coils) + ("water",)
    n = len(names)
    nr = len(rotors)
    cap = np.zeros(n)
    for i, r in enumerate(rotors):
        cap[i] = lump_mass_kg(rig, r.z_from_m, r.z_to_m, i == nr - 1) * r.specific_heat_j_per_kg_k
    housing = next(b for b in rig.stator.bodies if b.name == rig.stator.default_body)
    for k, s in enumerate(tp.stator_nodes):
        cap[nr + k] = s.mass_fraction_of_housing * housing.mass_kg * s.specific_heat_j_per_kg_k
    iw = n - 1
    cap[iw] = tp.water_capacity_j_per_k
    g = np.zeros((n, n))
    for s in coils:
        i, j = names.index(coil_name(s.name)), names.index(s.name)
        cap[i] = s.coil_capacity_j_per_k
        g[i, j] = g[j, i] = s.coil_to_stator_w_per_k
    for i in range(1, nr):
        a, b = rotors[i - 1], rotors[i]
        if b.conductance_to_previous_w_per_k is not None:
            gij = b.conductance_to_previous_w_per_k
        else:
            za, zb = 0.5 * (a.z_from_m + a.z_to_m), 0.5 * (b.z_from_m + b.z_to_m)
            gij = 1.0 / (_resistance(rig, za, a.z_to_m, a.conductivity_w_per_m_k)
                         + _resistance(rig, b.z_from_m, zb, b.conductivity_w_per_m_k))
        g[i - 1, i] = g[i, i - 1] = gij
    for k, s in enumerate(tp.stator_nodes):
        g[nr + k, iw] = g[iw, nr + k] = s.water_conductance_w_per_k
    gb = np.zeros(n)
    tb = np.full(n, tp.water_inlet_c + KELVIN)
    gb[iw] = tp.water_flow_kg_per_s * WATER_CP
    _, g_gas = windage_coefficients(tp, rotors)
    stator_of = {s.name: s for s in tp.stator_nodes}
    ri, rj, rk = [], [], []
    for i, r in enumerate(rotors):
        length = r.z_to_m - r.z_from_m
        eps1 = tp.rotor_emissivity if r.emissivity is None else r.emissivity
        eps2 = tp.containment_emissivity if r.faces == CONTAINMENT else tp.stator_emissivity
        a1 = math.pi * r.radiating_diameter_m * length
        a2 = math.pi * (r.radiating_diameter_m + 2 * r.radial_gap_m) * length
        k = concentric_cylinders_k(a1, a2, eps1, eps2)
        kf = concentric_cylinders_k(r.face_area_m2, r.face_area_m2, eps1, eps2) if r.face_area_m2 > 0 else 0.0
        j = -1 if r.faces == CONTAINMENT else names.index(r.faces)
        st = stator_of.get(r.faces)
        fv = st.coil_view_fraction if (st is not None and st.coil) else 0.0
        ri.append(i)
        rj.append(j)
        rk.append((1.0 - fv) * k + kf)
        if fv > 0:
            ri.append(i)
            rj.append(names.index(coil_name(st.name)))
            rk.append(fv * k)
        if g_gas[i] > 0:
            if j < 0:
                gb[i] += g_gas[i]
                tb[i] = tp.ambient_c + KELVIN
            else:
                g[i, j] += g_gas[i]
                g[j, i] += g_gas[i]
    comp = []
    z = np.asarray(rig.rotor.node_z_m)
    td = [d for d in rig.rotor.disks if "thrust" in d.name.lower()]
    coil_of = {s.name: names.index(coil_name(s.name)) for s in coils}
    for c in COMPONENTS:
        kind, where = COMPONENT_NODE[c]
        if kind == "stator":
            if "copper" in c and where in coil_of:
                comp.append(coil_of[where])
            else:
                comp.append(names.index(where))
            continue
        if where == "thrust_disk":
            zc = z[td[0].node] if td else z[0]
        elif where == "pmsm":
            zc = 0.5 * (z[rig.rotor.locations["pmsm_upper"]] + z[rig.rotor.locations["pmsm_lower"]])
        else:
            zc = z[rig.rotor.locations[where]]
        comp.append(_lump_of(rotors, zc))
    comp += list(range(nr))                                              # windage, the rotor's half
    comp += [names.index(r.faces) for r in rotors if r.faces in STATOR_NODES]   # and the wall's
    assert len(comp) == len(component_names(tp))
    return Network(
        names=names, capacity_j_per_k=cap, conductance_w_per_k=g, boundary_w_per_k=gb, boundary_k=tb,
        rad_i=np.asarray(ri, dtype=np.int64), rad_j=np.asarray(rj, dtype=np.int64), rad_k=np.asarray(rk),
        containment_k=tp.ambient_c + KELVIN, ambient_k=tp.ambient_c + KELVIN,
        component_node=np.asarray(comp, dtype=np.int64),
        upper=_lump_of(rotors, tp.upper_measurement_z_m), lower=_lump_of(rotors, tp.lower_measurement_z_m))


def net_args(net: Network) -> tuple:
    """The network's arrays in the order the kernels take them."""
    return (net.capacity_j_per_k, net.conductance_w_per_k, net.boundary_w_per_k, net.boundary_k,
            net.rad_i, net.rad_j, net.rad_k, net.containment_k)


@njit(cache=True)
def heat_out_w(t, g, gb, tb, ri, rj, rk, tc, q):
    """Net heat leaving each node ``q`` (W, written in place) at temperatures ``t`` (K); returns the heat
    leaving the network (to the inlet water and the containment)."""
    n = t.shape[0]
    out = 0.0
    for i in range(n):
        s = gb[i] * (t[i] - tb[i])
        out += s
        for j in range(n):
            s += g[i, j] * (t[i] - t[j])
        q[i] = s
    for m in range(ri.shape[0]):
        i = ri[m]
        j = rj[m]
        tj = tc if j < 0 else t[j]
        f = rk[m] * (t[i] ** 4 - tj ** 4)
        q[i] += f
        if j >= 0:
            q[j] -= f
        else:
            out += f
    return out


@njit(cache=True)
def _jacobian(t, g, gb, ri, rj, rk, jac, scale):
    """``jac += scale * dq/dT``."""
    n = t.shape[0]
    for i in range(n):
        d = gb[i]
        for j in range(n):
            d += g[i, j]
            jac[i, j] -= scale * g[i, j]
        jac[i, i] += scale * d
    for m in range(ri.shape[0]):
        i = ri[m]
        j = rj[m]
        di = 4.0 * rk[m] * t[i] ** 3
        jac[i, i] += scale * di
        if j >= 0:
            dj = 4.0 * rk[m] * t[j] ** 3
            jac[i, j] -= scale * dj
            jac[j, j] += scale * dj
            jac[j, i] -= scale * di


@njit(cache=True)
def step(t0, p0, p1, dt, cap, g, gb, tb, ri, rj, rk, tc, t1, q0, q1):
    """One trapezoidal step from ``t0`` (K) over ``dt`` (s) with losses ``p0 -> p1`` (W); ``t1`` in place.

    Returns ``(energy in, energy out)`` (J) of the step.
    """
    n = t0.shape[0]
    out0 = heat_out_w(t0, g, gb, tb, ri, rj, rk, tc, q0)
    for i in range(n):
        t1[i] = t0[i]
    jac = np.zeros((n, n))
    r = np.zeros(n)
    out1 = 0.0
    for _ in range(_NEWTON_STEPS):
        out1 = heat_out_w(t1, g, gb, tb, ri, rj, rk, tc, q1)
        for i in range(n):
            r[i] = cap[i] * (t1[i] - t0[i]) / dt - 0.5 * (p0[i] - q0[i] + p1[i] - q1[i])
        jac[:, :] = 0.0
        for i in range(n):
            jac[i, i] = cap[i] / dt
        _jacobian(t1, g, gb, ri, rj, rk, jac, 0.5)
        d = np.linalg.solve(jac, r)
        big = 0.0
        for i in range(n):
            t1[i] -= d[i]
            if abs(d[i]) > big:
                big = abs(d[i])
        if big < _NEWTON_TOL_K:
            break
    out1 = heat_out_w(t1, g, gb, tb, ri, rj, rk, tc, q1)
    e_in = 0.0
    for i in range(n):
        e_in += 0.5 * dt * (p0[i] + p1[i])
    return e_in, 0.5 * dt * (out0 + out1)


@njit(cache=True)
def run_cycles(t_start, pa, pb, dt, ncycles, cap, g, gb, tb, ri, rj, rk, tc):
    """Integrate ``ncycles`` identical cycles of ``dt.size`` steps; step k has the node losses
    ``pa[k]`` at its start and ``pb[k]`` at its end (W, shape ``(steps, n)``). Returns the temperatures
    at each cycle's end (``(ncycles + 1, n)``, row 0 the start) and the energy in / out per cycle (J)."""
    n = t_start.shape[0]
    hist = np.zeros((ncycles + 1, n))
    e_in = np.zeros(ncycles)
    e_out = np.zeros(ncycles)
    t = t_start.copy()
    t1 = np.zeros(n)
    q0 = np.zeros(n)
    q1 = np.zeros(n)
    hist[0] = t
    for c in range(ncycles):
        for k in range(dt.shape[0]):
            a, b = step(t, pa[k], pb[k], dt[k], cap, g, gb, tb, ri, rj, rk, tc, t1, q0, q1)
            e_in[c] += a
            e_out[c] += b
            for i in range(n):
                t[i] = t1[i]
        hist[c + 1] = t
    return hist, e_in, e_out


@njit(cache=True)
def steady_state(p, t_guess, g, gb, tb, ri, rj, rk, tc):
    """Temperatures (K) where the constant losses ``p`` (W) balance the heat flows (Newton)."""
    n = t_guess.shape[0]
    t = t_guess.copy()
    q = np.zeros(n)
    for _ in range(100):
        heat_out_w(t, g, gb, tb, ri, rj, rk, tc, q)
        jac = np.zeros((n, n))
        _jacobian(t, g, gb, ri, rj, rk, jac, 1.0)
        d = np.linalg.solve(jac, q - p)
        big = 0.0
        for i in range(n):
            t[i] -= d[i]
            big = max(big, abs(d[i]))
        if big < 1e-10:
            break
    return t

"""Touchdown bearings and the specimen catcher: contact forces for one tick (docs/physics.md 4).

Called by the kernel after the contact-free modal update; the forces it
returns are held over the tick like every other input.
"""
from __future__ import annotations

import math

from numba import njit

from twin.sim import model as mdl


@njit(cache=True, inline="always")
def _output_row(czT_re, czT_im, row, zr, zi):
    """One output ``Re(cz[row] z)`` from the split modal state."""
    acc = 0.0
    for j in range(zr.shape[0]):
        acc += czT_re[j, row] * zr[j] - czT_im[j, row] * zi[j]
    return acc


@njit(cache=True, inline="always")
def contact_candidates(czT_re, czT_im, zr, zi, y, u, cs, gaps, dt):
    """The cheap gate, at the tick's start (before the modal update): may a location touch?

    Clears the contact inputs ``u`` and the scratch ``cs`` (3, 8: active, nx,
    ny, delta_free, d0, vx, vy, fn). A location counts as a candidate if its
    position plus one tick at its velocity comes within 2 % of its clearance.
    One less than half its clearance out is no candidate without looking at its
    velocity: it would need 0.5 gap/dt (4 m/s at a 0.2 mm clearance) to arrive
    within the tick. Beyond that its velocity is computed from the modal state
    (the kernel's per-tick outputs leave the velocity rows out) and kept in ``cs``.
    Returns True if any location is a candidate; nearly always none is.
    """
    near = False
    for j in range(3):
        u[mdl.U_CONTACT + 2 * j] = 0.0
        u[mdl.U_CONTACT + 2 * j + 1] = 0.0
        cs[j, 0] = 0.0
        cs[j, 7] = 0.0
        x0 = y[mdl.Y_CON + 2 * j]
        y0 = y[mdl.Y_CON + 2 * j + 1]
        r2 = x0 * x0 + y0 * y0
        if r2 < 0.25 * gaps[j] * gaps[j]:
            continue
        vx = _output_row(czT_re, czT_im, mdl.Y_CON_V + 2 * j, zr, zi)
        vy = _output_row(czT_re, czT_im, mdl.Y_CON_V + 2 * j + 1, zr, zi)
        cs[j, 5] = vx
        cs[j, 6] = vy
        if math.sqrt(r2) + dt * math.sqrt(vx * vx + vy * vy) >= 0.98 * gaps[j]:
            cs[j, 0] = -1.0  # candidate
            near = True
    return near


@njit(cache=True, inline="always")
def contact_forces(czT_re, czT_im, H, y, zr, zi, u, cs, race_omega, gaps, radius, race_inertia, k_c, c_c, mu,
                   omega, dt):
    """Contact forces at the touchdown bearings and the specimen catcher, implicit in the normal.

    Penalty law ``F_n = k delta + c delta'`` (never pulling) on the penetration
    ``delta = |r| - gap`` of the relative deflection ``r`` at the end of the
    tick, with the one-tick compliance ``h = n^T H n`` of the exactly
    integrated mechanics: ``F_n = [(k + c/dt) delta_free - (c/dt) delta_0] /
    (1 + (k + c/dt) h)`` (backward Euler in the contact spring: stable for any
    stiffness). Coulomb friction ``mu F_n`` opposes the slip of the rotor
    surface against the race, ``Omega R + t.v - w_race R``, capped at the
    force that stops the slip within the tick (stick without chatter). A
    touchdown bearing's race spins up, ``J w_race' = -F_t R`` (docs/physics.md 4);
    the specimen catcher has no race.
    Call after the contact-free modal update, for the candidates that
    :func:`contact_candidates` marked in ``cs`` at the tick's start (``y`` still
    holds the outputs at the start). Writes the held forces into ``u`` and
    returns True if any acts.
    """
    keff = k_c + c_c / dt
    n_active = 0
    for j in range(3):
        if cs[j, 0] == 0.0:
            continue
        cs[j, 0] = 0.0
        gap = gaps[j]
        x0 = y[mdl.Y_CON + 2 * j]
        y0 = y[mdl.Y_CON + 2 * j + 1]
        r0 = math.sqrt(x0 * x0 + y0 * y0)
        # free end-of-tick position (without contact forces)
        xe = _output_row(czT_re, czT_im, mdl.Y_CON + 2 * j, zr, zi)
        ye = _output_row(czT_re, czT_im, mdl.Y_CON + 2 * j + 1, zr, zi)
        re = math.sqrt(xe * xe + ye * ye)
        if re <= gap:
            continue
        cs[j, 0] = 1.0
        cs[j, 1] = xe / re
        cs[j, 2] = ye / re
        cs[j, 3] = re - gap
        cs[j, 4] = max(r0 - gap, 0.0)
        n_active += 1
    if n_active == 0:
        return False
    # normal forces of all active contacts together: the locations are coupled through the
    # rotor (H's off-diagonal blocks); Gauss-Seidel on (I + keff H_nn) F = keff delta - (c/dt) d0
    for it in range(12 if n_active > 1 else 1):
        for j in range(3):
            if cs[j, 0] == 0.0:
                continue
            nxj, nyj = cs[j, 1], cs[j, 2]
            coupled = 0.0
            h_jj = 0.0
            for i in range(3):
                if cs[i, 0] == 0.0:
                    continue
                nxi, nyi = cs[i, 1], cs[i, 2]
                h = (nxj * (H[2 * j, 2 * i] * nxi + H[2 * j, 2 * i + 1] * nyi)
                     + nyj * (H[2 * j + 1, 2 * i] * nxi + H[2 * j + 1, 2 * i + 1] * nyi))
                if i == j:
                    h_jj = h
                else:
                    coupled += h * cs[i, 7]
            fn = (keff * (cs[j, 3] - coupled) - c_c / dt * cs[j, 4]) / (1.0 + keff * max(h_jj, 0.0))
            cs[j, 7] = fn if fn > 0.0 else 0.0
    any_on = False
    for j in range(3):
        fn = cs[j, 7]
        if cs[j, 0] == 0.0 or fn <= 0.0:
            continue
        nx, ny, vx, vy = cs[j, 1], cs[j, 2], cs[j, 5], cs[j, 6]
        tx = -ny
        ty = nx
        # slip of the rotor surface against the catcher (the race turns with it, if it has one)
        r_j = radius[j]
        slip = omega * r_j + tx * vx + ty * vy - race_omega[j] * r_j
        # Coulomb friction, but never more than what stops the slip within this tick:
        # with the tangential compliance h_t, a held force F changes the slip by ~2 F h_t / dt
        h_t = (tx * (H[2 * j, 2 * j] * tx + H[2 * j, 2 * j + 1] * ty)
               + ty * (H[2 * j + 1, 2 * j] * tx + H[2 * j + 1, 2 * j + 1] * ty))
        f_stick = abs(slip) * dt / (2.0 * max(h_t, 1e-30))
        ft = -min(mu * fn, f_stick) * (1.0 if slip > 0 else -1.0)
        if race_inertia[j] > 0.0:
            # the race spins up under the friction torque: J w' = -F_t r
            race_omega[j] += -ft * r_j * dt / race_inertia[j]
        u[mdl.U_CONTACT + 2 * j] = -fn * nx + ft * tx
        u[mdl.U_CONTACT + 2 * j + 1] = -fn * ny + ft * ty
        any_on = True
    return any_on

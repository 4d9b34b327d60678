"""The simulator as it was before it was compiled: the test suite's pure-Python oracle.

The same equations, written on components so that they run on Python floats (one run) or on
numpy arrays of shape (N,) (N runs in lockstep), RK4, and scipy's cubic splines to the output
grid. ``tests/simulate/test_kernel.py`` holds the compiled kernel (:mod:`drogue.simulate.kernel`)
to this to 1e-9: a change to the equations is made in both, or it fails.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from drogue.errors import DrogueError
from drogue.scenario import Scenario
from drogue.simulate import quaternion_to_matrix  # a numpy helper, not the equations: the oracle's own would be a copy

Model = Literal["legacy", "equivalent", "cg_aligned", "two_body"]
MODELS: tuple[str, ...] = ("legacy", "equivalent", "cg_aligned", "two_body")

#: Body rates beyond this are a blow-up, not a capsule under drogues (rad/s).
MAX_RATE_RAD_S = 50.0


# --- the two number types the equations run on ------------------------------------------


class _Scalar:
    """Python floats: one run."""

    sqrt, acos, atan2, sin, cos, pi = math.sqrt, math.acos, math.atan2, math.sin, math.cos, math.pi

    @staticmethod
    def clip(x, low, high):
        return low if x < low else high if x > high else x

    @staticmethod
    def maximum(a, b):
        return a if a > b else b

    @staticmethod
    def where(condition, a, b):
        return a if condition else b

    @staticmethod
    def table(x, xs, ys):
        """An aero table (lists), held at its ends."""
        return _Scalar.interp(x, xs, ys)

    @staticmethod
    def interp(x, xs, ys):
        """Linear interpolation on a table (lists), held at its ends."""
        if x <= xs[0]:
            return ys[0]
        if x >= xs[-1]:
            return ys[-1]
        i = bisect.bisect_right(xs, x) - 1
        t = (x - xs[i]) / (xs[i + 1] - xs[i])
        return ys[i] + t * (ys[i + 1] - ys[i])


class _Array:
    """numpy arrays of shape (N,): N runs in lockstep."""

    sqrt, acos, atan2, sin, cos, pi = np.sqrt, np.arccos, np.arctan2, np.sin, np.cos, np.pi
    clip, maximum, where, interp = np.clip, np.maximum, np.where, np.interp

    @staticmethod
    def table(x, xs, ys):
        """A table against ``xs`` (a list), held at its ends: one table for every run (a list), or one per run
        (an (N, K) array, row n read at x[n])."""
        if not isinstance(ys, np.ndarray):
            return np.interp(x, xs, ys)
        grid = np.asarray(xs, float)
        i = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
        w = np.clip((x - grid[i]) / (grid[i + 1] - grid[i]), 0.0, 1.0)
        rows = np.arange(ys.shape[0])
        return ys[rows, i] * (1 - w) + ys[rows, i + 1] * w


# --- parameters ---------------------------------------------------------------------------


@dataclass
class _ChuteParams:
    rx: object
    ry: object
    rz: object
    arm: object
    cds: object
    wake: object
    schedule: tuple[list, list] | None
    mass: object
    air_volume: object
    added: object
    k: object
    c: object
    trail: object
    align: object = 0.0  # two-body: fraction of the pull turned to the legacy direction
    rest_length: object = 0.0  # two-body riser, set from the initial state


@dataclass
class _Params:
    """Everything the equations read, as floats (one run) or (N,) arrays (N runs)."""

    m: object
    ixx: object
    iyy: object
    izz: object
    S: object
    l: object
    mrp: tuple
    table: tuple[list, list, list, list, list]  # aoa_deg, ca, cn, cm, cmq (shared by all runs)
    factors: tuple
    chutes: list[_ChuteParams]
    g: object
    density: object  # None: standard atmosphere
    wind: tuple
    profile: tuple[list, list, list] | None
    gust: tuple | None


def _params(scenarios: list[Scenario], vector: bool) -> _Params:
    """Parameters of one scenario (floats) or of several stacked into (N,) arrays."""
    first = scenarios[0]

    def col(get):
        values = [get(s) for s in scenarios]
        return np.asarray(values, dtype=np.float64) if vector else float(values[0])

    for s in scenarios[1:]:
        if not np.array_equal(s.aero.total_aoa_deg, first.aero.total_aoa_deg):
            raise DrogueError("Monte Carlo runs must share the aero tables' angles of attack")

    def aero_table(name: str):
        """One table for every run (a list), or, when the runs' differ, one row per run."""
        if vector and any(not np.array_equal(getattr(s.aero, name), getattr(first.aero, name)) for s in scenarios[1:]):
            return np.array([getattr(s.aero, name) for s in scenarios], float)
        return list(getattr(first.aero, name))

    chutes = []
    for c, chute in enumerate(first.chutes):
        schedule = None
        if chute.cds_fraction_schedule is not None:
            schedule = (list(chute.cds_fraction_schedule[:, 0]), list(chute.cds_fraction_schedule[:, 1]))
        chutes.append(
            _ChuteParams(
                rx=col(lambda s: s.chutes[c].attach_point_m[0]),
                ry=col(lambda s: s.chutes[c].attach_point_m[1]),
                rz=col(lambda s: s.chutes[c].attach_point_m[2]),
                arm=col(lambda s: s.chutes[c].attach_arm_m),
                cds=col(lambda s: s.chutes[c].cds_m2),
                wake=col(lambda s: s.chutes[c].wake_q_ratio),
                schedule=schedule,
                mass=col(lambda s: s.chutes[c].mass_kg),
                air_volume=col(lambda s: s.chutes[c].enclosed_air_m3),
                added=col(lambda s: s.chutes[c].added_mass_coefficient),
                k=col(lambda s: s.chutes[c].riser_stiffness_n_per_m),
                c=col(lambda s: s.chutes[c].riser_damping_n_s_per_m),
                trail=col(lambda s: s.chutes[c].trailing_distance_m),
                align=col(lambda s: s.chutes[c].legacy_alignment),
            )
        )
    a = first.aero
    profile = None
    if first.wind_profile is not None:
        profile = tuple(list(first.wind_profile[:, i]) for i in range(3))
    gust = None
    if first.gust is not None:
        gust = (first.gust[0], first.gust[1], tuple(float(v) for v in first.gust[2]))
    return _Params(
        m=col(lambda s: s.mass_kg),
        ixx=col(lambda s: s.inertia_kg_m2[0]),
        iyy=col(lambda s: s.inertia_kg_m2[1]),
        izz=col(lambda s: s.inertia_kg_m2[2]),
        S=col(lambda s: s.reference_area_m2),
        l=col(lambda s: s.reference_length_m),
        mrp=tuple(col(lambda s, i=i: s.aero.moment_reference_point_m[i]) for i in range(3)),
        table=(list(a.total_aoa_deg), aero_table("ca"), aero_table("cn"), aero_table("cm"), aero_table("cmq")),
        factors=tuple(col(lambda s, i=i: s.aero_factors[i]) for i in range(4)),
        chutes=chutes,
        g=col(lambda s: s.gravity_m_s2),
        density=None if first.density_kg_m3 is None else col(lambda s: s.density_kg_m3),
        wind=tuple(col(lambda s, i=i: s.wind_m_s[i]) for i in range(3)),
        profile=profile,
        gust=gust,
    )


# --- environment --------------------------------------------------------------------------


def standard_density(altitude_m, xp=_Scalar):
    """Air density of the 1976 US Standard Atmosphere's troposphere (0-11 km), kg/m^3.

    Parameters
    ----------
    altitude_m : float or ndarray
        Geopotential altitude above mean sea level, m.
    """
    temperature = 288.15 - 0.0065 * altitude_m
    return 1.225 * (temperature / 288.15) ** 4.2558797


def _density(z, p: _Params, xp):
    return standard_density(z, xp) if p.density is None else p.density


def _wind(t, z, p: _Params, xp):
    we, wn, wu = p.wind
    if p.profile is not None:
        we, wn = xp.interp(z, p.profile[0], p.profile[1]), xp.interp(z, p.profile[0], p.profile[2])
    if p.gust is not None:
        start, duration, (ge, gn, gu) = p.gust
        if start <= t <= start + duration:
            shape = 0.5 * (1 - math.cos(2 * math.pi * (t - start) / duration))  # 1-cosine gust
            we, wn, wu = we + shape * ge, wn + shape * gn, wu + shape * gu
    return we, wn, wu


# --- the equations of motion --------------------------------------------------------------

_BASE = 13  # x y z vx vy vz qw qx qy qz wx wy wz
_PER_DROGUE = 6  # two-body: drogue position and velocity in E


def _dynamics(t, s, p: _Params, xp, model: str, observe: bool = False):
    """Time derivative of the state ``s`` (a list of components); with ``observe``
    also the observables (airspeed, angles, forces) at this state: the capsule's own aero
    (:func:`_capsule`), each drogue's pull (:func:`_chute`), then the rigid body's motion."""
    x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s[:_BASE]
    rotation, airspeed, speed, qbar, alpha, qsl, (fx, fy, fz), moment = _capsule(t, s, p, xp)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    derivative_extra = []
    chute_obs = []
    for i, ch in enumerate(p.chutes):
        (cfx, cfy, cfz), moment, direction, tension, extra, canopy = _chute(t, s, i, ch, rotation, airspeed, speed, qbar, qsl, moment, p, xp, model)
        derivative_extra += extra
        fx, fy, fz = fx + cfx, fy + cfy, fz + cfz
        if observe:
            chute_obs += [*direction, cfx, cfy, cfz, tension, *canopy]
    mx, my, mz = moment
    # translation in E
    ax = (r00 * fx + r01 * fy + r02 * fz) / p.m
    ay = (r10 * fx + r11 * fy + r12 * fz) / p.m
    az = (r20 * fx + r21 * fy + r22 * fz) / p.m - p.g
    # attitude and rates
    dqw = -0.5 * (qx * wx + qy * wy + qz * wz)
    dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
    dqy = 0.5 * (qw * wy + qz * wx - qx * wz)
    dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
    dwx = (mx - (p.izz - p.iyy) * wy * wz) / p.ixx
    dwy = (my - (p.ixx - p.izz) * wz * wx) / p.iyy
    dwz = (mz - (p.iyy - p.ixx) * wx * wy) / p.izz
    derivative = [vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz, dwx, dwy, dwz] + derivative_extra
    if not observe:
        return derivative, None
    return derivative, [alpha, qbar, speed] + chute_obs


def _capsule(t, s, p: _Params, xp):
    """The capsule's rotation body -> E (its nine components), its airspeed in B, |airspeed|, the dynamic pressure,
    the total angle of attack (rad), q S l, and its own aero force (in B) and moment about the CG."""
    x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s[:_BASE]
    # rotation body -> E
    r00 = 1 - 2 * (qy * qy + qz * qz)
    r01 = 2 * (qx * qy - qw * qz)
    r02 = 2 * (qx * qz + qw * qy)
    r10 = 2 * (qx * qy + qw * qz)
    r11 = 1 - 2 * (qx * qx + qz * qz)
    r12 = 2 * (qy * qz - qw * qx)
    r20 = 2 * (qx * qz - qw * qy)
    r21 = 2 * (qy * qz + qw * qx)
    r22 = 1 - 2 * (qx * qx + qy * qy)
    rho = _density(z, p, xp)
    we, wn, wu = _wind(t, z, p, xp)
    ae, an, au = vx - we, vy - wn, vz - wu
    # airspeed in B
    ux = r00 * ae + r10 * an + r20 * au
    uy = r01 * ae + r11 * an + r21 * au
    uz = r02 * ae + r12 * an + r22 * au
    speed = xp.sqrt(ux * ux + uy * uy + uz * uz) + 1e-12
    qbar = 0.5 * rho * speed * speed
    alpha = xp.acos(xp.clip(-ux / speed, -1.0, 1.0))  # total angle of attack, rad
    cross = xp.sqrt(uy * uy + uz * uz) + 1e-12
    ey, ez = uy / cross, uz / cross  # crossflow direction in B
    aoa_deg, ca_t, cn_t, cm_t, cmq_t = p.table
    a_deg = alpha * (180.0 / math.pi)
    ca = xp.table(a_deg, aoa_deg, ca_t) * p.factors[0]
    cn = xp.table(a_deg, aoa_deg, cn_t) * p.factors[1]
    cm = xp.table(a_deg, aoa_deg, cm_t) * p.factors[2]
    cmq = xp.table(a_deg, aoa_deg, cmq_t) * p.factors[3]
    qs = qbar * p.S
    qsl = qs * p.l
    # capsule aero in B: axial along +x_B (the flow meets the heat shield), normal against the crossflow
    fx, fy, fz = ca * qs, -cn * qs * ey, -cn * qs * ez
    # moment about the MRP in the angle-of-attack plane (axis unit(u x -x_B) = (0, -ez, ey)), plus Cm_q
    damp = qsl * p.l / (2 * speed) * cmq
    mx = 0.0 * fx
    my = -cm * qsl * ez + damp * wy
    mz = cm * qsl * ey + damp * wz
    # moved to the CG: + r_mrp x F
    rx_, ry_, rz_ = p.mrp
    mx = mx + ry_ * fz - rz_ * fy
    my = my + rz_ * fx - rx_ * fz
    mz = mz + rx_ * fy - ry_ * fx
    return (r00, r01, r02, r10, r11, r12, r20, r21, r22), (ux, uy, uz), speed, qbar, alpha, qsl, (fx, fy, fz), (mx, my, mz)


def _chute(t, s, i: int, ch: _ChuteParams, rotation, airspeed, speed, qbar, qsl, moment, p: _Params, xp, model: str):
    """Drogue ``i``'s pull on the capsule (in B) as the drogue model has it, the moment with it added, the drogue's
    direction in B, the riser tension (two-body; 0 else), the derivative of its own state (two-body; none else), and
    the canopy as the model places it: (riser length, axis x, y, z in B). The models without a riser keep the
    canopy at the trailing distance along the drogue direction, its axis along the flow the model's pull follows
    (the attach point's for ``legacy`` and ``equivalent``, the CG's for ``cg_aligned``)."""
    ux, uy, uz = airspeed
    mx, my, mz = moment
    wx, wy, wz = s[10:13]
    cds = ch.cds if ch.schedule is None else ch.cds * xp.interp(t, ch.schedule[0], ch.schedule[1])
    q_chute = ch.wake * qbar
    # airspeed of the attach point in B: u + omega x r
    vax = ux + wy * ch.rz - wz * ch.ry
    vay = uy + wz * ch.rx - wx * ch.rz
    vaz = uz + wx * ch.ry - wy * ch.rx
    va = xp.sqrt(vax * vax + vay * vay + vaz * vaz) + 1e-12
    dx, dy, dz = -vax / va, -vay / va, -vaz / va  # the legacy drogue direction
    tension = 0.0 * qbar
    if model == "two_body":
        return _riser_pull(t, s, i, ch, rotation, (dx, dy, dz), cds, moment, p, xp)
    axis = (dx, dy, dz)
    if model == "legacy":
        f = q_chute * cds
        cfx, cfy, cfz = f * dx, f * dy, f * dz
        mx = mx + ch.ry * cfz - ch.rz * cfy
        my = my + ch.rz * cfx - ch.rx * cfz
        mz = mz + ch.rx * cfy - ch.ry * cfx
    elif model == "cg_aligned":
        f = q_chute * cds
        cfx, cfy, cfz = -f * ux / speed, -f * uy / speed, -f * uz / speed
        dx, dy, dz = -ux / speed, -uy / speed, -uz / speed
        axis = (dx, dy, dz)
        mx = mx + ch.ry * cfz - ch.rz * cfy
        my = my + ch.rz * cfx - ch.rx * cfz
        mz = mz + ch.rx * cfy - ch.ry * cfx
    elif model == "equivalent":
        f = q_chute * cds
        cfx, cfy, cfz = -f * ux / speed, -f * uy / speed, -f * uz / speed  # drag at the CG
        cm_alpha = -cds * ch.arm * ch.wake / (p.S * p.l)  # equation 4
        cm_q = -2 * cds * ch.arm * ch.arm * ch.wake / (p.S * p.l * p.l)  # equation 12
        # the angle between the attach-point line and the airflow (-u), about unit(r x u)
        ax_ = ch.ry * uz - ch.rz * uy
        ay_ = ch.rz * ux - ch.rx * uz
        az_ = ch.rx * uy - ch.ry * ux
        sine = xp.sqrt(ax_ * ax_ + ay_ * ay_ + az_ * az_) + 1e-15
        cosine = -(ch.rx * ux + ch.ry * uy + ch.rz * uz)
        delta = xp.atan2(sine, cosine)
        k_static = qsl * cm_alpha * xp.sin(delta) / sine
        # the damping about the axes normal to the attach-point line (the line equation 5's
        # lever arm R turns about; for an attach point on the symmetry axis, the pitch and yaw axes)
        k_damp = qsl * p.l / (2 * speed) * cm_q
        along = (wx * ch.rx + wy * ch.ry + wz * ch.rz) / (ch.arm * ch.arm)
        mx = mx + k_static * ax_ + k_damp * (wx - along * ch.rx)
        my = my + k_static * ay_ + k_damp * (wy - along * ch.ry)
        mz = mz + k_static * az_ + k_damp * (wz - along * ch.rz)
    return (cfx, cfy, cfz), (mx, my, mz), (dx, dy, dz), tension, [], (ch.trail + 0.0 * qbar, *axis)


def _riser_pull(t, s, i: int, ch: _ChuteParams, rotation, legacy_direction, cds, moment, p: _Params, xp):
    """The two-body model's drogue ``i``: the elastic riser's tension on the capsule (turned a fraction toward the
    legacy direction), and the drogue's own motion under its drag, the riser and its weight."""
    x, y, z, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s[:_BASE]
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    dx, dy, dz = legacy_direction
    mx, my, mz = moment
    derivative_extra = []
    j = _BASE + _PER_DROGUE * i
    px_, py_, pz_, dvx, dvy, dvz = s[j : j + _PER_DROGUE]
    # attach point and its velocity in E
    ae_x = x + r00 * ch.rx + r01 * ch.ry + r02 * ch.rz
    ae_y = y + r10 * ch.rx + r11 * ch.ry + r12 * ch.rz
    ae_z = z + r20 * ch.rx + r21 * ch.ry + r22 * ch.rz
    wrx, wry, wrz = wy * ch.rz - wz * ch.ry, wz * ch.rx - wx * ch.rz, wx * ch.ry - wy * ch.rx
    av_x = vx + r00 * wrx + r01 * wry + r02 * wrz
    av_y = vy + r10 * wrx + r11 * wry + r12 * wrz
    av_z = vz + r20 * wrx + r21 * wry + r22 * wrz
    lx, ly, lz = px_ - ae_x, py_ - ae_y, pz_ - ae_z
    length = xp.sqrt(lx * lx + ly * ly + lz * lz) + 1e-12
    nx, ny, nz = lx / length, ly / length, lz / length
    rate = (dvx - av_x) * nx + (dvy - av_y) * ny + (dvz - av_z) * nz
    stretch = length - ch.rest_length
    tension = xp.where(stretch > 0, xp.maximum(ch.k * stretch + ch.c * rate, 0.0), 0.0 * stretch)
    # on the capsule, at the attach point, toward the drogue: in B
    tex, tey, tez = tension * nx, tension * ny, tension * nz
    cfx = r00 * tex + r10 * tey + r20 * tez
    cfy = r01 * tex + r11 * tey + r21 * tez
    cfz = r02 * tex + r12 * tey + r22 * tez
    # the legacy alignment (the paper's remedy): the pull on the capsule turned by a fraction of the way
    # from the riser toward -(attach-point airspeed), the Apollo premise; the drogue still feels the riser
    bx = (1 - ch.align) * cfx + ch.align * tension * dx
    by = (1 - ch.align) * cfy + ch.align * tension * dy
    bz = (1 - ch.align) * cfz + ch.align * tension * dz
    turned = tension / (xp.sqrt(bx * bx + by * by + bz * bz) + 1e-12)
    cfx, cfy, cfz = bx * turned, by * turned, bz * turned
    mx = mx + ch.ry * cfz - ch.rz * cfy
    my = my + ch.rz * cfx - ch.rx * cfz
    mz = mz + ch.rx * cfy - ch.ry * cfx
    # the drogue: its drag on its own airspeed, the riser, its weight; air carried with it
    rho_d = _density(pz_, p, xp)
    de, dn, du = _wind(t, pz_, p, xp)
    sx, sy, sz = dvx - de, dvy - dn, dvz - du
    vd = xp.sqrt(sx * sx + sy * sy + sz * sz) + 1e-12
    drag = ch.wake * 0.5 * rho_d * vd * cds
    effective_mass = ch.mass + rho_d * ch.air_volume * (1 + ch.added)
    derivative_extra += [
        dvx,
        dvy,
        dvz,
        (-drag * sx - tex) / effective_mass,
        (-drag * sy - tey) / effective_mass,
        (-drag * sz - tez - ch.mass * p.g) / effective_mass,
    ]
    # the drogue direction is the riser's, in B; the canopy's axis lies along the flow past it (its own airspeed)
    dx = r00 * nx + r10 * ny + r20 * nz
    dy = r01 * nx + r11 * ny + r21 * nz
    dz = r02 * nx + r12 * ny + r22 * nz
    ox = -(r00 * sx + r10 * sy + r20 * sz) / vd
    oy = -(r01 * sx + r11 * sy + r21 * sz) / vd
    oz = -(r02 * sx + r12 * sy + r22 * sz) / vd
    return (cfx, cfy, cfz), (mx, my, mz), (dx, dy, dz), tension, derivative_extra, (length, ox, oy, oz)


# --- initial state ------------------------------------------------------------------------


def initial_attitude(velocity_e: NDArray, wind_e: NDArray, drogue_pitch_deg: float, drogue_yaw_deg: float, roll_deg: float) -> NDArray[np.float64]:
    """The quaternion (w, x, y, z), body -> E, that puts the airflow where the legacy drogues point.

    The direction -(v - wind) is seen in B at (``drogue_pitch_deg``, ``drogue_yaw_deg``)
    (the drogue-angle convention); ``roll_deg`` turns the body about it, from the
    orientation whose y_B lies in the horizontal plane.
    """
    from drogue.angles import angles_to_direction

    d_b = np.asarray(angles_to_direction(drogue_pitch_deg, drogue_yaw_deg), dtype=float)
    air = np.asarray(velocity_e, float) - np.asarray(wind_e, float)
    d_e = -air / np.linalg.norm(air)
    a_b = np.array([0.0, 1.0, 0.0]) - d_b[1] * d_b
    a_b /= np.linalg.norm(a_b)
    b_b = np.cross(d_b, a_b)
    up = np.array([0.0, 0.0, 1.0])
    a_e = np.cross(up, d_e)
    if np.linalg.norm(a_e) < 1e-9:  # flow straight up or down: any horizontal axis
        a_e = np.array([0.0, 1.0, 0.0]) - d_e[1] * d_e
    a_e /= np.linalg.norm(a_e)
    roll = math.radians(roll_deg)
    a_e = math.cos(roll) * a_e + math.sin(roll) * np.cross(d_e, a_e)
    b_e = np.cross(d_e, a_e)
    R = np.column_stack([d_e, a_e, b_e]) @ np.column_stack([d_b, a_b, b_b]).T
    return _matrix_to_quaternion(R)


def _matrix_to_quaternion(R: NDArray) -> NDArray[np.float64]:
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _initial_state(scenarios: list[Scenario], p: _Params, model: str, vector: bool) -> list:
    """The state at t = 0 (components; each (N,) for a Monte Carlo), and for ``two_body``
    each riser's unstretched length: stretched to the trailing distance by the initial drag."""
    rows, rest_lengths = [], []
    for sc in scenarios:
        wind = _wind_at_start(sc)
        q = initial_attitude(sc.velocity_m_s, wind, sc.drogue_pitch_deg, sc.drogue_yaw_deg, sc.roll_deg)
        row = [0.0, 0.0, sc.altitude_m, *sc.velocity_m_s, *q, *sc.body_rates_rad_s]
        if model == "two_body":
            R = quaternion_to_matrix(q)
            rho = sc.density_kg_m3 if sc.density_kg_m3 is not None else standard_density(sc.altitude_m)
            qbar = 0.5 * rho * float(np.linalg.norm(sc.velocity_m_s - wind)) ** 2
            rests = []
            for i, ch in enumerate(sc.chutes):
                attach = np.array([0.0, 0.0, sc.altitude_m]) + R @ ch.attach_point_m
                v_attach = sc.velocity_m_s + R @ np.cross(sc.body_rates_rad_s, ch.attach_point_m)
                air = v_attach - wind
                row += [*(attach - ch.trailing_distance_m * air / np.linalg.norm(air)), *v_attach]
                schedule = p.chutes[i].schedule
                fraction = 1.0 if schedule is None else float(np.interp(0.0, schedule[0], schedule[1]))
                rest = ch.trailing_distance_m - ch.wake_q_ratio * ch.cds_m2 * fraction * qbar / ch.riser_stiffness_n_per_m
                if rest <= 0:
                    raise DrogueError(
                        f"{sc.source}: chutes.{i}: riser_stiffness_n_per_m is too low: the initial drag would "
                        "stretch the riser by more than its own length"
                    )
                rests.append(rest)
            rest_lengths.append(rests)
        rows.append(row)
    for i, rests in enumerate(zip(*rest_lengths)):
        p.chutes[i].rest_length = np.array(rests) if vector else rests[0]
    state = np.array(rows, dtype=np.float64).T  # (components, N)
    return [state[k] for k in range(state.shape[0])] if vector else [float(v) for v in state[:, 0]]


def _wind_at_start(sc: Scenario) -> NDArray[np.float64]:
    """The wind at the initial altitude (east, north, up), m/s."""
    if sc.wind_profile is None:
        return np.asarray(sc.wind_m_s, dtype=float)
    prof = sc.wind_profile
    return np.array([np.interp(sc.altitude_m, prof[:, 0], prof[:, 1]), np.interp(sc.altitude_m, prof[:, 0], prof[:, 2]), sc.wind_m_s[2]])


# --- integration ----------------------------------------------------------------------------


def _integrate(state: list, p: _Params, model: str, scenario: Scenario, xp):
    """Fixed-step RK4. Returns (times, states, observables, failure): the states and the
    observables at every step, and (scalar) None or (step, message), (vector) {run: message}."""
    h = scenario.step_s
    steps = int(round(scenario.duration_s / h))
    vector = xp is _Array
    failures: dict[int, str] = {}
    times, states, observed = [], [], []
    half, sixth = h / 2, h / 6
    t = 0.0
    for n in range(steps + 1):
        k1, obs = _dynamics(t, state, p, xp, model, observe=True)
        times.append(t)
        states.append(state)
        observed.append(obs)
        if n == steps:
            break
        s2 = [a + half * b for a, b in zip(state, k1)]
        k2, _ = _dynamics(t + half, s2, p, xp, model)
        s3 = [a + half * b for a, b in zip(state, k2)]
        k3, _ = _dynamics(t + half, s3, p, xp, model)
        s4 = [a + h * b for a, b in zip(state, k3)]
        k4, _ = _dynamics(t + h, s4, p, xp, model)
        state = [a + sixth * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(state, k1, k2, k3, k4)]
        t = (n + 1) * h
        norm = xp.sqrt(state[6] ** 2 + state[7] ** 2 + state[8] ** 2 + state[9] ** 2)
        rate = xp.sqrt(state[10] ** 2 + state[11] ** 2 + state[12] ** 2)
        if vector:
            bad = ~np.isfinite(np.vstack(state)).all(axis=0) | (np.abs(norm - 1) > 0.1) | (rate > MAX_RATE_RAD_S) | (state[2] <= 0)
            for k in np.nonzero(bad)[0]:
                if int(k) not in failures:
                    failures[int(k)] = f"diverged at step {n + 1} (t = {t:.3f} s): " + _what(state, int(k), norm, rate)
            if bad.any():
                state = [np.where(bad, np.nan, a) for a in state]
                norm = np.where(bad, 1.0, norm)
        else:
            if not all(math.isfinite(v) for v in state) or abs(norm - 1) > 0.1 or rate > MAX_RATE_RAD_S or state[2] <= 0:
                return times, states, observed, (n + 1, _what(state, None, norm, rate))
        for i in range(6, 10):
            state[i] = state[i] / norm
    return times, states, observed, (failures if vector else None)


def _what(state: list, k: int | None, norm, rate) -> str:
    pick = (lambda a: a) if k is None else (lambda a: a[k])
    if not all(math.isfinite(float(pick(v))) for v in state):
        return "the state became NaN or infinite"
    if abs(float(pick(norm)) - 1) > 0.1:
        return f"the attitude quaternion's norm reached {float(pick(norm)):.3g}"
    if float(pick(rate)) > MAX_RATE_RAD_S:
        return f"body rates reached {float(pick(rate)):.3g} rad/s"
    return f"the capsule reached the ground (altitude {float(pick(state[2])):.1f} m)"


# --- the outputs, as the simulator gave them ------------------------------------------------


def fly(scenarios: list[Scenario], model: str) -> tuple[dict[str, NDArray], dict[int, str]]:
    """Every SimResult field of each run (a leading run axis) and the diverged runs' messages."""
    from drogue.angles import effective_direction

    vector = len(scenarios) > 1
    p = _params(scenarios, vector=vector)
    state = _initial_state(scenarios, p, model, vector=vector)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        times, states, observed, failures = _integrate(state, p, model, scenarios[0], _Array if vector else _Scalar)
    if not vector:
        failures = {} if failures is None else {0: failures[1]}
        if failures:
            return {}, failures
    t = np.asarray(times)
    S = np.moveaxis(np.array(states, dtype=np.float64), 0, -1)
    O = np.moveaxis(np.array(observed, dtype=np.float64), 0, -1)
    C = len(scenarios[0].chutes)
    chute = O[3:].reshape((C, 11) + O.shape[1:])
    direction = chute[:, 0:3]
    eff = effective_direction(*np.moveaxis(direction, 1, -1))
    fields = {
        "pitch_deg": np.degrees(np.arctan2(direction[:, 2], direction[:, 0])),
        "yaw_deg": np.degrees(np.arctan2(direction[:, 1], direction[:, 0])),
        "effective_pitch_deg": np.degrees(np.arctan2(eff[..., 2], eff[..., 0])),
        "effective_yaw_deg": np.degrees(np.arctan2(eff[..., 1], eff[..., 0])),
        "total_aoa_deg": np.degrees(O[0]),
        "body_rates_deg_s": np.degrees(S[10:13]),
        "position_m": S[0:3],
        "velocity_m_s": S[3:6],
        "quaternion": S[6:10],
        "airspeed_m_s": O[2],
        "dynamic_pressure_pa": O[1],
        "chute_force_n": chute[:, 3:6],
        "riser_tension_n": chute[:, 6] if model == "two_body" else np.full_like(chute[:, 6], np.nan),
        "riser_length_m": chute[:, 7],
        "canopy_axis_b": chute[:, 8:11],
    }
    fields = _resample(t, fields, scenarios[0])
    if vector:
        fields = {name: np.moveaxis(values, -2, 0) for name, values in fields.items()}
    else:
        fields = {name: values[None] for name, values in fields.items()}
    return fields, failures


def _resample(t, fields: dict[str, NDArray], scenario: Scenario) -> dict[str, NDArray]:
    """From the integration steps to the output grid by cubic splines (exact at the steps)."""
    from scipy.interpolate import CubicSpline

    rate = scenario.output_rate_hz
    n = int(math.floor(scenario.duration_s * rate + 1e-9)) + 1
    grid = np.arange(n) / rate
    if n == t.size and np.allclose(grid, t):
        return fields
    out = {}
    for name, values in fields.items():
        finite = np.isfinite(values)
        if finite.all():
            out[name] = CubicSpline(t, values, axis=-1)(grid)
        else:
            spline = CubicSpline(t, np.where(finite, values, 0.0), axis=-1)(grid)
            reach = np.apply_along_axis(lambda row: np.interp(grid, t, row), -1, finite.astype(float))
            out[name] = np.where(reach > 1 - 1e-9, spline, np.nan)
    out["quaternion"] = out["quaternion"] / np.linalg.norm(out["quaternion"], axis=0, keepdims=True)
    out["canopy_axis_b"] = out["canopy_axis_b"] / np.linalg.norm(out["canopy_axis_b"], axis=1, keepdims=True)
    return out

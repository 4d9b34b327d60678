"""The compiled simulator: the equations of motion, RK4 and the resampling as numba kernels.

One set of equations serves every model (its code, :data:`MODEL_CODES`) and every
caller: a run is one row of the parameter matrix (the columns below),
and a batch of N runs is a loop over rows, split over threads that run without the GIL. Inside a
kernel nothing raises: a run ends with a status code (:data:`FLOWN` or the
check that stopped it), the step and the value that failed the check; the one-line messages are
built in Python from them (:func:`drogue.simulate.batch.failure_text`).

Importing this module imports numba (about 0.5 s) but compiles nothing; the first call compiles
the kernels (once, cached on disk: numba's ``__pycache__`` beside this file, or the user's cache
folder when the install is read-only, or ``NUMBA_CACHE_DIR``), later processes load them from the
cache. ``docs/simulate.md`` says how the kernel is laid out and how to add a model.

Every number the compiled code reads is defined in this file (numba's cache is keyed on this file
alone, so a column moved elsewhere would leave a stale kernel behind); :mod:`drogue.simulate.batch`
packs scenarios into these columns and names the output rows.

A run's parameter row (``PARAMETERS`` columns, then ``CHUTE_COLUMNS`` per chute):

==================  ====================================================================
columns             what
==================  ====================================================================
``MASS``            capsule mass, kg
``INERTIA`` +0..2   principal inertias about x_B, y_B, z_B, kg m^2
``AREA``            reference area S, m^2
``LENGTH``          reference length l, m
``MRP`` +0..2       the aero tables' moment reference point in B, m
``FACTORS`` +0..3   multipliers of the ca, cn, cm and cmq tables
``GRAVITY``         m/s^2
``DENSITY``         a constant air density, kg/m^3; NaN: the 1976 standard atmosphere
``WIND`` +0..2      east, north, up, m/s (east and north replaced by the profile where there is one)
``GUST`` +0..4      start s, duration s, east, north, up m/s of a 1-cosine gust; start NaN: none
``ALTITUDE``        initial altitude, m
``VELOCITY`` +0..2  initial velocity east, north, up, m/s
``ATTITUDE`` +0..2  initial drogue pitch, drogue yaw, roll about the airflow, deg
``RATES`` +0..2     initial body rates p, q, r, rad/s
==================  ====================================================================

Per chute (from ``CHUTES`` on, ``CHUTE_COLUMNS`` apart): the attach point in B (m), the attach arm
(m), CdS (m^2), the wake's dynamic-pressure ratio, and the two-body canopy mass (kg), enclosed air
(m^3), added-mass coefficient, riser stiffness (N/m) and damping (N s/m), trailing distance (m),
legacy alignment (0-1).

Tables: the aero tables' angles of attack (K,) shared by every run, and per run the four tables
(N, 4, K), the wind profile (N, 3, P) (altitude m, east, north m/s; P = 0: none) and each chute's
CdS fraction schedule (N, C, 2, S) (time s, fraction) with its length per chute (C,) (0: none).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
_INLINE = {**_JIT, "inline": "always"}
DEG = 180.0 / math.pi

# --- the models --------------------------------------------------------------------------

LEGACY, EQUIVALENT, CG_ALIGNED, TWO_BODY = range(4)
MODEL_CODES = {"legacy": LEGACY, "equivalent": EQUIVALENT, "cg_aligned": CG_ALIGNED, "two_body": TWO_BODY}
"""The code the kernel knows each drogue model by."""

#: Body rates beyond this are a blow-up, not a capsule under drogues (rad/s).
MAX_RATE_RAD_S = 50.0

# --- a run's parameter row -----------------------------------------------------------------

MASS, INERTIA, AREA, LENGTH, MRP, FACTORS = 0, 1, 4, 5, 6, 9
GRAVITY, DENSITY, WIND, GUST = 13, 14, 15, 18
ALTITUDE, VELOCITY, ATTITUDE, RATES = 23, 24, 27, 30
CHUTES = 33
PARAMETERS = CHUTES
"""Columns before the first chute's."""

ATTACH, ARM, CDS, WAKE, CANOPY_MASS, AIR_VOLUME, ADDED_MASS, STIFFNESS, DAMPING, TRAIL, ALIGN = 0, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12
CHUTE_COLUMNS = 13

# --- the state and what the kernel observes at each step -----------------------------------

BASE_STATE = 13
"""x y z vx vy vz qw qx qy qz wx wy wz: the capsule."""
DROGUE_STATE = 6
"""Two-body: each drogue's position and velocity in E."""
CHUTE_OBSERVED = 11
"""Per chute: direction (3), force in B (3), riser tension, riser length, canopy axis (3)."""


# --- what a run ends as --------------------------------------------------------------------

FLOWN, NOT_FINITE, QUATERNION, RATE, GROUND, RISER_TOO_SOFT = range(6)
"""A run's status: flown to the end; or the step's check that stopped it."""


# --- environment -------------------------------------------------------------------------------


@njit(**_JIT)
def standard_density(altitude_m):
    """Air density of the 1976 US Standard Atmosphere's troposphere (0-11 km), kg/m^3, at ``altitude_m``
    (geopotential, above mean sea level, m)."""
    temperature = 288.15 - 0.0065 * altitude_m
    return 1.225 * (temperature / 288.15) ** 4.2558797


@njit(**_INLINE)
def _interval(x, xs, n):
    """The i with xs[i] <= x < xs[i + 1] among a sorted table's first ``n`` rows, for xs[0] < x < xs[n - 1]."""
    low, high = 0, n
    while low < high:  # bisect_right
        middle = (low + high) // 2
        if x < xs[middle]:
            high = middle
        else:
            low = middle + 1
    return low - 1


@njit(**_INLINE)
def interpolate(x, xs, ys, n):
    """Linear interpolation on a table's first ``n`` rows, held at its ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[n - 1]:
        return ys[n - 1]
    i = _interval(x, xs, n)
    return ys[i] + (x - xs[i]) / (xs[i + 1] - xs[i]) * (ys[i + 1] - ys[i])


@njit(**_INLINE)
def locate(x, xs):
    """The interval of the sorted table ``xs`` that ``x`` lies in and its weight there, held at the ends."""
    n = xs.shape[0]
    if x <= xs[0]:
        return 0, 0.0
    if x >= xs[n - 1]:
        return n - 2, 1.0
    i = _interval(x, xs, n)
    return i, (x - xs[i]) / (xs[i + 1] - xs[i])


@njit(**_INLINE)
def density(z, p):
    """Air density at altitude ``z`` (m), kg/m^3: the run's constant, or the standard atmosphere."""
    return standard_density(z) if math.isnan(p[DENSITY]) else p[DENSITY]


@njit(**_INLINE)
def wind(t, z, p, profile):
    """The wind at time ``t`` (s) and altitude ``z`` (m): east, north, up, m/s."""
    we, wn, wu = p[WIND], p[WIND + 1], p[WIND + 2]
    rows = profile.shape[1]
    if rows > 0:
        we = interpolate(z, profile[0], profile[1], rows)
        wn = interpolate(z, profile[0], profile[2], rows)
    start, duration = p[GUST], p[GUST + 1]
    if not math.isnan(start) and start <= t <= start + duration:
        shape = 0.5 * (1 - math.cos(2 * math.pi * (t - start) / duration))  # 1-cosine gust
        we, wn, wu = we + shape * p[GUST + 2], wn + shape * p[GUST + 3], wu + shape * p[GUST + 4]
    return we, wn, wu


# --- the capsule ---------------------------------------------------------------------------------


@njit(**_INLINE)
def rotation(qw, qx, qy, qz):
    """The rotation body -> E of a unit quaternion: its nine components, row by row."""
    return (
        1 - 2 * (qy * qy + qz * qz),
        2 * (qx * qy - qw * qz),
        2 * (qx * qz + qw * qy),
        2 * (qx * qy + qw * qz),
        1 - 2 * (qx * qx + qz * qz),
        2 * (qy * qz - qw * qx),
        2 * (qx * qz - qw * qy),
        2 * (qy * qz + qw * qx),
        1 - 2 * (qx * qx + qy * qy),
    )


@njit(**_INLINE)
def capsule(t, s, p, aoa, aero, profile, R):
    """The capsule's airspeed in B (3), |airspeed|, dynamic pressure, total angle of attack (rad), q S l,
    and its own aero force in B (3) and moment about the CG (3)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    rho = density(s[2], p)
    we, wn, wu = wind(t, s[2], p, profile)
    ae, an, au = s[3] - we, s[4] - wn, s[5] - wu
    ux = r00 * ae + r10 * an + r20 * au
    uy = r01 * ae + r11 * an + r21 * au
    uz = r02 * ae + r12 * an + r22 * au
    speed = math.sqrt(ux * ux + uy * uy + uz * uz) + 1e-12
    qbar = 0.5 * rho * speed * speed
    alpha = math.acos(min(max(-ux / speed, -1.0), 1.0))
    cross = math.sqrt(uy * uy + uz * uz) + 1e-12
    ey, ez = uy / cross, uz / cross  # crossflow direction in B
    i, w = locate(alpha * DEG, aoa)
    ca = (aero[0, i] + w * (aero[0, i + 1] - aero[0, i])) * p[FACTORS]
    cn = (aero[1, i] + w * (aero[1, i + 1] - aero[1, i])) * p[FACTORS + 1]
    cm = (aero[2, i] + w * (aero[2, i + 1] - aero[2, i])) * p[FACTORS + 2]
    cmq = (aero[3, i] + w * (aero[3, i + 1] - aero[3, i])) * p[FACTORS + 3]
    qs = qbar * p[AREA]
    qsl = qs * p[LENGTH]
    # axial along +x_B (the flow meets the heat shield), normal against the crossflow
    fx, fy, fz = ca * qs, -cn * qs * ey, -cn * qs * ez
    # about the MRP in the angle-of-attack plane (axis unit(u x -x_B) = (0, -ez, ey)), plus Cm_q; then to the CG
    damp = qsl * p[LENGTH] / (2 * speed) * cmq
    mrx, mry, mrz = p[MRP], p[MRP + 1], p[MRP + 2]
    mx = mry * fz - mrz * fy
    my = -cm * qsl * ez + damp * s[11] + mrz * fx - mrx * fz
    mz = cm * qsl * ey + damp * s[12] + mrx * fy - mry * fx
    return ux, uy, uz, speed, qbar, alpha, qsl, fx, fy, fz, mx, my, mz


# --- the drogues -----------------------------------------------------------------------------------


@njit(**_INLINE)
def rigid_pull(model, p, b, s, ux, uy, uz, speed, qbar, qsl, cds, dx, dy, dz):
    """A drogue of the models without a riser, of drag area ``cds`` (m^2) now: its force on the capsule in B (3), the moment
    it adds about the CG (3), the direction it is reported at (3) and its canopy's axis (3).

    ``legacy``: along -(attach-point airspeed) (``dx, dy, dz``) at the attach point; ``cg_aligned``: along the
    CG's airspeed at the attach point; ``equivalent``: the drag at the CG and the moments of equations 4 and 12
    on the angle between the attach-point line and the airflow."""
    rx, ry, rz = p[b + ATTACH], p[b + ATTACH + 1], p[b + ATTACH + 2]
    wake = p[b + WAKE]
    f = wake * qbar * cds
    if model == EQUIVALENT:
        wx, wy, wz = s[10], s[11], s[12]
        arm = p[b + ARM]
        cm_alpha = -cds * arm * wake / (p[AREA] * p[LENGTH])  # equation 4
        cm_q = -2 * cds * arm * arm * wake / (p[AREA] * p[LENGTH] * p[LENGTH])  # equation 12
        ax = ry * uz - rz * uy
        ay = rz * ux - rx * uz
        az = rx * uy - ry * ux
        sine = math.sqrt(ax * ax + ay * ay + az * az) + 1e-15
        cosine = -(rx * ux + ry * uy + rz * uz)
        k_static = qsl * cm_alpha * math.sin(math.atan2(sine, cosine)) / sine
        # damping about the axes normal to the attach-point line (the line equation 5's lever arm turns about)
        k_damp = qsl * p[LENGTH] / (2 * speed) * cm_q
        along = (wx * rx + wy * ry + wz * rz) / (arm * arm)
        mx = k_static * ax + k_damp * (wx - along * rx)
        my = k_static * ay + k_damp * (wy - along * ry)
        mz = k_static * az + k_damp * (wz - along * rz)
        return -f * ux / speed, -f * uy / speed, -f * uz / speed, mx, my, mz, dx, dy, dz, dx, dy, dz
    if model == CG_ALIGNED:
        dx, dy, dz = -ux / speed, -uy / speed, -uz / speed
        cfx, cfy, cfz = -f * ux / speed, -f * uy / speed, -f * uz / speed
    else:
        cfx, cfy, cfz = f * dx, f * dy, f * dz
    return cfx, cfy, cfz, ry * cfz - rz * cfy, rz * cfx - rx * cfz, rx * cfy - ry * cfx, dx, dy, dz, dx, dy, dz


@njit(**_INLINE)
def riser_pull(t, s, ds, j, p, b, profile, R, cds, rest, dx, dy, dz):
    """The two-body drogue whose state starts at ``s[j]``: the elastic riser's tension on the capsule in B (3),
    turned a fraction toward the legacy direction (``dx, dy, dz``), the moment it adds (3), the riser's direction
    in B (3), the tension (N), the riser's length (m) and the canopy's axis (3, along its own airflow); writes
    the drogue's own derivative (its drag, the riser, its weight) to ``ds[j:j + 6]``."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    rx, ry, rz = p[b + ATTACH], p[b + ATTACH + 1], p[b + ATTACH + 2]
    wx, wy, wz = s[10], s[11], s[12]
    # attach point and its velocity in E
    ae_x = s[0] + r00 * rx + r01 * ry + r02 * rz
    ae_y = s[1] + r10 * rx + r11 * ry + r12 * rz
    ae_z = s[2] + r20 * rx + r21 * ry + r22 * rz
    wrx, wry, wrz = wy * rz - wz * ry, wz * rx - wx * rz, wx * ry - wy * rx
    av_x = s[3] + r00 * wrx + r01 * wry + r02 * wrz
    av_y = s[4] + r10 * wrx + r11 * wry + r12 * wrz
    av_z = s[5] + r20 * wrx + r21 * wry + r22 * wrz
    lx, ly, lz = s[j] - ae_x, s[j + 1] - ae_y, s[j + 2] - ae_z
    length = math.sqrt(lx * lx + ly * ly + lz * lz) + 1e-12
    nx, ny, nz = lx / length, ly / length, lz / length
    dvx, dvy, dvz = s[j + 3], s[j + 4], s[j + 5]
    rate = (dvx - av_x) * nx + (dvy - av_y) * ny + (dvz - av_z) * nz
    stretch = length - rest
    tension = max(p[b + STIFFNESS] * stretch + p[b + DAMPING] * rate, 0.0) if stretch > 0 else 0.0
    tex, tey, tez = tension * nx, tension * ny, tension * nz
    cfx = r00 * tex + r10 * tey + r20 * tez
    cfy = r01 * tex + r11 * tey + r21 * tez
    cfz = r02 * tex + r12 * tey + r22 * tez
    # the legacy alignment (the paper's remedy): the pull on the capsule turned by a fraction of the way from the
    # riser toward -(attach-point airspeed), the Apollo premise; the drogue still feels the riser
    align = p[b + ALIGN]
    bx = (1 - align) * cfx + align * tension * dx
    by = (1 - align) * cfy + align * tension * dy
    bz = (1 - align) * cfz + align * tension * dz
    turned = tension / (math.sqrt(bx * bx + by * by + bz * bz) + 1e-12)
    cfx, cfy, cfz = bx * turned, by * turned, bz * turned
    # the drogue: its drag on its own airspeed, the riser, its weight; the air it carries with it
    rho = density(s[j + 2], p)
    de, dn, du = wind(t, s[j + 2], p, profile)
    sx, sy, sz = dvx - de, dvy - dn, dvz - du
    vd = math.sqrt(sx * sx + sy * sy + sz * sz) + 1e-12
    drag = p[b + WAKE] * 0.5 * rho * vd * cds
    mass = p[b + CANOPY_MASS]
    effective_mass = mass + rho * p[b + AIR_VOLUME] * (1 + p[b + ADDED_MASS])
    ds[j], ds[j + 1], ds[j + 2] = dvx, dvy, dvz
    ds[j + 3] = (-drag * sx - tex) / effective_mass
    ds[j + 4] = (-drag * sy - tey) / effective_mass
    ds[j + 5] = (-drag * sz - tez - mass * p[GRAVITY]) / effective_mass
    return (
        cfx,
        cfy,
        cfz,
        ry * cfz - rz * cfy,
        rz * cfx - rx * cfz,
        rx * cfy - ry * cfx,
        r00 * nx + r10 * ny + r20 * nz,
        r01 * nx + r11 * ny + r21 * nz,
        r02 * nx + r12 * ny + r22 * nz,
        tension,
        length,
        -(r00 * sx + r10 * sy + r20 * sz) / vd,
        -(r01 * sx + r11 * sy + r21 * sz) / vd,
        -(r02 * sx + r12 * sy + r22 * sz) / vd,
    )


# --- the equations of motion ---------------------------------------------------------------------


@njit(**_INLINE)
def rhs(t, s, ds, obs, p, model, chutes, aoa, aero, profile, schedule, schedule_length, rest):
    """The derivative of the state ``s`` at time ``t`` into ``ds``, and what is observed there into ``obs``:
    total angle of attack (rad), dynamic pressure (Pa), airspeed (m/s), then per chute its direction in B (3),
    force on the capsule in B (3, N), riser tension (N), riser length (m) and canopy axis in B (3)."""
    qw, qx, qy, qz, wx, wy, wz = s[6], s[7], s[8], s[9], s[10], s[11], s[12]
    R = rotation(qw, qx, qy, qz)
    ux, uy, uz, speed, qbar, alpha, qsl, fx, fy, fz, mx, my, mz = capsule(t, s, p, aoa, aero, profile, R)
    obs[0], obs[1], obs[2] = alpha, qbar, speed
    for c in range(chutes):
        b = CHUTES + c * CHUTE_COLUMNS
        cds = p[b + CDS]
        if schedule_length[c] > 0:
            cds *= interpolate(t, schedule[c, 0], schedule[c, 1], schedule_length[c])
        # the airspeed of the attach point in B, u + omega x r: the legacy drogue direction is against it
        rx, ry, rz = p[b + ATTACH], p[b + ATTACH + 1], p[b + ATTACH + 2]
        vax, vay, vaz = ux + wy * rz - wz * ry, uy + wz * rx - wx * rz, uz + wx * ry - wy * rx
        va = math.sqrt(vax * vax + vay * vay + vaz * vaz) + 1e-12
        dx, dy, dz = -vax / va, -vay / va, -vaz / va
        o = 3 + c * CHUTE_OBSERVED
        if model == TWO_BODY:
            j = BASE_STATE + DROGUE_STATE * c
            pull = riser_pull(t, s, ds, j, p, b, profile, R, cds, rest[c], dx, dy, dz)
            cfx, cfy, cfz, dmx, dmy, dmz, ox, oy, oz, tension, length, ax, ay, az = pull
        else:
            pull = rigid_pull(model, p, b, s, ux, uy, uz, speed, qbar, qsl, cds, dx, dy, dz)
            cfx, cfy, cfz, dmx, dmy, dmz, ox, oy, oz, ax, ay, az = pull
            tension, length = 0.0, p[b + TRAIL]
        fx, fy, fz, mx, my, mz = fx + cfx, fy + cfy, fz + cfz, mx + dmx, my + dmy, mz + dmz
        obs[o], obs[o + 1], obs[o + 2], obs[o + 3], obs[o + 4], obs[o + 5] = ox, oy, oz, cfx, cfy, cfz
        obs[o + 6], obs[o + 7], obs[o + 8], obs[o + 9], obs[o + 10] = tension, length, ax, ay, az
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    m = p[MASS]
    ds[0], ds[1], ds[2] = s[3], s[4], s[5]
    ds[3] = (r00 * fx + r01 * fy + r02 * fz) / m
    ds[4] = (r10 * fx + r11 * fy + r12 * fz) / m
    ds[5] = (r20 * fx + r21 * fy + r22 * fz) / m - p[GRAVITY]
    ds[6] = -0.5 * (qx * wx + qy * wy + qz * wz)
    ds[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    ds[8] = 0.5 * (qw * wy + qz * wx - qx * wz)
    ds[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    ixx, iyy, izz = p[INERTIA], p[INERTIA + 1], p[INERTIA + 2]
    ds[10] = (mx - (izz - iyy) * wy * wz) / ixx
    ds[11] = (my - (ixx - izz) * wz * wx) / iyy
    ds[12] = (mz - (iyy - ixx) * wx * wy) / izz


# --- the start -------------------------------------------------------------------------------------


@njit(**_INLINE)
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(**_INLINE)
def _unit(a0, a1, a2):
    n = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    return a0 / n, a1 / n, a2 / n


@njit(**_JIT)
def initial_attitude(air_e, drogue_pitch_deg, drogue_yaw_deg, roll_deg):
    """The quaternion (w, x, y, z), body -> E, that puts the airflow where the legacy drogues point.

    The direction -``air_e`` (the airspeed in E, m/s) is seen in B at (``drogue_pitch_deg``,
    ``drogue_yaw_deg``) (the drogue-angle convention); ``roll_deg`` turns the body about it, from the
    orientation whose y_B lies in the horizontal plane."""
    phi, xi = math.radians(drogue_pitch_deg), math.radians(drogue_yaw_deg)
    db = _unit(math.cos(phi) * math.cos(xi), math.cos(phi) * math.sin(xi), math.sin(phi) * math.cos(xi))
    de = _unit(-air_e[0], -air_e[1], -air_e[2])
    ab = _unit(-db[1] * db[0], 1.0 - db[1] * db[1], -db[1] * db[2])
    bb = _cross(db[0], db[1], db[2], ab[0], ab[1], ab[2])
    ae = _cross(0.0, 0.0, 1.0, de[0], de[1], de[2])
    if math.sqrt(ae[0] * ae[0] + ae[1] * ae[1] + ae[2] * ae[2]) < 1e-9:  # flow straight up or down
        ae = (-de[1] * de[0], 1.0 - de[1] * de[1], -de[1] * de[2])
    ae = _unit(ae[0], ae[1], ae[2])
    roll = math.radians(roll_deg)
    turned = _cross(de[0], de[1], de[2], ae[0], ae[1], ae[2])
    ae = (
        math.cos(roll) * ae[0] + math.sin(roll) * turned[0],
        math.cos(roll) * ae[1] + math.sin(roll) * turned[1],
        math.cos(roll) * ae[2] + math.sin(roll) * turned[2],
    )
    be = _cross(de[0], de[1], de[2], ae[0], ae[1], ae[2])
    M = np.empty((3, 3))
    for i in range(3):
        for k in range(3):
            M[i, k] = de[i] * db[k] + ae[i] * ab[k] + be[i] * bb[k]
    w = math.sqrt(max(0.0, 1 + M[0, 0] + M[1, 1] + M[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + M[0, 0] - M[1, 1] - M[2, 2])) / 2, M[2, 1] - M[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - M[0, 0] + M[1, 1] - M[2, 2])) / 2, M[0, 2] - M[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - M[0, 0] - M[1, 1] + M[2, 2])) / 2, M[1, 0] - M[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


@njit(**_JIT)
def initial_state(p, model, chutes, profile, schedule, schedule_length, s, rest):
    """The state at t = 0 into ``s``, and for ``two_body`` each riser's unstretched length into ``rest`` (m): the
    length the initial drag stretches to the trailing distance. Returns (status, value): ``RISER_TOO_SOFT`` and the
    chute where the drag would stretch a riser by more than its own length."""
    air = np.empty(3)
    we, wn, wu = p[WIND], p[WIND + 1], p[WIND + 2]
    if profile.shape[1] > 0:
        we = interpolate(p[ALTITUDE], profile[0], profile[1], profile.shape[1])
        wn = interpolate(p[ALTITUDE], profile[0], profile[2], profile.shape[1])
    air[0], air[1], air[2] = p[VELOCITY] - we, p[VELOCITY + 1] - wn, p[VELOCITY + 2] - wu
    q = initial_attitude(air, p[ATTITUDE], p[ATTITUDE + 1], p[ATTITUDE + 2])
    s[0], s[1], s[2] = 0.0, 0.0, p[ALTITUDE]
    for i in range(3):
        s[3 + i] = p[VELOCITY + i]
        s[10 + i] = p[RATES + i]
    for i in range(4):
        s[6 + i] = q[i]
    if model != TWO_BODY:
        return FLOWN, 0.0
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation(q[0], q[1], q[2], q[3])
    rho = standard_density(p[ALTITUDE]) if math.isnan(p[DENSITY]) else p[DENSITY]
    qbar = 0.5 * rho * (air[0] * air[0] + air[1] * air[1] + air[2] * air[2])
    for c in range(chutes):
        b = CHUTES + c * CHUTE_COLUMNS
        rx, ry, rz = p[b + ATTACH], p[b + ATTACH + 1], p[b + ATTACH + 2]
        wr = _cross(p[RATES], p[RATES + 1], p[RATES + 2], rx, ry, rz)
        attach = (r00 * rx + r01 * ry + r02 * rz, r10 * rx + r11 * ry + r12 * rz, p[ALTITUDE] + r20 * rx + r21 * ry + r22 * rz)
        v_attach = (
            p[VELOCITY] + r00 * wr[0] + r01 * wr[1] + r02 * wr[2],
            p[VELOCITY + 1] + r10 * wr[0] + r11 * wr[1] + r12 * wr[2],
            p[VELOCITY + 2] + r20 * wr[0] + r21 * wr[1] + r22 * wr[2],
        )
        d = _unit(v_attach[0] - we, v_attach[1] - wn, v_attach[2] - wu)
        j = BASE_STATE + DROGUE_STATE * c
        for i in range(3):
            s[j + i] = attach[i] - p[b + TRAIL] * d[i]
            s[j + 3 + i] = v_attach[i]
        fraction = 1.0
        if schedule_length[c] > 0:
            fraction = interpolate(0.0, schedule[c, 0], schedule[c, 1], schedule_length[c])
        rest[c] = p[b + TRAIL] - p[b + WAKE] * p[b + CDS] * fraction * qbar / p[b + STIFFNESS]
        if rest[c] <= 0:
            return RISER_TOO_SOFT, float(c)
    return FLOWN, 0.0


# --- one run ---------------------------------------------------------------------------------------


@njit(**_INLINE)
def _check(s):
    """After a step: FLOWN, or the check the state fails and the value that fails it."""
    for v in s:
        if not math.isfinite(v):
            return NOT_FINITE, 0.0
    norm = math.sqrt(s[6] ** 2 + s[7] ** 2 + s[8] ** 2 + s[9] ** 2)
    if abs(norm - 1) > 0.1:
        return QUATERNION, norm
    rate = math.sqrt(s[10] ** 2 + s[11] ** 2 + s[12] ** 2)
    if rate > MAX_RATE_RAD_S:
        return RATE, rate
    if s[2] <= 0:
        return GROUND, s[2]
    return FLOWN, norm


@njit(**_JIT)
def fly_one(p, model, chutes, aoa, aero, profile, schedule, schedule_length, steps, h, states, observed, s, trial, k, scratch, rest):
    """Fixed-step RK4 from the start: the state and the observables at every step into ``states`` (steps + 1, S)
    and ``observed`` (steps + 1, O); ``s``, ``trial`` (S,), ``k`` (4, S), ``scratch`` (O,) and ``rest`` (C,) are
    its work arrays. Returns (status, step, value, stored): the status, the step that failed (0: the start), the
    failing value, and how many steps were stored."""
    ns = states.shape[1]
    status, value = initial_state(p, model, chutes, profile, schedule, schedule_length, s, rest)
    if status != FLOWN:
        return status, 0, value, 0
    t = 0.0
    n, stage = 0, 0
    while True:  # RK4's four stages as one loop: the equations are compiled in once, not four times
        if stage == 0:
            dt, seen = 0.0, observed[n]
            trial[:] = s
        else:
            dt, seen = (h / 2 if stage < 3 else h), scratch
            for i in range(ns):
                trial[i] = s[i] + dt * k[stage - 1, i]
        rhs(t + dt, trial, k[stage], seen, p, model, chutes, aoa, aero, profile, schedule, schedule_length, rest)
        if stage == 0:
            states[n] = s
            if n == steps:
                break
        if stage < 3:
            stage += 1
            continue
        for i in range(ns):
            s[i] = s[i] + h / 6 * (k[0, i] + 2 * k[1, i] + 2 * k[2, i] + k[3, i])
        n, stage = n + 1, 0
        t = n * h
        status, value = _check(s)
        if status != FLOWN:
            return status, n, value, n
        for i in range(6, 10):
            s[i] = s[i] / value
    return FLOWN, 0, 0.0, steps + 1


# --- the outputs at the steps, then on the output grid ---------------------------------------------


@njit(**_JIT)
def fields_at_steps(states, observed, stored, chutes, two_body, out):
    """The output rows (:func:`drogue.simulate.batch.output_fields`, in this order) at the first ``stored`` steps into ``out``
    (steps + 1, F): angles in degrees, the drogue angles in the tracker's convention."""
    C = chutes
    for k in range(stored):
        s, o, row = states[k], observed[k], out[k]
        ex, ey, ez = 0.0, 0.0, 0.0
        for c in range(C):
            b = 3 + c * CHUTE_OBSERVED
            dx, dy, dz = o[b], o[b + 1], o[b + 2]
            row[c] = math.atan2(dz, dx) * DEG
            row[C + c] = math.atan2(dy, dx) * DEG
            ux, uy, uz = _unit(dx, dy, dz)
            ex, ey, ez = ex + ux / C, ey + uy / C, ez + uz / C
            r = 2 * C + 18 + 3 * c  # force
            row[r], row[r + 1], row[r + 2] = o[b + 3], o[b + 4], o[b + 5]
            row[5 * C + 18 + c] = o[b + 6] if two_body else math.nan
            row[6 * C + 18 + c] = o[b + 7]
            r = 7 * C + 18 + 3 * c  # canopy axis
            row[r], row[r + 1], row[r + 2] = o[b + 8], o[b + 9], o[b + 10]
        ex, ey, ez = _unit(ex, ey, ez)
        row[2 * C] = math.atan2(ez, ex) * DEG
        row[2 * C + 1] = math.atan2(ey, ex) * DEG
        row[2 * C + 2] = o[0] * DEG
        r = 2 * C + 3
        for i in range(3):
            row[r + i] = s[10 + i] * DEG  # body rates
            row[r + 3 + i] = s[i]  # position
            row[r + 6 + i] = s[3 + i]  # velocity
        for i in range(4):
            row[r + 9 + i] = s[6 + i]
        row[r + 13] = o[2]
        row[r + 14] = o[1]


@njit(**_JIT)
def spline_slopes(y, n, h, factor, slopes):
    """The slopes (per s) at the first ``n`` rows of ``y`` (steps + 1, F), values ``h`` s apart, of each column's
    cubic spline with not-a-knot ends (scipy's ``CubicSpline`` default), into ``slopes`` (steps + 1, F); the
    columns side by side, so that the recurrence runs on all of them at once. ``factor`` holds the tridiagonal
    system's forward-sweep factors for ``n`` (:func:`spline_factors`)."""
    F = y.shape[1]
    if n == 2:
        for f in range(F):
            slopes[0, f] = slopes[1, f] = (y[1, f] - y[0, f]) / h
        return
    if n == 3:  # the parabola through the three
        for f in range(F):
            slopes[0, f] = (-3 * y[0, f] + 4 * y[1, f] - y[2, f]) / (2 * h)
            slopes[1, f] = (y[2, f] - y[0, f]) / (2 * h)
            slopes[2, f] = (y[0, f] - 4 * y[1, f] + 3 * y[2, f]) / (2 * h)
        return
    # rows, in units of h: [1 2 | (5 m0 + m1) / 2], [1 4 1 | 3 (m(i-1) + m(i))], [2 1 | (m(n-3) + 5 m(n-2)) / 2]
    for f in range(F):
        slopes[0, f] = (5 * (y[1, f] - y[0, f]) + (y[2, f] - y[1, f])) / (2 * h)
    for i in range(1, n - 1):
        for f in range(F):
            slopes[i, f] = (3 * (y[i + 1, f] - y[i - 1, f]) / h - slopes[i - 1, f]) * factor[1, i]
    for f in range(F):
        d = ((y[n - 2, f] - y[n - 3, f]) + 5 * (y[n - 1, f] - y[n - 2, f])) / (2 * h)
        slopes[n - 1, f] = (d - 2 * slopes[n - 2, f]) * factor[1, n - 1]
    for i in range(n - 2, -1, -1):
        for f in range(F):
            slopes[i, f] = slopes[i, f] - factor[0, i] * slopes[i + 1, f]


@njit(**_JIT)
def spline_factors(n, factor):
    """The forward-sweep factors of :func:`spline_slopes`'s system for ``n`` values: ``factor[0]`` the reduced
    upper diagonal, ``factor[1]`` the inverse pivots."""
    factor[0, 0], factor[1, 0] = 2.0, 1.0
    for i in range(1, n - 1):
        factor[1, i] = 1.0 / (4.0 - factor[0, i - 1])
        factor[0, i] = factor[1, i]
    factor[1, n - 1] = 1.0 / (1.0 - 2.0 * factor[0, n - 2])
    factor[0, n - 1] = 0.0


@njit(**_JIT)
def resample(values, stored, h, interval, basis, sample_s, factor, slopes, out):
    """Each column of ``values`` (steps + 1, F), known at its first ``stored`` steps, on the output samples
    (``sample_s``, s) into the rows of ``out`` (F, T) by its cubic spline: NaN past the last stored step."""
    last_s = (stored - 1) * h
    if stored >= 4:
        spline_factors(stored, factor)
    if stored >= 2:
        spline_slopes(values, stored, h, factor, slopes)
    F = values.shape[1]
    for f in range(F):  # row by row: the writes run along each output row
        for g in range(sample_s.shape[0]):
            i = interval[g]
            if i <= stored - 2:
                out[f, g] = basis[g, 0] * values[i, f] + basis[g, 1] * slopes[i, f] + basis[g, 2] * values[i + 1, f] + basis[g, 3] * slopes[i + 1, f]
            elif abs(sample_s[g] - last_s) <= 1e-9 * h:
                out[f, g] = values[stored - 1, f]
            else:
                out[f, g] = math.nan


@njit(**_JIT)
def unit_rows(out, groups):
    """The rows of each group (first row, count) of ``out`` (R, T) made a unit vector at every sample: the
    quaternion and the canopy axes (the spline of unit vectors is not quite one)."""
    for g in range(out.shape[1]):
        for group in range(groups.shape[0]):
            first, count = groups[group, 0], groups[group, 1]
            n = 0.0
            for i in range(count):
                n += out[first + i, g] ** 2
            n = math.sqrt(n)
            for i in range(count):
                out[first + i, g] /= n


@njit(**_JIT)
def fly_runs(first, last, parameters, model, chutes, tables, steps, h, resampled, interval, basis, sample_s, rows, groups, out, result):
    """Runs ``first`` .. ``last`` of a batch: for each, the output rows ``rows`` (of :func:`output_fields`) on the
    output grid into ``out[run]`` (R, T), the row groups ``groups`` (first, count) of ``out`` made unit vectors,
    and (status, step, value) into ``result[run]``. ``tables`` is (aoa, aero, profile, schedule, schedule_length)."""
    aoa, aero, profile, schedule, schedule_length = tables
    ns = BASE_STATE + (DROGUE_STATE * chutes if model == TWO_BODY else 0)
    no = 3 + CHUTE_OBSERVED * chutes
    states, observed = np.empty((steps + 1, ns)), np.empty((steps + 1, no))
    s, trial, k, scratch, rest = np.empty(ns), np.empty(ns), np.empty((4, ns)), np.empty(no), np.zeros(chutes)
    R = rows.shape[0]
    at_steps, picked, slopes = np.empty((steps + 1, 18 + 10 * chutes)), np.empty((steps + 1, R)), np.empty((steps + 1, R))
    factor = np.empty((2, steps + 1))
    for run in range(first, last):
        work = (states, observed, s, trial, k, scratch, rest)
        status, step, value, stored = fly_one(
            parameters[run], model, chutes, aoa, aero[run], profile[run], schedule[run], schedule_length, steps, h, *work
        )
        result[run, 0], result[run, 1], result[run, 2] = status, step, value
        if stored == 0:
            out[run] = math.nan
            continue
        fields_at_steps(states, observed, stored, chutes, model == TWO_BODY, at_steps)
        for i in range(stored):
            for j in range(R):
                picked[i, j] = at_steps[i, rows[j]]
        if resampled:
            resample(picked, stored, h, interval, basis, sample_s, factor, slopes, out[run])
            unit_rows(out[run], groups)
        else:
            out[run, :, :stored] = picked[:stored].T
            out[run, :, stored:] = math.nan

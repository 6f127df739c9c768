"""Compiled (numba) kernel of the pin/hole/face penalty contact of robot/contact.py.

The physics (contact points, half-plane penetrations, force law) is documented in
robot/contact.py; this module evaluates exactly that model with plain loops over the pins and
rim points, on scalars, allocating nothing: per pin i, in the movable face frame, the tip centre
and the centres on the pin axis at the chamfer end, the mouth level and the chamfer-bottom
level; the six contact points (pin vertices tip far, tip near, chamfer-end far, tip lowest,
tested in the hole's (radial, depth) profile; hole edges mouth and chamfer bottom, tested in the
pin's (q, s) profile); each point's penetration as the min over its profile's three half-planes
and the force on the movable (normal force max(0, k pen - c pen') along that half-plane's
normal, plus regularised Coulomb friction) where the penetration is > 0. The rim points press
the fixed face plane. Resultants are summed in movable axes and rotated to world axes at the
end. In approach (every pin's lowest tip point in front of the movable face, no rim point
touching) only the rim and the tip heights are evaluated.

Constants (built once per ContactModel by :func:`pack_constants`), one read-only float64
array ``consts`` = [par (N_PAR,), table (2 n + n_rim, 3) raveled]:
    par: radii and lengths of the pin and hole profiles [m], k and c of a pin point and of a
        rim point [N/m, N*s/m], friction [-], slip_velocity^2 [m^2/s^2], then the two convex
        meridian profiles as three half-planes g = off - (r nr + t nt) > 0 (inside) each, rows
        (off, nr, nt): the movable body near a hole (face, wall, chamfer; r from the hole axis,
        t depth along -Y) and the pin (nose, cylinder, cone; r from the pin axis, t from the tip
        centre toward the base).
    table: pin base centres (fixed face frame), hole centres, rim points (movable face frame).

Outputs, written by :func:`contact_kernel` into fresh buffers owned by the caller:
    out: float64 (N_FIXED_OUT + 5 n,): force (3), torque about the face centre (3),
        face_force (3), all world axes, ON the movable segment; insertion_depth (n);
        pin_lateral_force (n); pin_forces (n x 3, world).
    engaged: bool (n,).
    returns (status, face_gap, max_contact_force, elastic_energy); status 0: approach,
        1: no active contact point (forces exactly 0), 2: in contact.

:func:`check_inputs` is the checked path's finiteness / orthonormality test.

Agrees with the numpy reference ``robot.contact._evaluate_numpy`` to rounding
(tests/robot/test_contact_kernel.py).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from numba import njit

# par layout (see pack_constants)
_RT, _RP, _LC, _RM, _RH, _CH, _PROT = range(7)  # tip, pin, mouth, hole radii; lengths [m]
_K_PIN, _C_PIN, _K_RIM, _C_RIM, _MU, _SLIP2 = range(7, 13)  # [N/m], [N*s/m], [-], [m^2/s^2]
_BODY_PLANES = 13  # 3 x (off, nr, nt): movable body near a hole (face, wall, chamfer)
_PIN_PLANES = 22  # 3 x (off, nr, nt): pin (nose, cylinder, cone)
N_PAR = 31
N_FIXED_OUT = 9  # force, torque, face_force


def pack_constants(geometry, params, body_planes, pin_planes, pin_bases, holes, rim):
    """[par, table.ravel()], read-only, for :func:`contact_kernel`; planes (3, 3) rows
    (off, nr, nt)."""
    g, p = geometry, params
    nf = p.n_face_points
    par = np.empty(N_PAR)
    par[:_K_PIN] = (
        g.pin_tip_radius,
        g.pin_radius,
        g.pin_chamfer_length,
        g.hole_mouth_radius,
        g.hole_radius,
        g.hole_chamfer_depth,
        g.pin_protrusion,
    )
    par[_K_PIN:_BODY_PLANES] = (
        p.pin_stiffness,
        p.pin_damping,
        p.face_stiffness / nf,
        p.face_damping / nf,
        p.friction,
        p.slip_velocity**2,
    )
    par[_BODY_PLANES:_PIN_PLANES] = np.asarray(body_planes, dtype=float).ravel()
    par[_PIN_PLANES:] = np.asarray(pin_planes, dtype=float).ravel()
    table = np.concatenate([pin_bases, holes, rim]).astype(float).ravel()
    consts = np.concatenate([par, table])
    consts.flags.writeable = False
    return consts


def _jit(fn):
    """numba njit with an on-disk cache; without a writable cache location, no cache."""
    try:
        return njit(cache=True, fastmath=False, nogil=True)(fn)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        warnings.warn(f"contact kernel not cached ({exc}); it compiles on every run", stacklevel=2)
        return njit(cache=False, fastmath=False, nogil=True)(fn)


@njit
def _deepest(par, o, r, t):
    """Penetration min_j g_j = off_j - r nr_j - t nt_j over the profile at par[o:o+9] and the
    (nr, nt) of its first minimiser."""
    best = par[o] - r * par[o + 1] - t * par[o + 2]
    j = o
    for q in range(o + 3, o + 9, 3):
        gq = par[q] - r * par[q + 1] - t * par[q + 2]
        if gq < best:
            best, j = gq, q
    return best, par[j + 1], par[j + 2]


@njit
def _radial_unit(cx, cz, hx, hz):
    """Unit offset of an axis point (cx, ., cz) from the hole axis through (hx, ., hz), in
    the face plane, and its length; + 1e-150 X gives a centred point the direction +X."""
    ox = (cx - hx) + 1e-150
    oz = cz - hz
    rho = math.sqrt(ox * ox + oz * oz)
    return ox / rho, oz / rho, rho


@njit
def _normal_to_axis(ux, uz, a0, a1, a2):
    """(ux, 0, uz) made normal to the unit axis a and normalised: |u - (u.a) a|^2 = 1 - ua^2."""
    ua = ux * a0 + uz * a2
    s = math.sqrt(1.0 - ua * ua)
    return (ux - ua * a0) / s, (0.0 - ua * a1) / s, (uz - ua * a2) / s


@njit
def _point_force(px, py, pz, nx, ny, nz, pen, k, c, vm, wm, mu, slip2):
    """Force of one active contact point (pen > 0) at p with normal n, movable axes, and its
    k pen^2: fn = max(0, k pen - c vn), regularised Coulomb friction on v_t."""
    wx, wy, wz = wm
    vx = vm[0] + (pz * wy - py * wz)  # v + w x r
    vy = vm[1] + (px * wz - pz * wx)
    vz = vm[2] + (py * wx - px * wy)
    vn = vx * nx + vy * ny + vz * nz
    kp = k * pen
    fn = max(kp - c * vn, 0.0)  # unilateral: damping never pulls
    tx, ty, tz = vx - vn * nx, vy - vn * ny, vz - vn * nz
    ff = mu / math.sqrt(tx * tx + ty * ty + tz * tz + slip2) * fn
    return fn * nx - ff * tx, fn * ny - ff * ty, fn * nz - ff * tz, kp * pen


@njit
def _rotate_out(out, o, R, fx, fy, fz):
    """out[o:o+3] = R @ f (movable axes to world)."""
    for j in range(3):
        out[o + j] = fx * R[j, 0] + fy * R[j, 1] + fz * R[j, 2]


def _contact_kernel(consts, p, R, v, w, pf, Rf, out, engaged):
    """Contact of the movable face frame (p, R) moving at (v, w) with the fixed face frame
    (pf, Rf), world [m, m/s, rad/s]; fills out and engaged and returns (status, face_gap,
    max_contact_force, elastic_energy), see the module docstring."""
    par, table = consts[:N_PAR], consts[N_PAR:].reshape((-1, 3))  # views
    n = engaged.shape[0]
    nf = table.shape[0] - 2 * n
    rt, rp, lc = par[_RT], par[_RP], par[_LC]
    rm, rh, ch, prot = par[_RM], par[_RH], par[_CH], par[_PROT]
    # S = Rf^T R: rows are the fixed axes in movable coordinates; a = S[1], the pin axis
    s00 = Rf[0, 0] * R[0, 0] + Rf[1, 0] * R[1, 0] + Rf[2, 0] * R[2, 0]
    s01 = Rf[0, 0] * R[0, 1] + Rf[1, 0] * R[1, 1] + Rf[2, 0] * R[2, 1]
    s02 = Rf[0, 0] * R[0, 2] + Rf[1, 0] * R[1, 2] + Rf[2, 0] * R[2, 2]
    a0 = Rf[0, 1] * R[0, 0] + Rf[1, 1] * R[1, 0] + Rf[2, 1] * R[2, 0]
    a1 = Rf[0, 1] * R[0, 1] + Rf[1, 1] * R[1, 1] + Rf[2, 1] * R[2, 1]
    a2 = Rf[0, 1] * R[0, 2] + Rf[1, 1] * R[1, 2] + Rf[2, 1] * R[2, 2]
    s20 = Rf[0, 2] * R[0, 0] + Rf[1, 2] * R[1, 0] + Rf[2, 2] * R[2, 0]
    s21 = Rf[0, 2] * R[0, 1] + Rf[1, 2] * R[1, 1] + Rf[2, 2] * R[2, 1]
    s22 = Rf[0, 2] * R[0, 2] + Rf[1, 2] * R[1, 2] + Rf[2, 2] * R[2, 2]
    d0, d1, d2 = pf[0] - p[0], pf[1] - p[1], pf[2] - p[2]
    tr0 = R[0, 0] * d0 + R[1, 0] * d1 + R[2, 0] * d2  # fixed face origin, movable coordinates
    tr1 = R[0, 1] * d0 + R[1, 1] * d1 + R[2, 1] * d2
    tr2 = R[0, 2] * d0 + R[1, 2] * d1 + R[2, 2] * d2
    q0, q1, q2 = tr0 - prot * a0, tr1 - prot * a1, tr2 - prot * a2  # tip = base @ S + q

    # face seating: rim points against the fixed face plane; approach test
    yf_min, yf_max = math.inf, -math.inf
    for m in range(2 * n, 2 * n + nf):
        y = (table[m, 0] - tr0) * a0 + (table[m, 1] - tr1) * a1 + (table[m, 2] - tr2) * a2
        yf_min, yf_max = min(yf_min, y), max(yf_max, y)
    gap = -yf_min
    approach = yf_max <= 0.0
    tilt_r = rt * math.hypot(a0, a2)  # tip edge's lowest point below its centre
    for i in range(n):
        ty = table[i, 0] * s01 + table[i, 1] * a1 + table[i, 2] * s21 + q1
        if not ty - tilt_r > 0.0:
            approach = False
            break
    if approach:
        out[:] = 0.0
        engaged[:] = False
        return 0, gap, 0.0, 0.0

    # the tip edge's lowest point (toward the movable face) lies along -(Y normal to a)
    dx, dy, dz = a1 * a0, a1 * a1 - 1.0, a1 * a2
    sin_tilt = math.sqrt(dx * dx + dy * dy + dz * dz)
    if sin_tilt > 1e-12:
        dx, dy, dz = dx / sin_tilt, dy / sin_tilt, dz / sin_tilt
    else:
        dx, dy, dz = 0.0, 0.0, 0.0
    vm = (
        R[0, 0] * v[0] + R[1, 0] * v[1] + R[2, 0] * v[2],
        R[0, 1] * v[0] + R[1, 1] * v[1] + R[2, 1] * v[2],
        R[0, 2] * v[0] + R[1, 2] * v[1] + R[2, 2] * v[2],
    )
    wm = (
        R[0, 0] * w[0] + R[1, 0] * w[1] + R[2, 0] * w[2],
        R[0, 1] * w[0] + R[1, 1] * w[1] + R[2, 1] * w[2],
        R[0, 2] * w[0] + R[1, 2] * w[1] + R[2, 2] * w[2],
    )
    k_pin, c_pin, mu, slip2 = par[_K_PIN], par[_C_PIN], par[_MU], par[_SLIP2]
    o_depth, o_lat, o_pins = N_FIXED_OUT, N_FIXED_OUT + n, N_FIXED_OUT + 2 * n
    ftx = fty = ftz = 0.0  # total over the pins
    m01 = m02 = m10 = m12 = m20 = m21 = 0.0  # M_jk = sum r_j f_k
    energy2 = 0.0  # sum k pen^2
    f2_max = 0.0  # largest |resultant|^2 over the contacts
    touching = False
    for i in range(n):
        b0, b1, b2 = table[i, 0], table[i, 1], table[i, 2]
        tx = b0 * s00 + b1 * a0 + b2 * s20 + q0  # tip centre
        ty = b0 * s01 + b1 * a1 + b2 * s21 + q1
        tz = b0 * s02 + b1 * a2 + b2 * s22 + q2
        hx, hy, hz = table[n + i, 0], table[n + i, 1], table[n + i, 2]
        depth = max(-ty, 0.0)
        out[o_depth + i] = depth
        # centres on the pin axis: tip, chamfer end, mouth level, chamfer-bottom level
        ux0, uz0, rho0 = _radial_unit(tx, tz, hx, hz)
        engaged[i] = depth > 0.0 and rho0 < rm
        e0 = _normal_to_axis(ux0, uz0, a0, a1, a2)
        cx1, cy1, cz1 = tx + lc * a0, ty + lc * a1, tz + lc * a2
        ux1, uz1, _ = _radial_unit(cx1, cz1, hx, hz)
        e1 = _normal_to_axis(ux1, uz1, a0, a1, a2)
        lv = (-0.0 - ty) / a1
        ux2, uz2, _ = _radial_unit(tx + lv * a0, tz + lv * a2, hx, hz)
        lv = (-ch - ty) / a1
        ux3, uz3, _ = _radial_unit(tx + lv * a0, tz + lv * a2, hx, hz)
        fpx = fpy = fpz = 0.0
        for kind in range(6):
            if kind < 4:  # pin vertex vs the movable body, hole frame (origin h, axis -Y)
                if kind == 0:
                    x, y, z = tx + rt * e0[0], ty + rt * e0[1], tz + rt * e0[2]
                elif kind == 1:
                    x, y, z = tx - rt * e0[0], ty - rt * e0[1], tz - rt * e0[2]
                elif kind == 2:
                    x, y, z = cx1 + rp * e1[0], cy1 + rp * e1[1], cz1 + rp * e1[2]
                else:
                    x, y, z = tx + rt * dx, ty + rt * dy, tz + rt * dz
                rx, rz = x - hx, z - hz
                t = -(y - hy)
                r = math.sqrt(rx * rx + rz * rz)
                rr = max(r, 1e-12)
                pen, nr, nt = _deepest(par, _BODY_PLANES, r, t)
                # force on the movable = -outward normal of the body
                nx, ny, nz = -nr * (rx / rr), nt, -nr * (rz / rr)
            else:  # hole edge vs the pin, pin frame (origin tip centre, axis a)
                if kind == 4:
                    x, y, z = hx + rm * ux2, hy, hz + rm * uz2
                else:
                    x, y, z = hx + rh * ux3, hy - ch, hz + rh * uz3
                ex, ey, ez = x - tx, y - ty, z - tz
                t = ex * a0 + ey * a1 + ez * a2
                rx, ry, rz = ex - t * a0, ey - t * a1, ez - t * a2
                r = math.sqrt(rx * rx + ry * ry + rz * rz)
                rr = max(r, 1e-12)
                pen, nr, nt = _deepest(par, _PIN_PLANES, r, t)
                if not t < prot:  # edge past the pin base: no pin
                    pen = 0.0
                # force on the movable = +outward normal of the pin
                nx = nr * (rx / rr) + nt * a0
                ny = nr * (ry / rr) + nt * a1
                nz = nr * (rz / rr) + nt * a2
            if pen > 0.0:
                touching = True
                fx, fy, fz, e2 = _point_force(
                    x, y, z, nx, ny, nz, pen, k_pin, c_pin, vm, wm, mu, slip2
                )
                fpx, fpy, fpz = fpx + fx, fpy + fy, fpz + fz
                m01, m02 = m01 + x * fy, m02 + x * fz
                m10, m12 = m10 + y * fx, m12 + y * fz
                m20, m21 = m20 + z * fx, m21 + z * fy
                energy2 += e2
        ftx, fty, ftz = ftx + fpx, fty + fpy, ftz + fpz
        f2_max = max(f2_max, fpx * fpx + fpy * fpy + fpz * fpz)
        out[o_lat + i] = math.hypot(fpx, fpz)  # across the hole axis (movable Y)
        _rotate_out(out, o_pins + 3 * i, R, fpx, fpy, fpz)

    # rim points against the fixed face plane, normal -a
    k_rim, c_rim = par[_K_RIM], par[_C_RIM]
    ffx = ffy = ffz = 0.0
    for m in range(2 * n, 2 * n + nf):
        x, y, z = table[m, 0], table[m, 1], table[m, 2]
        pen = (x - tr0) * a0 + (y - tr1) * a1 + (z - tr2) * a2
        if pen > 0.0:
            touching = True
            fx, fy, fz, e2 = _point_force(
                x, y, z, -a0, -a1, -a2, pen, k_rim, c_rim, vm, wm, mu, slip2
            )
            ffx, ffy, ffz = ffx + fx, ffy + fy, ffz + fz
            m01, m02 = m01 + x * fy, m02 + x * fz
            m10, m12 = m10 + y * fx, m12 + y * fz
            m20, m21 = m20 + z * fx, m21 + z * fy
            energy2 += e2
    f2_max = max(f2_max, ffx * ffx + ffy * ffy + ffz * ffz)
    _rotate_out(out, 0, R, ftx + ffx, fty + ffy, ftz + ffz)
    _rotate_out(out, 3, R, m12 - m21, m20 - m02, m01 - m10)  # torque_i = eps_ijk M_jk
    _rotate_out(out, 6, R, ffx, ffy, ffz)
    if not touching:  # exact zeros, as the reference
        out[:N_FIXED_OUT] = 0.0
        out[o_lat:] = 0.0
        return 1, gap, 0.0, 0.0
    return 2, gap, math.sqrt(f2_max), 0.5 * energy2


@njit
def _sum_3(x):
    return x[0] + x[1] + x[2]


@njit
def _gram_deviation(c0, c1, c2):
    """max |c_i . c_j - delta_ij| over the columns c0, c1, c2 of a 3 x 3 matrix M: the largest
    entry of |M^T M - I|."""
    cols = (c0, c1, c2)
    err = 0.0
    for i in range(3):
        for j in range(3):
            a, b = cols[i], cols[j]
            g = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
            err = max(err, abs(g - (1.0 if i == j else 0.0)))
    return err


@njit
def _column(R, Rf, j):
    """Column j of R^T Rf."""
    return (
        R[0, 0] * Rf[0, j] + R[1, 0] * Rf[1, j] + R[2, 0] * Rf[2, j],
        R[0, 1] * Rf[0, j] + R[1, 1] * Rf[1, j] + R[2, 1] * Rf[2, j],
        R[0, 2] * Rf[0, j] + R[1, 2] * Rf[1, j] + R[2, 2] * Rf[2, j],
    )


def _check_inputs(p, R, v, w, pf, Rf):
    """0 if the inputs pass, 1 if their sum is not finite (a NaN or an inf), 2 if R or
    R^T R_fixed departs from orthonormal by more than 1e-6 (largest entry of |M^T M - I|)."""
    total = _sum_3(p) + _sum_3(v) + _sum_3(w) + _sum_3(pf)
    for i in range(3):
        total += _sum_3(R[i]) + _sum_3(Rf[i])
    if not math.isfinite(total):
        return 1
    err = _gram_deviation(R[:, 0], R[:, 1], R[:, 2])
    err = max(err, _gram_deviation(_column(R, Rf, 0), _column(R, Rf, 1), _column(R, Rf, 2)))
    return 0 if err <= 1e-6 else 2


contact_kernel = _jit(_contact_kernel)
check_inputs = _jit(_check_inputs)

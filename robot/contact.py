"""Penalty contact between the locating pins of the fixed segment and the movable segment.

Model. Both bodies are rigid; interpenetration at a set of contact points is resisted by stiff
linear springs with damping (explicit penalty, evaluated every 1 ms plant substep). Each pin and
each hole is an axisymmetric solid whose meridian profile is convex (pin: tip flat, 30 deg cone,
cylinder; movable body near a hole: face, 45 deg mouth chamfer, hole wall), so two convex
profiles touch vertex-to-edge. Per pin i we test, in the movable face frame:

- four pin vertices against the movable body: the tip edge's points farthest from and nearest
  to the hole axis and its lowest point (toward the movable face, set by the relative tilt; the
  tip centre when untilted), and the point of the chamfer-to-cylinder edge farthest from the
  hole axis. A tip on the face outside the hole gets a pure axial push; a tip edge on the hole
  chamfer slides on it; the chamfer-to-cylinder edge deep in the hole presses the hole wall;
- the hole's mouth edge and the chamfer-bottom edge (each at its point nearest to the pin axis)
  against the pin solid: the mouth edge slides on the pin's conical lead-in (force along the
  cone normal, pushing the hole toward the pin axis and against insertion); the chamfer-bottom
  edge presses the pin cylinder.

Deep in the hole the two wall points (chamfer-bottom edge, pin chamfer edge) bracket the
engaged length, so a tilted pin gets the classic two-point couple. The faces seat via
``n_face_points`` points on the movable face's outer rim against the fixed face plane, so a tilted
face gets a restoring moment. The penetration at each point is a min over half-planes (exact for
the convex profiles, first-order in the small relative tilt); each pin interacts with its own
hole only (valid while misalignment stays below half the pin spacing, ~70 mm), the fixed face is
an unbounded plane and hole bottoms are not modelled (hole_depth > pin_protrusion). Contact
stiffness adds up over active points: an untilted tip flat on the face rests on three points
(3 k_pin), a pin pressed on a hole wall on two (2 k_pin).

Cost: the evaluation is a compiled kernel (numba, robot/contact_kernel.py: plain loops over
the 6 x 6 pin points and the rim, allocating only the result's two fresh arrays). Median per
call on the 2-core box (benchmarks/contact.py, read-only inputs as the plant passes them):
~2.7 us while every pin is still in front of the movable face (approach: only the rim and the
tip heights are tested), ~3.5 us with pins on the lead-ins, in the holes or the faces seated,
against 12 us and 78 us for the vectorised numpy implementation it replaced (kept as
``_evaluate_numpy``, the reference of the tests); ~1 us of it is numba's call dispatch and ~1.5
us building the result. The input validation (also compiled) adds ~2 us; a caller that passes
the plant's own arrays every substep skips it with ``ContactModel.evaluate(..., check=False)``.
The kernel compiles at its first call, not at import: ~3-4 s, plus ~2 s for each further
combination of read-only / writable input arrays; numba caches the machine code in
robot/__pycache__ (~0.3 s to load in a later process; no cache, with a warning, where no
cache directory is writable).

Force at a point with penetration pen > 0 and penetration rate pen' (movable-body velocity):
fn = max(0, k pen + c pen') -- unilateral, damping never pulls -- along the contact normal,
plus regularised Coulomb friction ft = -mu fn v_t / sqrt(|v_t|^2 + v_slip^2).

Output: the wrench the fixed segment exerts ON the movable segment, reduced at the movable face
centre, world axes (the interaction wrench Q_i of the conventions), plus diagnostics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from robot.checks import require_number
from robot.contact_kernel import N_FIXED_OUT, check_inputs, contact_kernel, pack_constants
from robot.errors import RobotError
from robot.segments import SegmentGeometry, hole_centres, pin_base_centres


@dataclass(frozen=True)
class ContactParams:
    """Penalty-contact parameters. SI units.

    Attributes:
        pin_stiffness: stiffness of each pin/hole contact point [N/m]. 5e4 N/m gives 50 N per mm
            of interference, the paper's force range (peaks 48 N and 97 N, Fig. 11); with the
            plant's ~60 kg effective mass omega = 29 rad/s, omega * dt = 0.03 at 1 ms (explicit
            limit 2); even with all 12 wall points pressing (6e5 N/m) omega * dt = 0.11, and
            against the admittance (M_D = 5000 kg, K_P = 8000 N/m) the 5 ms loop sees
            sqrt((K_P + 6e5) / M_D) * 5 ms = 0.055.
        face_stiffness: total stiffness of the seated faces along the axis [N/m], shared by
            the rim points; 2e5 N/m: 20 N of push seats with 0.1 mm of penetration,
            omega * dt = 0.063 at 1 ms for 50 kg.
        damping_ratio: damping ratio of each contact with ``effective_mass`` [-]. Pin points
            get c = 2 zeta sqrt(k_pin m), the face c = 2 zeta sqrt(k_face m) shared by the rim
            points. 0.7: near-critical; c dt / m = 0.53 with 12 pin points active (limit 2).
        effective_mass: mass the damping is tuned for [kg] (platform + 52.68 kg segment).
        friction: Coulomb coefficient [-]; 0.15, lubricated steel pin in a steel bushing.
        slip_velocity: friction regularisation speed [m/s]; below it friction acts as a
            viscous damper c_f = mu fn / v_slip; 1e-3 m/s gives c_f dt / m = 0.6 at fn = 200 N
            (the collision limit) and 50 kg (explicit limit 2).
        n_face_points: number of seating points on the movable face's outer rim.
        seat_tolerance: faces count as seated when the largest gap on the rim is below it [m].
    """

    pin_stiffness: float = 5.0e4
    face_stiffness: float = 2.0e5
    damping_ratio: float = 0.7
    effective_mass: float = 50.0
    friction: float = 0.15
    slip_velocity: float = 1.0e-3
    n_face_points: int = 12
    seat_tolerance: float = 1.0e-4

    def __post_init__(self) -> None:
        for name in ("pin_stiffness", "face_stiffness", "effective_mass", "slip_velocity"):
            require_number(name, getattr(self, name), positive=True, error=RobotError)
        for name in ("damping_ratio", "friction", "seat_tolerance"):
            require_number(name, getattr(self, name), nonnegative=True, error=RobotError)
        if isinstance(self.n_face_points, bool) or not isinstance(self.n_face_points, int):
            raise RobotError("n_face_points must be an int")
        if self.n_face_points < 3:
            raise RobotError("n_face_points must be >= 3 (a plane needs three supports)")

    @property
    def pin_damping(self) -> float:
        """Damping of each pin contact point [N*s/m]."""
        return 2.0 * self.damping_ratio * math.sqrt(self.pin_stiffness * self.effective_mass)

    @property
    def face_damping(self) -> float:
        """Total axial damping of the seated faces [N*s/m]."""
        return 2.0 * self.damping_ratio * math.sqrt(self.face_stiffness * self.effective_mass)


class ContactResult(NamedTuple):
    """Contact wrench ON the movable segment and diagnostics. World axes unless noted.

    force, torque: resultant [N], and moment about the movable face centre [N*m], (3,) each.
    insertion_depth: depth of each pin tip centre below the movable face plane, 0 if not past
        it [m], (n,).
    engaged: pin tip past the face plane and within the hole mouth radius, (n,) bool.
    pin_forces: force each pin/hole pair exerts on the movable segment [N], (n, 3).
    pin_lateral_force: magnitude of that force across the hole axis [N], (n,).
    face_force: seating force on the movable segment [N], (3,).
    max_contact_force: largest resultant over the contacts (each pin/hole pair, the face) [N],
        the "rigid collision" metric; per contact, not per sample point, so it does not depend
        on how finely a contact is sampled.
    face_gap: largest gap between the faces over the rim points [m] (< 0: pressed everywhere).
    faces_seated: face_gap <= seat_tolerance.
    in_contact: any contact point active.
    elastic_energy: sum of k pen^2 / 2 over the contact points [J].
    """

    force: np.ndarray
    torque: np.ndarray
    insertion_depth: np.ndarray
    engaged: np.ndarray
    pin_forces: np.ndarray
    pin_lateral_force: np.ndarray
    face_force: np.ndarray
    max_contact_force: float
    face_gap: float
    faces_seated: bool
    in_contact: bool
    elastic_energy: float

    @property
    def wrench(self) -> np.ndarray:
        """[FX, FY, FZ, TX, TY, TZ] ON the movable segment at its face centre, world [N, N*m]."""
        return np.concatenate([self.force, self.torque])


_N_VERTEX_KINDS = 4  # pin vertices: tip far, tip near, chamfer-end far, tip lowest
_N_PIN_POINTS = _N_VERTEX_KINDS + 2  # + hole edges: mouth, chamfer bottom
_Y = np.array([0.0, 1.0, 0.0])
_ZERO3 = np.zeros(3)
_V3, _M3 = (3,), (3, 3)
_new_result = tuple.__new__  # ContactResult without NamedTuple.__new__'s Python frame


@dataclass(frozen=True)
class ContactModel:
    """Segment geometry + contact parameters, with the constant arrays precomputed: the
    compiled kernel's (``_k``) and the numpy reference's (``_c``).

    In the reference, pin-side contact points are stored kind-major: rows [k * n + i] for kind
    k (tip far, tip near, chamfer-end far, tip lowest: pin vertices tested against the movable
    body; mouth edge, chamfer-bottom edge: hole edges tested against the pin) and pin i, then
    the rim.
    """

    geometry: SegmentGeometry = field(default_factory=SegmentGeometry)
    params: ContactParams = field(default_factory=ContactParams)

    def __post_init__(self) -> None:
        g, p = self.geometry, self.params
        if not isinstance(g, SegmentGeometry) or not isinstance(p, ContactParams):
            raise RobotError("ContactModel needs a SegmentGeometry and ContactParams")
        n, nf = g.n_pins, p.n_face_points
        nv, ne = _N_VERTEX_KINDS * n, 2 * n
        rp, rt, lc = g.pin_radius, g.pin_tip_radius, g.pin_chamfer_length
        rh, rm, ch = g.hole_radius, g.hole_mouth_radius, g.hole_chamfer_depth
        holes = hole_centres(g)
        phi = 2.0 * math.pi * np.arange(nf) / nf
        rim = g.outer_radius * np.stack([np.cos(phi), np.zeros(nf), np.sin(phi)], axis=1)
        # Convex meridian profiles as half-planes g = off - (r * nr + t * nt) > 0 inside, with
        # (nr, nt) the outward unit normal in (radial, axial) coordinates.
        # Movable body near a hole, origin at the hole centre, axial t = depth d (along -Y):
        hl = math.hypot(ch, rm - rh)
        cr, cd = -ch / hl, -(rm - rh) / hl  # chamfer normal: toward the axis and the mouth
        body = np.array([[0.0, 0.0, -1.0], [-rh, -1.0, 0.0], [rm * cr, cr, cd]])  # face,wall,cham
        # Pin, origin at the tip centre, axial s along a (tip -> base):
        pl = math.hypot(lc, rp - rt)
        mq, ms = lc / pl, -(rp - rt) / pl  # cone normal: away from the axis and toward the tip
        pin = np.array([[0.0, 0.0, -1.0], [rp, 1.0, 0.0], [rt * mq, mq, ms]])  # nose, cyl, cone
        planes = np.concatenate([np.repeat(body[None], nv, 0), np.repeat(pin[None], ne, 0)])
        sign = np.concatenate([-np.ones(nv), np.ones(ne)])
        k = np.concatenate([np.full(nv + ne, p.pin_stiffness), np.full(nf, p.face_stiffness / nf)])
        c = np.concatenate([np.full(nv + ne, p.pin_damping), np.full(nf, p.face_damping / nf)])
        consts = {
            "n": n,
            "pin_bases": pin_base_centres(g),
            # centres on each pin axis, rows [tip; chamfer end; mouth level; chamfer-bottom
            # level] x pin: levels along the axis (the last two set per call) and hole rows
            "idx4": np.tile(np.arange(n), 4),
            "level4": np.concatenate([np.zeros(n), np.full(n, lc), np.zeros(ne)]),
            "neg_edge_depth": -np.repeat([0.0, ch], n),
            "holes4": np.tile(holes, (4, 1)),
            "mask_xz": np.tile([1.0, 0.0, 1.0], (4 * n, 1)),
            "eps_x": np.array([1e-150, 0.0, 0.0]),
            # directions: rows [e tip, e chamfer end, tip-edge lowest, u mouth, u bottom]
            "dir_idx": np.concatenate(
                [np.arange(n), np.arange(2 * n), np.full(n, 2 * n), 2 * n + 1 + np.arange(ne)]
            ),
            # hole-edge points: at the hole centre, moved to their depth
            "edge_base": np.tile(holes, (2, 1)) - np.repeat([0.0, ch], n)[:, None] * _Y,
            "radius_col": np.repeat([rt, -rt, rp, rt, rm, rh], n)[:, None],
            # profile frames: pin vertices in their hole's (origin, axis -Y), hole edges in
            # their pin's (tip centre, pin axis; set per call)
            "vertex_origin": np.tile(holes, (_N_VERTEX_KINDS, 1)),
            # axis = vertex_axis + edge_rows * a: -Y for pin vertices, a for hole edges
            "vertex_axis": np.concatenate([np.tile(-_Y, (nv, 1)), np.zeros((ne, 3))]),
            "edge_rows": np.concatenate([np.zeros(nv), np.ones(ne)])[:, None],
            "minus_rim": -np.ones((nf, 1)),
            "off": planes[:, :, 0].copy(),
            "nr": planes[:, :, 1].copy(),
            "nt": planes[:, :, 2].copy(),
            "row3": 3 * np.arange(nv + ne),
            # force on the movable = -outward normal of the body (pin vertices), +outward
            # normal of the pin (hole edges): signed normals, flattened for take()
            "snr_flat": (planes[:, :, 1] * sign[:, None]).ravel(),
            "snt_flat": (planes[:, :, 2] * sign[:, None]).ravel(),
            "axial_max": np.concatenate([np.full(nv, np.inf), np.full(ne, g.pin_protrusion)]),
            "rim": rim,
            # rows: pin i (its six points), face (rim points), total
            "sum_rows": np.vstack(
                [
                    np.concatenate([np.tile(np.eye(n), _N_PIN_POINTS), np.zeros((n, nf))], 1),
                    np.concatenate([np.zeros(nv + ne), np.ones(nf)]),
                    np.ones(nv + ne + nf),
                ]
            ),
            "k": k,
            "c": c,
            "slip2": p.slip_velocity**2,
            "protrusion": g.pin_protrusion,
            "tip_radius": rt,
            "mouth_radius": rm,
        }
        for value in consts.values():
            if isinstance(value, np.ndarray):
                value.flags.writeable = False
        object.__setattr__(self, "_c", consts)
        kernel_consts = pack_constants(g, p, body, pin, pin_base_centres(g), holes, rim)
        object.__setattr__(self, "_k", (kernel_consts, n, N_FIXED_OUT + 5 * n, p.seat_tolerance))

    def evaluate(self, p, R, v, w, p_fixed, R_fixed, check: bool = True) -> ContactResult:
        """Contact wrench and diagnostics; see ``evaluate_contact``.

        ``check=False`` skips the input validation (shapes, finiteness, orthonormality) for a
        caller that passes float arrays it has produced itself, e.g. the plant's face pose
        and twist every substep: p, v, w, p_fixed (3,) and R, R_fixed rotation matrices
        (3, 3). Bad input then gives a meaningless result instead of a RobotError.
        """
        if check:
            p, R, v, w, p_fixed, R_fixed = _validated(p, R, v, w, p_fixed, R_fixed)
        consts, n, size, _ = self._k
        out = np.empty(size)  # fresh each call: the arrays handed out are views of it
        engaged = np.empty(n, np.bool_)
        status, gap, f_max, energy = contact_kernel(
            consts, p, R, v, w, p_fixed, R_fixed, out, engaged
        )
        return self.result_of(out, engaged, status, gap, f_max, energy)

    @property
    def kernel_inputs(self) -> tuple[np.ndarray, int, int]:
        """(packed constants, number of pins, size of the ``out`` buffer) of
        :func:`robot.contact_kernel.contact_kernel`, for a caller that runs the kernel inside
        its own (:func:`robot.contact_step.contact_step_forces`)."""
        consts, n, size, _ = self._k
        return consts, n, size

    def result_of(self, out, engaged, status, gap, f_max, energy) -> ContactResult:
        """The ContactResult of the kernel's outputs (views of ``out``, not copies)."""
        n, o = engaged.shape[0], N_FIXED_OUT
        return _new_result(  # force, torque, insertion_depth, engaged, ...
            ContactResult,
            (
                out[0:3],
                out[3:6],
                out[o : o + n],
                engaged,
                out[o + 2 * n :].reshape(n, 3),
                out[o + n : o + 2 * n],
                out[6:9],
                f_max,
                gap,
                gap <= self._k[3],
                status == 2,
                energy,
            ),
        )


def _arr(x, shape, name) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != shape:
        raise RobotError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def _validated(p, R, v, w, p_fixed, R_fixed):
    """Float arrays of the inputs, or RobotError (see ``evaluate_contact``)."""
    p, v, w, pf = _arr(p, _V3, "p"), _arr(v, _V3, "v"), _arr(w, _V3, "w"), _arr(p_fixed, _V3, "pf")
    R, Rf = _arr(R, _M3, "R"), _arr(R_fixed, _M3, "R_fixed")
    bad = check_inputs(p, R, v, w, pf, Rf)  # sum finite, max |R^T R - I|, |Rr^T Rr - I| <= 1e-6
    if bad == 1:
        raise RobotError("contact inputs must be finite")
    if bad:
        raise RobotError("R and R_fixed must be rotation matrices (orthonormal to 1e-6)")
    return p, R, v, w, pf, Rf


def evaluate_contact(model: ContactModel, p, R, v, w, p_fixed, R_fixed) -> ContactResult:
    """Wrench the fixed segment (pins + face) exerts ON the movable segment.

    Args:
        model: geometry, parameters and precomputed constants.
        p, R: movable face frame in world: origin [m] (3,), rotation (3, 3).
        v, w: velocity of the movable face origin [m/s] and angular velocity [rad/s], world.
        p_fixed, R_fixed: fixed face frame in world (static: the fixed body does not move).

    Returns:
        ContactResult; force [N] and torque [N*m] about the movable face centre, world axes.

    Raises:
        RobotError: wrong shapes, non-finite values, or R / R_fixed not orthonormal to 1e-6.
    """
    return model.evaluate(p, R, v, w, p_fixed, R_fixed, check=True)


# numpy reference: the vectorised implementation the kernel replaced, kept as the oracle of
# tests/robot/test_contact_kernel.py and the baseline of benchmarks/contact.py


def _free(n, depth, engaged, gap, params) -> ContactResult:
    """Result with no active contact point."""
    return ContactResult(
        force=np.zeros(3),
        torque=np.zeros(3),
        insertion_depth=depth,
        engaged=engaged,
        pin_forces=np.zeros((n, 3)),
        pin_lateral_force=np.zeros(n),
        face_force=np.zeros(3),
        max_contact_force=0.0,
        face_gap=gap,
        faces_seated=gap <= params.seat_tolerance,
        in_contact=False,
        elastic_energy=0.0,
    )


def _evaluate_numpy(model: ContactModel, p, R, v, w, pf, Rf) -> ContactResult:
    """Reference numpy implementation of ``ContactModel.evaluate`` (checked float arrays,
    no validation; tests and benchmarks only)."""
    C, cp = model._c, model.params
    n = C["n"]
    RT = R.T
    Rr_t = Rf.T @ R  # rows: fixed axes in movable coordinates
    a = Rr_t[1]  # pin axis, tip -> base, in movable coordinates
    a0, a1, a2 = a.tolist()
    tr = RT @ (pf - p)  # fixed face origin in movable coordinates
    tips = C["pin_bases"] @ Rr_t + (tr - C["protrusion"] * a)
    tips_y = tips[:, 1]

    # face seating: movable rim points against the fixed face plane (fixed body at y_f > 0)
    y_f = (C["rim"] - tr) @ a
    lowest = tips_y - C["tip_radius"] * math.hypot(a0, a2)  # lowest point, each pin
    if lowest.min() > 0.0 and y_f.max() <= 0.0:  # approach: every pin in front of the face
        return _free(n, np.zeros(n), np.zeros(n, bool), float(-y_f.min()), cp)

    # centres on each pin axis, rows [tip; chamfer end; mouth level; chamfer-bottom level]:
    # fixed levels for pin vertices, the edge's depth for hole edges
    tips4 = tips.take(C["idx4"], 0)
    lvl = C["level4"].copy()
    lvl[2 * n :] = (C["neg_edge_depth"] - tips4[2 * n :, 1]) / a1
    cen = tips4 + lvl[:, None] * a
    # radial offset from the hole axis; + 1e-150 X gives a centred pin the direction +X
    off = (cen - C["holes4"]) * C["mask_xz"] + C["eps_x"]
    rho = np.sqrt(np.vecdot(off, off))
    u = off / rho[:, None]
    # contact points: pin vertices c + r e (e = u made normal to the pin axis), hole edges
    # at their hole centre + r u
    u_v = u[: 2 * n]
    ua = u_v @ a
    e_v = (u_v - ua[:, None] * a) / np.sqrt(1.0 - ua * ua)[:, None]  # |u - (u.a) a|^2 = 1 - ua^2
    # the tip edge's lowest point (toward the movable face) lies along -(Y normal to a)
    down = a1 * a - _Y
    sin_tilt = math.sqrt(float(down @ down))
    down = down / sin_tilt if sin_tilt > 1e-12 else _ZERO3
    dirs = np.concatenate((e_v, down[None, :], u[2 * n :])).take(C["dir_idx"], 0)
    base = np.concatenate((tips, tips, cen[n : 2 * n], tips, C["edge_base"]))
    pts = base + C["radius_col"] * dirs
    # profile coordinates: vertices in the hole's (radial, depth), edges in the pin's (q, s)
    axis = C["vertex_axis"] + C["edge_rows"] * a
    rel = pts - np.concatenate((C["vertex_origin"], tips, tips))
    t = np.vecdot(rel, axis)
    radial = rel - t[:, None] * axis
    r = np.sqrt(np.vecdot(radial, radial))
    rhat = radial / np.maximum(r, 1e-12)[:, None]
    gk = C["off"] - r[:, None] * C["nr"] - t[:, None] * C["nt"]
    flat = C["row3"] + gk.argmin(axis=1)
    pen_pin = gk.ravel().take(flat) * (t < C["axial_max"])  # edge past the pin base: no pin
    nd_pin = C["snr_flat"].take(flat)[:, None] * rhat + C["snt_flat"].take(flat)[:, None] * axis

    # diagnostics that need no forces
    depth = np.maximum(-tips_y, 0.0)
    engaged = (depth > 0.0) & (rho[:n] < C["mouth_radius"])
    gap = float(-y_f.min())
    pen = np.concatenate((pen_pin, y_f))
    if not pen.max() > 0.0:
        return _free(n, depth, engaged, gap, cp)

    # common force law
    touching = pen > 0.0
    pts = np.concatenate((pts, C["rim"]))
    nd = np.concatenate((nd_pin, C["minus_rim"] * a))
    pen = np.maximum(pen, 0.0)
    wx, wy, wz = (RT @ w).tolist()
    w_cross_t = np.array([[0.0, wz, -wy], [-wz, 0.0, wx], [wy, -wx, 0.0]])  # r @ it = w x r
    vel = RT @ v + pts @ w_cross_t  # v + w x r, movable coordinates
    vn = np.vecdot(vel, nd)
    kp = C["k"] * pen
    fn = np.maximum(kp - C["c"] * vn, 0.0) * touching  # unilateral: damping never pulls
    vt = vel - vn[:, None] * nd
    mu_over_slip = cp.friction / np.sqrt(np.vecdot(vt, vt) + C["slip2"])
    f = fn[:, None] * nd - (mu_over_slip * fn)[:, None] * vt

    # resultants: rows [pin 0..n-1, face, total] by one summation matrix, then the torque
    (_, m01, m02), (m10, _, m12), (m20, m21, _) = (pts.T @ f).tolist()  # M_jk = sum r_j f_k
    torque = np.array([[m12 - m21, m20 - m02, m01 - m10]])  # torque_i = eps_ijk M_jk
    out = np.concatenate((C["sum_rows"] @ f, torque))
    head = out[: n + 1]
    world = out @ RT
    return ContactResult(  # positional (faster): force, torque, insertion_depth, engaged, ...
        world[n + 1],
        world[n + 2],
        depth,
        engaged,
        world[:n],
        np.hypot(out[:n, 0], out[:n, 2]),  # pin_lateral_force: across the hole axis (movable Y)
        world[n],
        math.sqrt(float(np.vecdot(head, head).max())),  # max_contact_force
        gap,
        gap <= cp.seat_tolerance,
        True,
        0.5 * float(kp @ pen),  # elastic_energy
    )

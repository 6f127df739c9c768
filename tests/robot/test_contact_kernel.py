"""The compiled contact kernel (robot/contact_kernel.py) reproduces the numpy reference
(robot.contact._evaluate_numpy) on every field of ContactResult, over seeded random poses and
twists covering each contact regime, and refuses the inputs the reference refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robot.contact import ContactModel, ContactParams, _evaluate_numpy, evaluate_contact
from robot.errors import RobotError
from robot.segments import SegmentGeometry, hole_centres, pin_base_centres, rotation_zyx

SEED = 20250
DEG = math.radians(1.0)
G = SegmentGeometry()
MODELS = {
    "default": ContactModel(),
    "frictionless, 8 rim points": ContactModel(G, ContactParams(friction=0.0, n_face_points=8)),
    "4 pins, stiff, rough": ContactModel(
        SegmentGeometry(pin_angles_deg=(45.0, 135.0, 225.0, 315.0)),
        ContactParams(pin_stiffness=2e5, face_stiffness=5e5, friction=0.4, damping_ratio=1.0),
    ),
}
N_PER_REGIME = 150
BOOL_FIELDS = ("engaged", "faces_seated", "in_contact")


def _offset(rng, lo, hi):
    """Lateral (x, z) offset of the movable face of length U(lo, hi) in a random direction."""
    r, phi = rng.uniform(lo, hi), rng.uniform(0.0, 2.0 * math.pi)
    return r * math.cos(phi), r * math.sin(phi)


def _relative_pose(regime, rng):
    """(x, y, z, rx, ry, rz) of the movable face in the fixed face frame; depth below is the
    depth of the (untilted) pin tips below the movable face, y = depth - pin_protrusion."""
    prot = G.pin_protrusion

    def angles(limit):
        return tuple(rng.uniform(-limit, limit, 3))

    if regime == "approach":
        x, z = _offset(rng, 0.0, 4.2e-3)
        return (x, rng.uniform(-0.08, -0.035), z, *angles(0.5 * DEG))
    if regime == "tips on the face":  # tip flats beside the hole mouths
        x, z = _offset(rng, 8e-3, 14e-3)
        return (x, rng.uniform(-0.1e-3, 0.4e-3) - prot, z, *angles(0.3 * DEG))
    if regime == "chamfer sliding":  # tip edges on the hole chamfers, hole edges on the cones
        x, z = _offset(rng, 0.5e-3, 7e-3)
        return (x, rng.uniform(0.0, 8e-3) - prot, z, *angles(0.5 * DEG))
    if regime == "pins deep, tilted":  # two-point couples on the hole walls
        x, z = _offset(rng, 0.0, 0.04e-3)
        return (x, rng.uniform(8e-3, 29.9e-3) - prot, z, *angles(0.3 * DEG))
    if regime == "faces seated":
        x, z = _offset(rng, 0.0, 0.02e-3)
        return (x, rng.uniform(-0.05e-3, 0.3e-3), z, *angles(0.03 * DEG))
    if regime == "centred, untilted":  # zero offset: a centred pin gets direction +X
        y = rng.uniform(-prot - 1e-3, 0.0) if rng.uniform() < 0.5 else rng.uniform(0.0, 0.2e-3)
        return (0.0, y, 0.0, 0.0, 0.0, 0.0)
    if regime == "untilted, offset":  # sin_tilt <= 1e-12: the tip's lowest point is its centre
        x, z = _offset(rng, 0.0, 8e-3)
        return (x, rng.uniform(-prot - 1e-3, 0.2e-3), z, 0.0, 0.0, 0.0)
    raise ValueError(regime)


REGIMES = (
    "approach",
    "tips on the face",
    "chamfer sliding",
    "pins deep, tilted",
    "faces seated",
    "centred, untilted",
    "untilted, offset",
)


def _scene(rng, regime, i):
    """World poses and twists: every other sample in a random fixed face frame (pf, Rf), the
    others in the world frame itself, where a centred pin's offset is exactly zero."""
    rel = _relative_pose(regime, rng)
    if i % 2:
        pf = np.array([0.0, 1.2, 0.9]) + rng.uniform(-1.0, 1.0, 3)
        Rf = rotation_zyx(*rng.uniform(-math.pi, math.pi, 3))
    else:
        pf, Rf = np.zeros(3), np.eye(3)
    p = pf + Rf @ np.array(rel[:3])
    R = Rf @ rotation_zyx(*rel[3:]) if any(rel[3:]) else Rf.copy()
    scale = 0.0 if i % 5 == 0 else 1.0  # every fifth sample at rest
    v, w = scale * rng.normal(0.0, 0.02, 3), scale * rng.normal(0.0, 0.05, 3)
    return p, R, v, w, pf, Rf


# Tolerances. The kernel rounds in another order than numpy's BLAS products, so the contact
# points differ by a few ulp of their ~0.14 m coordinates; near-centred pins amplify that in the
# radial directions (offset / |offset|), and the reference itself moves by as much under a 1-ulp
# change of its inputs. Forces must agree to RTOL plus what a shift of the contact points by
# DX = 3e-15 m (~20 ulp of 0.14 m) gives through the pin stiffness; lengths to 1e-16 m.
RTOL = 1e-11
DX = 3e-15  # [m]
LENGTHS = ("insertion_depth", "face_gap")


def _atol(model, name):
    if name in LENGTHS:
        return 1e-16  # [m]
    f = model.params.pin_stiffness * DX  # [N]
    return {"torque": f * model.geometry.outer_radius, "elastic_energy": f * 1e-3}.get(name, f)


def _assert_regime_geometry(model, regime, i, p, R, v, w, pf, Rf):
    """The untilted regimes take the sin_tilt <= 1e-12 branch, the others not; the centred
    samples in the world frame have pin tips exactly on their hole axes (offset 0 + 1e-150 X)."""
    S = Rf.T @ R
    a = S[1]  # pin axis in movable coordinates
    down = a[1] * a - [0.0, 1.0, 0.0]
    untilted = float(np.linalg.norm(down)) <= 1e-12
    assert untilted == regime.startswith(("centred", "untilted")), regime
    if regime.startswith("centred") and i % 2 == 0:
        g = model.geometry
        tips = pin_base_centres(g) @ S + (R.T @ (pf - p) - g.pin_protrusion * a)
        assert np.all((tips - hole_centres(g))[:, [0, 2]] == 0.0)


@pytest.mark.parametrize("model_name", list(MODELS))
@pytest.mark.parametrize("regime", REGIMES)
def test_kernel_matches_numpy_reference(model_name, regime):
    model = MODELS[model_name]
    rng = np.random.default_rng([SEED, REGIMES.index(regime), list(MODELS).index(model_name)])
    n_contact = 0
    for i in range(N_PER_REGIME):
        args = _scene(rng, regime, i)
        ref = _evaluate_numpy(model, *args)
        new = model.evaluate(*args, check=False)
        checked = model.evaluate(*args)
        for name, value in ref._asdict().items():
            got = getattr(new, name)
            np.testing.assert_array_equal(getattr(checked, name), got, err_msg=name)
            assert type(got) is type(value), name
            assert np.shape(got) == np.shape(value), name
            assert np.asarray(got).dtype == np.asarray(value).dtype, name
            if name in BOOL_FIELDS:
                np.testing.assert_array_equal(got, value, err_msg=f"{name}, sample {i}")
            else:
                tol = _atol(model, name)
                np.testing.assert_allclose(got, value, RTOL, tol, err_msg=f"{name}, sample {i}")
        n_contact += ref.in_contact
        _assert_regime_geometry(model, regime, i, *args)
    # each regime does what it says
    if regime == "approach":
        assert n_contact == 0
    else:
        assert n_contact >= N_PER_REGIME // 4, n_contact


def test_results_are_fresh_arrays_and_read_only_inputs_change_nothing():
    """A result's arrays are not overwritten by the next call (nor share memory with another
    result); read-only inputs (the plant's) give the same numbers as writable ones."""
    model = MODELS["default"]
    rng = np.random.default_rng(SEED)
    args_a = _scene(rng, "pins deep, tilted", 1)
    args_b = _scene(rng, "faces seated", 1)
    first = model.evaluate(*args_a, check=False)
    kept = [np.array(x, copy=True) for x in first]
    second = model.evaluate(*args_b, check=False)
    for x, y in zip(first, kept, strict=True):
        np.testing.assert_array_equal(x, y)
    arrays = [x for x in (*first, *second) if isinstance(x, np.ndarray)]
    assert len(arrays) == 14
    for j, x in enumerate(arrays):
        for y in arrays[j + 1 :]:
            assert not np.shares_memory(x, y)
    frozen = []
    for x in args_a:
        x = np.array(x, copy=True)
        x.flags.writeable = False
        frozen.append(x)
    again = model.evaluate(*frozen, check=False)
    for x, y in zip(again, first, strict=True):
        np.testing.assert_array_equal(x, y)


def _numpy_verdict(p, R, v, w, pf, Rf):
    """The reference's input test: None, "finite" or "rotation"."""
    if not math.isfinite(float(np.concatenate((p, v, w, pf, R.ravel(), Rf.ravel())).sum())):
        return "finite"
    Rr = R.T @ Rf
    eye2 = np.concatenate((np.eye(3), np.eye(3)))
    err = np.abs(np.concatenate((R.T @ R, Rr.T @ Rr)) - eye2).max()
    return "rotation" if err > 1e-6 else None


def test_checked_path_refuses_what_the_reference_refused():
    model = MODELS["default"]
    rng = np.random.default_rng(SEED + 1)
    z = np.zeros(3)
    eye = np.eye(3)
    # a non-finite value in any of the 24 inputs
    for slot in range(6):
        for k in range(9 if slot in (1, 5) else 3):
            for bad in (math.nan, math.inf, -math.inf):
                args = [z.copy(), eye.copy(), z.copy(), z.copy(), z.copy(), eye.copy()]
                args[slot].ravel()[k] = bad
                with pytest.raises(RobotError, match="finite"):
                    evaluate_contact(model, *args)
    # near the orthonormality threshold: R = Q (I + s E), |R^T R - I| ~ 2 s |E|
    n_refused = 0
    for i in range(400):
        Q = rotation_zyx(*rng.uniform(-math.pi, math.pi, 3))
        E = rng.normal(size=(3, 3))
        E /= np.abs(E).max()
        s = rng.uniform(0.1e-6, 1.5e-6)
        R, Rf = (Q @ (eye + s * E), Q) if i % 2 else (Q, Q @ (eye + s * E))
        p, v, w, pf = rng.normal(size=(4, 3))
        verdict = _numpy_verdict(p, R, v, w, pf, Rf)
        if verdict is None:
            evaluate_contact(model, p, R, v, w, pf, Rf)
        else:
            n_refused += 1
            with pytest.raises(RobotError, match="rotation"):
                evaluate_contact(model, p, R, v, w, pf, Rf)
    assert 50 < n_refused < 350

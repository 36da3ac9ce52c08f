"""Truth motion: body rate consistent with attitude, smooth joins, plans close on their plates."""

from __future__ import annotations

import numpy as np
import pytest

from solver.io.plan import PLAN_NAMES, get_plan
from solver.motion import (
    SEA_AMPLITUDE,
    Rest,
    Rotate,
    Sea,
    Trajectory,
    Turns,
    euler_zyx,
    parse_axis,
)
from solver.plans import REST_S
from solver.plates import PLATES


# --- independent reference: quaternion RK4 of dq/dt = 1/2 q * [0, w] --------------------------
def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def _q2dcm(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def _dcm2q(C: np.ndarray) -> np.ndarray:
    w = 0.5 * np.sqrt(1.0 + np.trace(C))  # the test attitudes are far from 180 deg
    return np.array(
        [w, (C[2, 1] - C[1, 2]) / (4 * w), (C[0, 2] - C[2, 0]) / (4 * w),
         (C[1, 0] - C[0, 1]) / (4 * w)]
    )


def rk4_attitude(traj: Trajectory, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Attitudes at t = j/rate_hz by classical RK4 on the quaternion, using only omega(t).

    The ODE is linear (q' = q * W(t), W = [0, w/2]), so one RK4 step is q_{j+1} = q_j * P_j
    with a quaternion P_j built from W at t, t+h/2, t+h; the chain of steps is a prefix product
    done by a vectorized doubling scan (same arithmetic as the sequential loop).
    """
    h = 1.0 / rate_hz
    n = int(round(traj.duration * rate_hz))
    t = np.arange(n) * h

    def W(tt: np.ndarray) -> np.ndarray:
        w = traj.omega_nb_b(tt)
        return np.concatenate([np.zeros((len(tt), 1)), 0.5 * w], axis=1)

    one = np.zeros((n, 4))
    one[:, 0] = 1.0
    W1, W2, W4 = W(t), W(t + 0.5 * h), W(t + h)
    W3 = W2
    B2 = _qmul(one + 0.5 * h * W1, W2)
    B3 = _qmul(one + 0.5 * h * B2, W3)
    B4 = _qmul(one + h * B3, W4)
    P = one + h / 6.0 * (W1 + 2.0 * B2 + 2.0 * B3 + B4)
    k = 1
    while k < n:  # P[j] <- P[j-k] * P[j] (earlier steps on the left)
        P[k:] = _qmul(P[:-k], P[k:])
        k *= 2
    q0 = _dcm2q(traj.attitude(0.0)[0])
    q = np.vstack([q0, _qmul(np.broadcast_to(q0, P.shape), P)])
    return np.arange(n + 1) * h, _q2dcm(q)


def _angle(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Rotation angle between attitudes (N,3,3), accurate for tiny angles."""
    E = np.swapaxes(A, -1, -2) @ B
    v = 0.5 * np.stack([E[..., 2, 1] - E[..., 1, 2], E[..., 0, 2] - E[..., 2, 0],
                        E[..., 1, 0] - E[..., 0, 1]], -1)
    return np.linalg.norm(v, axis=-1)


TRAJECTORIES = {
    "rotations": lambda: Trajectory(
        PLATES["side"].C_nb,
        [Rest(0.5), Rotate([1.0, -2.0, 0.5], 2.5, 3.0), Rotate("-y", np.pi, 2.0),
         Turns("z", 3, 4.0)],
    ),
    "sea-windowed-x4": lambda: Trajectory(PLATES["nose"].C_nb, [Sea(14.0, scale=4.0)]),
    "sea-eq30-x4": lambda: Trajectory(np.eye(3), [Sea(10.0, scale=4.0, windowed=False)]),
}


@pytest.mark.parametrize("which", sorted(TRAJECTORIES))
def test_body_rate_integrates_to_attitude(which: str) -> None:
    traj = TRAJECTORIES[which]()
    t, C_rk = rk4_attitude(traj, 20000.0)
    err = _angle(C_rk, traj.attitude(t))
    assert err.max() < 1e-10, f"{which}: RK4 of omega departs from attitude by {err.max():.2e} rad"
    # The reference is sensitive: a 1e-6 relative rate error would be seen.
    C_bad = rk4_attitude(_scaled(traj, 1.0 + 1e-6), 20000.0)[1]
    assert _angle(C_bad, traj.attitude(t)).max() > 1e-9


def _scaled(traj: Trajectory, k: float) -> Trajectory:
    class Scaled(Trajectory):
        def state(self, tt):  # noqa: ANN001
            C, w = super().state(tt)
            return C, w * k

    return Scaled(traj.C_start, traj.segments)


def test_rotate_profile_ends_smoothly() -> None:
    seg = Rotate("x", 1.2, 4.0)
    R, w = seg.evaluate(np.array([0.0, 4.0, 1e-4, 4.0 - 1e-4]))
    assert np.allclose(R[0], np.eye(3), atol=1e-15)
    assert np.allclose(R[1], euler_zyx(0.0, 0.0, 1.2), atol=1e-14)
    assert np.abs(w[:2]).max() < 1e-15  # zero rate at both ends
    # Zero angular acceleration at the ends: the rate grows quadratically, not linearly.
    assert np.abs(w[2:]).max() < 1.2 / 4.0 * (2 * np.pi * 1e-4 / 4.0) ** 2
    assert seg.peak_rate == pytest.approx(2 * 1.2 / 4.0)
    _, w_mid = seg.evaluate(np.array([2.0]))
    assert w_mid[0, 0] == pytest.approx(seg.peak_rate, rel=1e-14)


def test_turns_return_to_start_and_signed_axes() -> None:
    R, _ = Turns("-z", 3, 6.0).evaluate(np.array([6.0]))
    assert np.abs(R[0] - np.eye(3)).max() < 1e-13
    assert np.array_equal(parse_axis("-y"), [0.0, -1.0, 0.0])
    assert np.allclose(parse_axis([0, 3, 4]), [0, 0.6, 0.8])
    _, w = Rotate("-y", 1.0, 2.0).evaluate(np.array([1.0]))
    assert w[0, 1] < 0 and w[0, 0] == 0 and w[0, 2] == 0


def test_sea_eq30_angles_and_window() -> None:
    eq30 = Sea(30.0, scale=2.0, windowed=False)
    ang, _ = eq30.angles(np.array([0.0]))
    assert np.allclose(ang[0], 2.0 * SEA_AMPLITUDE)  # cos(0) = 1: psi 10, theta 14, phi 20 deg
    R, _ = eq30.evaluate(np.array([0.0]))
    assert np.allclose(R[0], euler_zyx(*(2.0 * SEA_AMPLITUDE)), atol=1e-15)
    win = Sea(30.0, scale=2.0)
    R, w = win.evaluate(np.array([0.0, 30.0]))
    assert np.abs(R - np.eye(3)).max() < 1e-15 and np.abs(w).max() < 1e-15
    # Inside the window it is Eq 30 exactly.
    mid = np.array([10.0, 17.3])
    assert np.allclose(win.evaluate(mid)[0], eq30.evaluate(mid)[0], atol=1e-15)
    assert np.allclose(win.evaluate(mid)[1], eq30.evaluate(mid)[1], atol=1e-15)


def test_trajectory_joins_and_holds_after_end() -> None:
    traj = Trajectory(np.eye(3), [Rotate("x", np.pi / 2, 2.0), Rotate("y", np.pi / 2, 2.0)])
    assert traj.duration == 4.0
    C = traj.attitude(np.array([2.0 - 1e-9, 2.0, 2.0 + 1e-9]))
    assert np.abs(C[0] - C[1]).max() < 1e-8 and np.abs(C[2] - C[1]).max() < 1e-8
    expect = euler_zyx(0.0, 0.0, np.pi / 2) @ euler_zyx(0.0, np.pi / 2, 0.0)
    assert np.abs(traj.C_end - expect).max() < 1e-15
    C, w = traj.state(np.array([4.0, 10.0]))
    assert np.abs(C - expect).max() < 1e-15 and np.abs(w).max() < 1e-15
    rest = Trajectory(PLATES["side"].C_nb, [])
    C, w = rest.state(np.array([0.0, 5.0]))
    assert np.array_equal(C[1], PLATES["side"].C_nb) and not w.any()


@pytest.mark.parametrize(
    "make, msg",
    [
        (lambda: Rotate("w", 1.0, 1.0), "axis"),
        (lambda: Rotate([0, 0, 0], 1.0, 1.0), "zero vector"),
        (lambda: Rest(-1.0), "positive"),
        (lambda: Sea(float("nan")), "positive"),
        (lambda: Trajectory(np.ones((3, 3)), []), "rotation matrix"),
        (lambda: Trajectory(np.eye(3), [Rest(1.0)]).attitude(np.array([-1.0])), ">= 0"),
    ],
)
def test_bad_motion_input_is_named(make, msg: str) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=msg):
        make()


@pytest.mark.parametrize("plan", PLAN_NAMES)
def test_every_plan_dataset_starts_and_ends_on_its_plate_at_rest(plan: str) -> None:
    for dp in get_plan(plan):
        traj = dp.trajectory()
        ends = np.array([0.0, REST_S, traj.duration - REST_S, traj.duration])
        C, w = traj.state(ends)
        plate = dp.plate.C_nb
        assert np.abs(C - plate).max() < 1e-12, dp.name
        assert np.abs(w).max() < 1e-14, dp.name
        assert traj.max_rate() > 0.1, f"{dp.name}: no motion"


def test_standard_plan_content() -> None:
    plan = get_plan("standard")
    assert 28 <= len(plan) <= 30
    for dp in plan:
        assert 35.0 <= dp.motion_duration <= 45.0 or dp.name.endswith("sea"), dp.name
    # Plate verticals (body-frame gravity directions) span 3 non-parallel directions.
    ups = np.array([dp.plate.C_nb.T @ [0.0, 0.0, 1.0] for dp in plan])
    assert np.linalg.matrix_rank(ups, tol=1e-6) == 3
    assert len({dp.plate.name for dp in plan}) == 3
    # Fast turns reach 1.5-3 rad/s about every body axis.
    fast = [dp for dp in plan if "fast" in dp.name]
    for axis in range(3):
        rates = [np.abs(dp.trajectory().omega_nb_b(np.linspace(0, 56, 2001))[:, axis]).max()
                 for dp in fast]
        assert 1.5 <= max(rates) <= 3.0
    # Flip-and-hold reaches at least 6 different gravity directions in the body.
    held = set()
    for dp in plan:
        if "flip" in dp.name:
            traj = dp.trajectory()
            C_hold = traj.attitude(traj.duration / 2)[0]
            held.add(tuple(np.round(C_hold.T @ [0.0, 0.0, 1.0], 6)))
        held.add(tuple(np.round(dp.plate.C_nb.T @ [0.0, 0.0, 1.0], 6)))
    assert len(held) >= 6


def test_single_plate_and_validation_plans() -> None:
    single = get_plan("single-plate")
    assert {dp.plate.name for dp in single} == {"level"}
    assert len(single) == len(get_plan("standard"))
    (val,) = get_plan("validation")
    assert val.plate.name == "level" and val.motion_duration == 600.0
    assert val.trajectory().max_rate() > 0.3  # 4x sea amplitude


def test_unknown_plan_names_allowed() -> None:
    with pytest.raises(ValueError, match="standard, single-plate, validation"):
        get_plan("fancy")

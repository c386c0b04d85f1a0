"""Forward simulation (bipedopt.simulate): the recorded walk checked against Pinocchio.

The walk's physics is checked from its records alone, with Pinocchio: the equations of
motion with the recorded torques and contact wrenches, held contacts that neither move
nor sink, forces inside the friction cone; the impact map against
:func:`bipedopt.dynamics.contact.impact`.
"""

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import bipedopt
from bipedopt.dynamics.contact import contact_jacobian
from bipedopt.dynamics.contact import impact as plan_impact
from bipedopt.exceptions import ChoiceError, ParameterError, SolutionFileError
from bipedopt.gait.catalog import SIDES
from bipedopt.simulate import Simulation, load_simulation, simulate
from bipedopt.simulate.contact import (
    POINTS,
    close_foot,
    kinematics,
    project,
    solve_impact,
    solve_step,
)

ROOT = Path(__file__).resolve().parents[1]
FLAT_FOOT = ROOT / "bipedopt" / "data" / "atlas" / "flat-foot" / "v0.500.npz"
HEEL_TOE = ROOT / "docs" / "data" / "heel_toe_0.9.npz"
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@pytest.fixture(scope="module")
def flat_foot():
    """The atlas's optimal flat-foot gait at 0.5 m/s."""
    return bipedopt.load_solution(FLAT_FOOT)


@pytest.fixture(scope="module")
def walk(flat_foot) -> Simulation:
    """Two steps of it under the QP controller (landings, a lift-off, impacts)."""
    return simulate(flat_foot, steps=2)


def _points(robot, q) -> np.ndarray:
    """World (x, z) of every point of POINTS at q."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return np.array([data.oMf[robot.frame_ids[s][p]].translation[[0, 2]] for s, p in POINTS])


def test_walk_keeps_the_equations_of_motion(walk, flat_foot):
    """rnea(q, v, a) = S^T tau + sum of J_sole^T w over the feet, every recorded segment."""
    robot = flat_foot.robot
    model, data = robot.model, robot.model.createData()
    worst = 0.0
    for i in range(len(walk.t)):
        q, v, a = walk.q[i], walk.v[i], walk.a[i]
        lhs = pin.rnea(model, data, q, v, a).copy()
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        rhs = robot.S.T @ walk.tau[i]
        for side in SIDES:
            fx, fz, my = walk.wrench[side][i]
            J = pin.getFrameJacobian(model, data, robot.frame_ids[side]["sole"], _LWA)
            rhs = rhs + J.T @ np.array([fx, 0.0, fz, 0.0, my, 0.0])
        worst = max(worst, np.abs(lhs - rhs).max() / max(1.0, np.abs(lhs).max()))
    assert worst < 1e-6


def test_held_contacts_do_not_move_or_sink(walk, flat_foot):
    """A held point moves < 1e-6 m per step (a sliding one only along the ground); none sinks."""
    robot = flat_foot.robot
    positions = np.array([_points(robot, q) for q in walk.q])  # (N, 4, 2)
    assert positions[:, :, 1].min() > -1e-5
    move = np.abs(np.diff(positions, axis=0))  # (N-1, 4, 2)
    held = walk.closed[:-1]
    sliding = walk.sliding[:-1][:, [0, 0, 1, 1]]
    assert held.any() and held.sum() > len(walk.t)
    assert move[held & ~sliding].max() < 1e-6
    assert move[:, :, 1][held].max() < 1e-6


def test_forces_lie_in_the_friction_cone(walk, flat_foot):
    """|f_x| <= mu f_z and f_z >= 0 at every foot in every segment."""
    mu = flat_foot.robot.friction
    for side in SIDES:
        fx, fz = walk.wrench[side][:, 0], walk.wrench[side][:, 1]
        assert fz.min() > -1e-6
        assert np.max(np.abs(fx) - mu * fz) < 1e-6


def test_every_slide_is_reported(walk):
    """A foot that slides in a segment after one where it did not has a slip event then."""
    slips = {(e.side, e.time) for e in walk.events_of("slip")}
    for k, side in enumerate(SIDES):
        onsets = np.flatnonzero(walk.sliding[1:, k] & ~walk.sliding[:-1, k]) + 1
        for i in onsets:
            assert any(s == side and walk.t[i - 1] <= t <= walk.t[i] for s, t in slips), (
                f"{side} foot starts sliding at {walk.t[i]:.6f} s without a slip event")


def test_qp_walks_the_flat_foot_gait(walk, flat_foot):
    """Two steps without falling, torques within Table IV, every QP solved."""
    assert not walk.fell, walk.fell_reason
    assert walk.steps_completed == 2
    assert np.all(np.abs(walk.tau) <= flat_foot.robot.torque_limit + 1e-9)
    assert walk.qp_failures == 0
    assert walk.events_of("impact") and walk.events_of("liftoff")


def test_flat_foot_walks_without_slipping(walk):
    """Flat-foot 0.5 m/s, two steps: no foot slides (the issue's "no slip").

    The landing foot touches down toe first, 2-3 ms of phase late, under torques
    planned without it; the controller answers the touch-down, and the rear toe that
    the plan lifts at the end of the double support lifts off instead of sliding.
    """
    assert not walk.events_of("slip")
    assert not walk.sliding.any()
    assert len(walk.events_of("step")) == 2


def test_rear_toe_lifts_off_rather_than_sliding(walk, flat_foot):
    """A point that sticking would pull and that rises when released lifts off.

    At the rear toe's lift-off (the end of the flat-foot gait's double support) the
    recorded torques, checked with Pinocchio's contact dynamics (``G a + Gdot v = -G v
    / dt``), would hold the toe sticking only by pulling on the ground, and released,
    the toe accelerates away from it. Rigid Coulomb contact also admits a slide there,
    its friction force pressing the toe down (Painleve's indeterminacy); the step takes
    the lift-off: the toe is open in the segment that starts there, and nothing slides.
    """
    robot, dt = flat_foot.robot, walk.dt
    liftoff = next(e for e in walk.events_of("liftoff") if (e.side, e.point) == ("right", "toe"))
    i = int(np.flatnonzero(np.isclose(walk.t, liftoff.time, rtol=0.0, atol=1e-12))[0])
    q, v, tau = walk.q[i], walk.v[i], walk.tau[i]
    assert walk.closed[i - 1, POINTS.index(("right", "toe"))] and not walk.sliding[i - 1, 1]
    assert not walk.closed[i, POINTS.index(("right", "toe"))] and not walk.sliding[i].any()
    model, data = robot.model, robot.model.createData()
    left = close_foot(robot, kinematics(robot, data, q, v), "left", {"heel", "toe"})
    toe = close_foot(robot, kinematics(robot, data, q, v), "right", {"toe"})
    J_l, drift_l = _sole_rows(robot, data, q, v, left)
    J_t, drift_t = _sole_rows(robot, data, q, v, toe)
    J, drift = np.vstack([J_l, J_t]), np.concatenate([drift_l, drift_t])
    pin.forwardDynamics(model, data, q, v, robot.S.T @ tau, J, drift + J @ v / dt, 0.0)
    assert data.lambda_c[4] < -1.0  # [N] sticking, the toe would pull
    a = pin.forwardDynamics(model, data, q, v, robot.S.T @ tau, J_l,
                            drift_l + J_l @ v / dt, 0.0).copy()
    assert J_t[1] @ a + drift_t[1] > 1.0  # [m/s^2] the released toe rises


@pytest.fixture(scope="module")
def heel_toe_walk():
    """Two steps of the heel-toe gait at 0.9 m/s under the QP controller."""
    sol = bipedopt.load_solution(HEEL_TOE)
    return sol, simulate(sol, steps=2)


def test_qp_walks_the_heel_toe_gait(heel_toe_walk):
    """Heel-toe at 0.9 m/s: two steps without falling, torques within Table IV."""
    sol, sim = heel_toe_walk
    assert not sim.fell, sim.fell_reason
    assert sim.steps_completed == 2
    assert np.all(np.abs(sim.tau) <= sol.robot.torque_limit + 1e-9)
    assert sim.qp_failures == 0


@pytest.mark.parametrize("gait", ["flat-foot", "heel-toe"])
def test_qp_tracks_within_0_02_rad_after_the_first_step(gait, walk, heel_toe_walk):
    """The issue's bound: joint tracking error below 0.02 rad once a step is walked."""
    sim = walk if gait == "flat-foot" else heel_toe_walk[1]
    assert sim.max_tracking_error(after_step=1) < 0.02


def test_heel_lands_close_behind_the_plan(heel_toe_walk):
    """Heel-toe 0.9 m/s: each heel strike within 6 mm of hip travel of the plan's.

    The reference is the plan's own touch-down: the hip's lead over the landed heel in
    the plan at t = 0 (left heel down), against the recorded hip and heel at each step's
    touch-down. 6 mm is about 5 ms at the hip's 1.15 m/s; a landing task imposed before
    the plan's landing (fighting the plan's own deceleration of the heel) makes the heel
    land 9-11 mm behind.
    """
    sol, sim = heel_toe_walk
    robot = sol.robot
    heel = {side: robot.model.frames[robot.frame_ids[side]["heel"]].name for side in SIDES}
    q0 = sol._motion().samples(200, sol.distribution)["q"][0]
    planned = q0[0] - robot.frame_position(q0, heel["left"])[0]
    steps = sim.events_of("step")
    assert len(steps) == 2 and all(e.point == "heel" for e in steps)
    for event in steps:
        i = int(np.flatnonzero(np.isclose(sim.t, event.time, rtol=0, atol=1e-12))[0])
        lead = sim.q[i, 0] - robot.frame_position(sim.q[i], heel[event.side])[0]
        assert abs(lead - planned) < 6e-3, (event.time, lead - planned)


def test_released_point_stays_up_through_its_tick(heel_toe_walk):
    """Heel-toe 0.9 m/s: a point an impact releases does not return within the tick.

    The foot-flat impact releases the rear toe, as the plan's impact map does (the plan
    lifts it there). The controller answers the release at once; torques planned with
    the toe held would press it back onto the ground within the control period, where it
    would slide. Checked from the records: no touch-down of a released point within dt
    of its lift-off, and no slip in the walk.
    """
    _, sim = heel_toe_walk
    impacts = {e.time for e in sim.events_of("impact")}
    released = [e for e in sim.events_of("liftoff") if e.time in impacts]
    assert len(released) >= 2  # a rear toe at each foot-flat impact
    for lift in released:
        back = [e for e in sim.events_of("touchdown") if (e.side, e.point) ==
                (lift.side, lift.point) and lift.time < e.time <= lift.time + sim.dt]
        assert not back, (lift.time, [e.time for e in back])
    assert not sim.events_of("slip")


def test_held_contact_ends_a_step_at_rest(flat_foot):
    """A step keeps the held foot's contact acceleration zero, so it ends at rest (O(h^2)).

    In single support at the plan's state and torques, one 1 ms step: Pinocchio's
    ``G a + Gdot v`` of the stance sole is zero (1e-9), and its velocity at the step's end,
    the frame velocity at (q+, v+), is below 1e-5 m/s -- a thirtieth of ``h |Gdot v|``
    (3e-4 m/s here), the end velocity of a step holding ``G v+ = 0`` with the Jacobian at
    the step's start.
    """
    robot = flat_foot.robot
    samples = flat_foot.motion.samples(200, flat_foot.distribution)
    single = np.flatnonzero(samples["foot_wrench"]["right"][:, 1] == 0.0)
    k = single[len(single) // 2]
    q, v, tau = samples["q"][k], samples["v"][k], samples["tau"][k]
    h, data = 1e-3, robot.model.createData()
    kin = kinematics(robot, data, q, v)
    stance = close_foot(robot, kin, "left", {"heel", "toe"})
    step = solve_step(robot, kin, [stance], tau, h, robot.friction)
    assert [f.kind for f in step.feet] == ["flat"] and not step.events
    model, ref = robot.model, robot.model.createData()
    sole, rows = robot.frame_ids["left"]["sole"], [0, 2, 4]  # x, z, pitch
    pin.forwardKinematics(model, ref, q, v, np.zeros(model.nv))
    drift = pin.getFrameClassicalAcceleration(model, ref, sole, _LWA).vector[rows]
    pin.computeJointJacobians(model, ref, q)
    G = pin.getFrameJacobian(model, ref, sole, _LWA)[rows]
    assert np.abs(G @ (step.v_plus - v) / h + drift).max() < 1e-9
    assert h * np.abs(drift).max() > 3e-4  # (a step holding G v+ = 0 ends this fast)
    q_end = project(robot, data, kin, step.feet, q + h * step.v_plus)
    pin.forwardKinematics(model, ref, q_end, step.v_plus)
    end = pin.getFrameVelocity(model, ref, sole, _LWA).vector[rows]
    assert np.abs(end).max() < 1e-5


def test_cut_step_applies_the_forces_of_the_control_period(flat_foot):
    """A step cut short by a touch-down removes a held contact's velocity at the control rate.

    In single support at the plan's state with the stance sole moving at 1 mm/s (the
    size of a held contact's O(h^2) end velocity on a rolling toe), steps of 1 ms and
    0.3 ms with ``period`` = 1 ms both apply the contact forces of Pinocchio's KKT
    contact dynamics with ``G a + Gdot v = -G v / dt`` (``pin.forwardDynamics``,
    1e-6 relative). Removing the velocity within the step instead (``period`` None)
    makes the 0.3 ms step's forces differ by more than 5 N.
    """
    robot, dt = flat_foot.robot, 1e-3
    samples = flat_foot.motion.samples(200, flat_foot.distribution)
    single = np.flatnonzero(samples["foot_wrench"]["right"][:, 1] == 0.0)
    k = single[len(single) // 2]
    q, v, tau = samples["q"][k], samples["v"][k], samples["tau"][k]
    data = robot.model.createData()
    stance = close_foot(robot, kinematics(robot, data, q, v), "left", {"heel", "toe"})
    J, _ = _sole_rows(robot, data, q, v, stance)
    v = v + np.linalg.pinv(J) @ np.array([1e-3, 0.0, 0.0])  # the sole sliding 1 mm/s
    J, drift = _sole_rows(robot, data, q, v, stance)
    pin.forwardDynamics(robot.model, data, q, v, robot.S.T @ tau, J, drift + J @ v / dt, 0.0)
    reference = data.lambda_c.copy()
    kin = kinematics(robot, data, q, v)
    for h in (dt, 0.3 * dt):
        step = solve_step(robot, kin, [stance], tau, h, robot.friction, period=dt)
        assert [f.kind for f in step.feet] == ["flat"] and not step.events
        assert np.abs(step.forces[0] - reference).max() < 1e-6 * np.abs(reference).max()
    within = solve_step(robot, kin, [stance], tau, 0.3 * dt, robot.friction)
    assert np.abs(within.forces[0] - reference).max() > 5.0


def test_impact_leaves_zero_contact_velocity(flat_foot):
    """A landing that hits the ground: the held contacts stop; the map is eq. (3)'s."""
    robot = flat_foot.robot
    motion = flat_foot.motion
    q, v, _ = motion.phase_motion(len(motion.gait.phases) - 1, np.array([1.0]))
    q, v_minus = q[0], v[0].copy()
    v_minus[robot.base_v[1]] -= 0.2  # the whole robot 0.2 m/s faster downward
    data = robot.model.createData()
    kin = kinematics(robot, data, q, v_minus)
    stance = close_foot(robot, kin, "left", {"heel", "toe"})
    out = solve_impact(robot, kin, [stance], robot.friction, set(POINTS))
    held = {f.side: f.kind for f in out.feet}
    assert held.get("right") == "flat"  # the landing foot holds
    J = contact_jacobian(robot, q, held)
    assert np.abs(J @ out.v_plus).max() < 1e-9
    reference = plan_impact(robot, q, v_minus, held)
    assert np.abs(reference.v_plus - out.v_plus).max() < 1e-9
    assert reference.energy_loss > 0.0


def _point_loads(robot, q, wrench: dict, closed) -> dict:
    """Normal force [N] of each closed point of POINTS from the feet's sole wrenches.

    A foot on one point carries its f_z there; a flat foot's (f_z, m_y) at the sole
    splits between heel and toe by the lever arms along x (statics).
    """
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    out = {}
    for side in SIDES:
        down = [p for (s, p), c in zip(POINTS, closed, strict=True) if s == side and c]
        _, fz, my = wrench[side]
        if len(down) == 1:
            out[side, down[0]] = fz
        elif len(down) == 2:
            x = {p: data.oMf[robot.frame_ids[side][p]].translation[0]
                 for p in ("sole", "heel", "toe")}
            r_h, r_t = x["heel"] - x["sole"], x["toe"] - x["sole"]
            heel = (my + r_t * fz) / (r_t - r_h)  # -r_h f_h - r_t f_t = m_y
            out[side, "heel"], out[side, "toe"] = heel, fz - heel
    return out


def test_impacts_release_no_loaded_point(walk, flat_foot):
    """No point that carried more than 5 N just before an impact is lifted off by it.

    The walk's landings are nearly impactless (impulses of 1e-3 N.s): a loaded contact
    must not be released by them. Each liftoff event at the time of an impact within a
    control tick (the torques the same before and after it: not one the controller
    answered) is checked against the point's load in the segment that ends there, its
    sole wrench split between its points by statics.
    """
    robot = flat_foot.robot
    end = walk.t + walk.h
    impacts = {e.time for e in walk.events_of("impact")
               if abs(e.time / walk.dt - round(e.time / walk.dt)) > 1e-6}
    assert len(impacts) >= 3
    for e in walk.events_of("liftoff"):
        if e.time not in impacts or not _same_torques_across(walk, e.time):
            continue
        # the segment that ends at the impact (or a drift shorter than 1 us before it)
        i = int(np.flatnonzero(end <= e.time + 1e-12)[-1])
        assert e.time - end[i] < 1e-6
        wrench = {side: walk.wrench[side][i] for side in SIDES}
        load = _point_loads(robot, walk.q[i], wrench, walk.closed[i]).get((e.side, e.point), 0.0)
        assert load < 5.0, f"{e.side} {e.point} carrying {load:.1f} N released at {e.time:.7f} s"


def _same_torques_across(walk, time: float) -> bool:
    """Whether the segments that end and start at ``time`` have the same torques.

    They differ where the controller answered the impact (a release, or a foot that
    would slide under the tick's torques): a contact released then is the controller's
    choice (the plan lifts the rear heel at the landing), not the impact's.
    """
    before = np.flatnonzero(walk.t + walk.h <= time + 1e-12)[-1]
    after = np.flatnonzero(walk.t >= time - 1e-12)
    return not len(after) or np.array_equal(walk.tau[before], walk.tau[after[0]])


def _sole_rows(robot, data, q, v, foot):
    """Pinocchio's (x, z[, pitch]) Jacobian rows and Jdot v of a contact (sole or point)."""
    model = robot.model
    frame = robot.frame_ids[foot.side]["sole" if foot.kind == "flat" else foot.kind]
    rows = [0, 2, 4] if foot.kind == "flat" else [0, 2]
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    J = pin.getFrameJacobian(model, data, frame, _LWA)[rows]
    pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
    return J, pin.getFrameClassicalAcceleration(model, data, frame, _LWA).vector[rows]


@pytest.mark.parametrize("approach", [1e-4, 1e-3])
def test_slow_landing_keeps_the_loaded_rear_contact(flat_foot, approach):
    """A nearly impactless landing leaves the loaded rear foot on the ground, in its cone.

    The plan's landing (flat-foot 0.5 m/s, t = T: the left foot flat under 535 N, the
    right sole reaching the ground), the right sole approaching at ``approach`` [m/s].
    The rigid impact alone would pull the left foot (its impulse -26 N.s per m/s of
    approach) and release it; over the impact and the 1 ms step after it the foot's
    load dominates, so it stays. Reference: Pinocchio's KKT contact dynamics
    (``pin.forwardDynamics``) at the velocity after the impact, under the plan's
    torques, with the contacts the step holds, gives the step's forces (1e-6 relative);
    the left foot's pushes and lies inside its cone.
    """
    robot, h = flat_foot.robot, 1e-3
    samples = flat_foot.motion.samples(200, flat_foot.distribution)
    q, v, tau = samples["q"][-1], samples["v"][-1], samples["tau"][-1]
    data = robot.model.createData()
    kin = kinematics(robot, data, q, v)
    rear = close_foot(robot, kin, "left", {"heel", "toe"})
    landing = close_foot(robot, kin, "right", {"heel", "toe"})
    J = np.vstack([_sole_rows(robot, data, q, v, f)[0] for f in (rear, landing)])
    target = np.r_[0, 0, 0, 0, -approach, 0]  # the right sole straight down, the left at rest
    v_minus = v + np.linalg.lstsq(J, target - J @ v, rcond=None)[0]
    kin = kinematics(robot, data, q, v_minus)
    rigid = solve_impact(robot, kin, [rear], robot.friction, set(POINTS))
    assert {f.side for f in rigid.feet} == {"right"}  # (the impulses alone release it)

    out = solve_impact(robot, kin, [rear], robot.friction, set(POINTS), step=(tau, h))
    assert {f.side: (f.kind, f.slide) for f in out.feet} == {"left": ("flat", 0),
                                                             "right": ("flat", 0)}
    assert not [e for e in out.events if e[0] == "liftoff"]
    J = np.vstack([_sole_rows(robot, data, q, out.v_plus, f)[0] for f in out.feet])
    assert np.abs(J @ out.v_plus).max() < 1e-9
    step = solve_step(robot, kinematics(robot, data, q, out.v_plus), out.feet, tau, h,
                      robot.friction)
    held = [f for f in step.feet if f.side == "left"]
    assert [(f.kind, f.slide) for f in held] == [("flat", 0)]
    rows = [_sole_rows(robot, data, q, out.v_plus, f) for f in step.feet]
    J, drift = np.vstack([r[0] for r in rows]), np.concatenate([r[1] for r in rows])
    pin.forwardDynamics(robot.model, data, q, out.v_plus, robot.S.T @ tau, J, drift, 0.0)
    reference = data.lambda_c.copy()
    forces = np.concatenate(step.forces)
    assert np.abs(forces - reference).max() < 1e-6 * np.abs(reference).max()
    fx, fz, _ = step.forces[step.feet.index(held[0])]
    assert fz > 500.0 and abs(fx) <= robot.friction * fz


def test_save_and_load_round_trip(walk, tmp_path):
    """Every array, event and field comes back; the write goes through a temporary file."""
    path = walk.save(tmp_path / "walk.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.npz"]
    back = load_simulation(path)
    for name in Simulation.ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(walk, name))
    for side in SIDES:
        np.testing.assert_array_equal(back.wrench[side], walk.wrench[side])
    assert [e.kind for e in back.events] == [e.kind for e in walk.events]
    assert (back.steps_completed, back.fell, back.controller) == (2, False, "qp")


def test_failed_save_keeps_the_previous_file(walk, tmp_path, monkeypatch):
    """A save that fails midway leaves the earlier file whole and no temporary file."""
    path = walk.save(tmp_path / "walk.npz")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError, match="disk full"):
        walk.save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.npz"]


def test_load_rejects_other_files(tmp_path, flat_foot):
    """A solution file is not a simulation; a missing file is a ParameterError."""
    with pytest.raises(SolutionFileError, match="not 'bipedopt.Simulation/1'"):
        load_simulation(FLAT_FOOT)
    with pytest.raises(ParameterError, match="existing file"):
        load_simulation(tmp_path / "missing.npz")


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"steps": 0}, ParameterError, "steps = 0"),
    ({"dt": 0.0}, ParameterError, "dt = 0.0"),
    ({"controller": "pid"}, ChoiceError, "unknown controller 'pid'"),
    ({"disturbances": ["push"]}, ParameterError, "disturbance = 'push'"),
])
def test_bad_arguments(flat_foot, kwargs, error, match):
    """Bad arguments raise before anything is simulated, naming the argument."""
    with pytest.raises(error, match=match):
        simulate(flat_foot, **kwargs)


def test_cli_simulates_and_saves(tmp_path, capsys):
    """``bipedopt simulate SOL --steps 1 --out F`` prints the outcome and writes F."""
    from bipedopt.cli import main

    out = tmp_path / "sim.npz"
    assert main(["simulate", str(FLAT_FOOT), "--steps", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "1/1 steps" in printed and "real-time factor" in printed
    assert load_simulation(out).steps_completed == 1


def test_a_push_after_the_walk_is_reported_not_applied(tmp_path, capsys):
    """A push later than a one-step walk never happens: the CLI says so on stderr (the
    simulation's UserWarning, one line) and counts the pushes that did happen."""
    from bipedopt.cli import main

    argv = ["simulate", str(FLAT_FOOT), "--steps", "1", "--push", "5@100", "--push=-1@0.1"]
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert err.strip() == ("bipedopt: warning: push +5 N.s at 100 s was not applied: the "
                           "walk of 1 step ended at " + err.split("ended at ")[1].strip())
    ended = float(err.split("ended at ")[1].split()[0])
    assert 0.2 < ended < 1.0  # (one step of the 0.5 m/s gait)
    assert "1 push" in out and "1/1 steps" in out


def test_a_ground_step_beyond_the_walk_is_reported_not_reached(flat_foot):
    """A ground step 5 m ahead of a one-step walk is never stood on: simulate warns,
    naming it and how far the walk's feet reached (its footprint plus the toe). One it
    reached (at 0.1 m, height 0: the first footprint is about 0.24 m ahead) is silent."""
    import warnings

    from bipedopt.simulate import GroundStep

    with pytest.warns(UserWarning, match=r"ground step \+0\.01 m at x = 5 m was not "
                                         r"reached: the walk of 1 step stood on the ground "
                                         r"up to x = 0\.[0-9]{3} m"):
        sim = simulate(flat_foot, steps=1, disturbances=[GroundStep(5.0, 0.01)])
    assert not sim.fell
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        simulate(flat_foot, steps=1, disturbances=[GroundStep(0.1, 0.0)])


def test_cli_rejects_a_malformed_push(capsys):
    """``--push 5`` (no time) is a usage error naming the expected form."""
    from bipedopt.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["simulate", str(FLAT_FOOT), "--push", "5"])
    assert exit_info.value.code == 2
    assert "IMPULSE@TIME" in capsys.readouterr().err


@pytest.mark.slow
def test_push_speeds_the_hip_up(walk, flat_foot):
    """A forward push on the trunk at 0.1 s: recorded, and the hip is faster just after."""
    from bipedopt.simulate import Push

    pushed = simulate(flat_foot, steps=1, disturbances=[Push(3.0, 0.1)])
    (event,) = pushed.events_of("push")
    assert 0.099 <= event.time <= 0.1
    i = int(np.searchsorted(pushed.t, 0.1005))
    assert pushed.t[i] == pytest.approx(walk.t[i])
    assert pushed.v[i, 0] > walk.v[i, 0] + 0.02  # 3 N.s on about 45 kg: ~0.07 m/s


def test_mass_scale_scales_the_simulated_robot_only(flat_foot):
    """MassScale(1.1): the simulated model weighs 10 % more; the plan's robot is untouched."""
    from bipedopt.simulate.disturbances import MassScale, apply_disturbances

    mass = flat_foot.robot.total_mass
    world = apply_disturbances(flat_foot.robot, [MassScale(1.1)])
    assert world.robot.total_mass == pytest.approx(1.1 * mass, rel=1e-12)
    assert flat_foot.robot.total_mass == mass


def test_ground_step_is_walked_onto(flat_foot):
    """A 2 mm step up under the landing foot: it lands on the higher ground, none sinks."""
    from bipedopt.simulate import GroundStep

    step = GroundStep(x=0.15, height=0.002)  # (between the stance toe and the landing heel)
    sim = simulate(flat_foot, steps=1, disturbances=[step])
    assert sim.steps_completed == 1
    positions = np.array([_points(flat_foot.robot, q) for q in sim.q])  # (N, 4, 2)
    ground = np.where(positions[:, :, 0] >= step.x, step.height, 0.0)
    assert (positions[:, :, 1] - ground).min() > -1e-5
    assert sim.events_of("step")[0].side == "right"
    right = [k for k, p in enumerate(POINTS) if p[0] == "right"]
    clearance = positions[-1, right, 1] - step.height  # (the last tick ends at the landing)
    assert clearance.min() < 1e-3


@pytest.mark.slow
def test_sensor_noise_is_seeded(flat_foot):
    """The same seed gives the same walk (to rounding), another seed another one."""
    from bipedopt.simulate import SensorNoise

    def walk_with(seed):
        sim = simulate(flat_foot, steps=1, disturbances=[SensorNoise(1e-4, 1e-3, seed)])
        return sim.q[:200]

    first = walk_with(1)
    np.testing.assert_allclose(first, walk_with(1), rtol=0.0, atol=1e-9)
    assert np.abs(first - walk_with(2)).max() > 1e-6


@pytest.mark.slow
def test_a_slower_walk_is_not_a_fall():
    """The flat-foot gait at 0.7 m/s walks about 11 % slower than planned: its 18 steps
    take longer than 20 planned step durations, and it still steps every 0.41 s, so it
    has not fallen (the walk was cut at (steps + 2) T and called 'no step walked in 2 step
    durations')."""
    from bipedopt.simulate.simulation import STEP_TIMEOUT

    slow = bipedopt.load_solution(ROOT / "bipedopt" / "data" / "atlas" / "flat-foot" /
                                  "v0.700.npz")
    sim = simulate(slow, steps=18)
    assert not sim.fell and sim.steps_completed == 18, sim.fell_reason
    assert sim.duration > (18 + STEP_TIMEOUT) * slow.motion.T  # (the old cut)
    steps = np.array([e.time for e in sim.events_of("step")])
    assert np.diff(steps).max() < STEP_TIMEOUT * slow.motion.T


@pytest.mark.slow
def test_a_stalled_hip_does_not_stop_the_reference():
    """The heel-toe gait at 0.1 m/s: its hip stops 6 mm past the stance footprint, and a
    reference indexed by the hip alone stood still with it (the robot balanced on one
    foot until the step timeout, 0 steps). The phase advances at least MIN_PACE times
    the plan's rate, so the walk goes on; every tick's phase time is checked."""
    from bipedopt.simulate.simulation import MIN_PACE

    sol = bipedopt.load_solution(ROOT / "bipedopt" / "data" / "atlas" / "heel-toe" /
                                 "v0.100.npz")
    sim = simulate(sol, steps=2)
    assert not sim.fell and sim.steps_completed == 2, sim.fell_reason
    held = 0
    for k in np.unique(sim.step):
        rows = np.flatnonzero((sim.step == k) & (sim.phase_time < sol.motion.T - 1e-9))
        t, s = sim.t[rows] - sim.t[rows[0]], sim.phase_time[rows] - sim.phase_time[rows[0]]
        assert (s >= MIN_PACE * t - 1e-3).all()  # (within a tick of the floor)
        held += int((s <= MIN_PACE * t + 1e-3)[t > 0.5].sum())
    assert held > 100  # (the floor held the reference for a while: the stall)


def test_no_step_for_two_step_durations_is_a_fall(flat_foot, monkeypatch):
    """A controller that holds the robot where it starts (it tracks the first reference it
    is given), the tracking-error rule set aside: no step is walked, and the walk ends by
    the timeout rule at 2 T."""
    from bipedopt.simulate import simulation
    from bipedopt.simulate.controller import QPController
    from bipedopt.simulate.simulation import FALL_RULES, STEP_TIMEOUT

    monkeypatch.setattr(simulation, "TRACKING_BOUND", math.inf)

    class Hold:
        name = "hold"

        def __init__(self):
            self.qp, self.first = QPController(flat_foot.robot, dt=1e-3), None

        def __call__(self, q, v, reference, contacts, kin=None):
            self.first = self.first or replace(reference, v=0 * reference.v,
                                               a=0 * reference.a)
            return self.qp(q, v, replace(self.first, step=reference.step), contacts, kin)

    sim = simulate(flat_foot, steps=1, controller=Hold())
    assert sim.fell and sim.fell_reason == FALL_RULES[3] and sim.steps_completed == 0
    assert sim.fell_time == pytest.approx(STEP_TIMEOUT * flat_foot.motion.T, abs=2e-3)

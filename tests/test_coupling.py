"""The Hill actuator inside MuJoCo: force and torque bookkeeping, the dispatcher, state."""

import copy
import math

import mujoco
import numpy as np
import pytest
from numpy.testing import assert_allclose

from forearm_sim import coupling, thesis
from forearm_sim import models as mjcf
from forearm_sim.errors import MuscleStateError
from forearm_sim.simulation import Rig


@pytest.fixture
def thumb():
    rig = Rig.thumb(load="medium", activation="isometric")
    yield rig
    rig.close()


@pytest.fixture
def wrist():
    rig = Rig.wrist(activation="isometric")
    yield rig
    rig.close()


def steps(rig, n, u, name="fpl"):
    with coupling.hill_callbacks():
        for _ in range(n):
            rig.data.ctrl[rig.muscles[name].state_id] = u
            mujoco.mj_step(rig.model, rig.data)
        mujoco.mj_forward(rig.model, rig.data)


@pytest.mark.parametrize("u", [0.3, 0.6, 1.0])
def test_isometric_steady_torque_is_act_fl_po_r(thumb, u):
    thumb.reset({"ip": thesis.FPL_OPTIMAL_ANGLE})
    thumb.lock("ip_lock", angle=thesis.FPL_OPTIMAL_ANGLE)
    steps(thumb, 3000, u)  # 1.5 s
    h = thumb.muscles["fpl"]
    p = h.muscle.params
    s = h.state(thumb.data)
    fl = h.muscle.force_length_factor(s.cc_length, h.mtu_length(thumb.data))
    expected = s.activation * fl * p.max_isometric_force * thesis.FPL_IP_MOMENT_ARM
    assert_allclose(s.activation, u, rtol=1e-6)
    assert_allclose(-thumb.lock_torque("ip"), expected, rtol=2e-3)  # the lock's reading


def test_force_reaches_mujoco_and_torque_is_force_times_moment_arm(wrist):
    wrist.reset()
    wrist.lock("flexion_lock", angle=0.0)
    wrist.lock("deviation_lock", angle=0.0)
    steps(wrist, 400, 0.5, name="ecrb")
    m, d, h = wrist.model, wrist.data, wrist.muscles["ecrb"]
    f = h.force(d)
    assert f > 10
    assert_allclose(d.actuator_force[h.force_id], -f, rtol=1e-12)
    assert_allclose(d.sensordata[m.sensor("ecrb_force").adr[0]], -f, rtol=1e-12)
    torques = coupling.joint_torques(m, d, h)
    assert_allclose(d.qfrc_actuator, torques, rtol=1e-9, atol=1e-12)
    fe, dev = wrist.joint("flexion")[1], wrist.joint("deviation")[1]
    assert_allclose(torques[[fe, dev]], -f * np.array([15.0e-3, 11.7e-3]), rtol=1e-3)


def test_forward_and_extra_callbacks_do_not_integrate_twice(thumb):
    thumb.reset({"ip": 0.3})
    a = copy.copy(thumb.data)
    with coupling.hill_callbacks():
        for _ in range(200):
            for d in (thumb.data, a):
                d.ctrl[thumb.muscles["fpl"].state_id] = 0.7
            mujoco.mj_step(thumb.model, thumb.data)
            mujoco.mj_step(thumb.model, a)
            for _ in range(3):  # extra forwards and callbacks on one copy only
                mujoco.mj_forward(thumb.model, a)
                coupling.refresh(thumb.model, a)
    np.testing.assert_array_equal(a.act, thumb.data.act)
    np.testing.assert_array_equal(a.qpos, thumb.data.qpos)


def test_rk4_combines_slopes_without_double_counting(thumb):
    def run(integrator):
        thumb.reset({"ip": thesis.FPL_OPTIMAL_ANGLE})
        thumb.lock("ip_lock", angle=thesis.FPL_OPTIMAL_ANGLE)
        thumb.model.opt.integrator = integrator
        steps(thumb, 400, 1.0)
        return thumb.muscles["fpl"].state(thumb.data), thumb.muscles["fpl"].force(thumb.data)

    (s_e, f_e), (s_r, f_r) = (
        run(mujoco.mjtIntegrator.mjINT_EULER),
        run(mujoco.mjtIntegrator.mjINT_RK4),
    )
    # Four stages counted as four steps would leave activation near 1 at once.
    assert abs(s_r.activation - s_e.activation) < 2e-3
    assert_allclose(f_r, f_e, rtol=0.02)


def test_state_is_restored_by_get_set_state_and_copies(thumb):
    thumb.reset({"ip": 0.2})
    steps(thumb, 100, 0.8)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    saved = np.empty(mujoco.mj_stateSize(thumb.model, spec))
    mujoco.mj_getState(thumb.model, thumb.data, saved, spec)
    clone = copy.copy(thumb.data)
    steps(thumb, 150, 0.8)
    after = thumb.data.act.copy(), thumb.data.qpos.copy()
    mujoco.mj_setState(thumb.model, thumb.data, saved, spec)
    steps(thumb, 150, 0.8)
    np.testing.assert_array_equal(thumb.data.act, after[0])
    np.testing.assert_array_equal(thumb.data.qpos, after[1])
    with coupling.hill_callbacks():
        for _ in range(150):
            mujoco.mj_step(thumb.model, clone)
    np.testing.assert_array_equal(clone.act, after[0])


def test_two_models_in_one_process_do_not_disturb_each_other(thumb, wrist):
    def solo(rig, name, u, n=300):
        rig.reset()
        steps(rig, n, u, name)
        return rig.data.act.copy()

    t_solo, w_solo = solo(thumb, "fpl", 0.9), solo(wrist, "ecrb", 0.4)
    thumb.reset()
    wrist.reset()
    with coupling.hill_callbacks():
        for _ in range(300):
            thumb.data.ctrl[thumb.muscles["fpl"].state_id] = 0.9
            wrist.data.ctrl[wrist.muscles["ecrb"].state_id] = 0.4
            mujoco.mj_step(thumb.model, thumb.data)
            mujoco.mj_step(wrist.model, wrist.data)
    np.testing.assert_array_equal(thumb.data.act, t_solo)
    np.testing.assert_array_equal(wrist.data.act, w_solo)


def test_exception_in_callback_reaches_caller(thumb):
    thumb.reset()
    thumb.data.ctrl[thumb.muscles["fpl"].state_id] = math.nan
    with (
        coupling.hill_callbacks(),
        pytest.raises(
            ValueError, match=r"stimulation of fpl must be finite and within \[0, 1\], got nan"
        ),
    ):
        mujoco.mj_step(thumb.model, thumb.data)
    thumb.data.ctrl[thumb.muscles["fpl"].state_id] = 0.5
    thumb.data.act[thumb.muscles["fpl"].act_adr[1]] = -0.01
    with (
        coupling.hill_callbacks(),
        pytest.raises(MuscleStateError, match="impossible state.*cc_length=-0.01"),
    ):
        mujoco.mj_step(thumb.model, thumb.data)


def test_removal_restores_previous_callback_and_foreign_models_reach_it(thumb):
    calls = []

    def previous(m, d):
        calls.append(m._address)

    other = mjcf.load_thumb()  # not attached (compiled before: compiling runs callbacks)
    od = mujoco.MjData(other)
    mujoco.set_mjcb_control(previous)
    try:
        with coupling.hill_callbacks():
            with coupling.hill_callbacks():  # nested: one installation
                assert mujoco.get_mjcb_control() is not previous
            mujoco.mj_step(other, od)
        assert calls == [other._address]
        assert mujoco.get_mjcb_control() is previous
    finally:
        mujoco.set_mjcb_control(None)


def test_just_reset_muscle_is_inert(thumb):
    mujoco.mj_resetData(thumb.model, thumb.data)
    with coupling.hill_callbacks():
        for _ in range(10):
            mujoco.mj_step(thumb.model, thumb.data)
    assert np.all(thumb.data.act == 0.0)
    assert thumb.data.actuator_force[thumb.muscles["fpl"].force_id] == 0.0


def test_new_stimulation_reaches_the_first_substep_in_both_legacy_modes():
    from forearm_sim.tasks import thumb as thumb_task

    from forearm_sim.activation import activation_step

    for legacy in (True, False):
        physics = thumb_task.make_physics("medium")
        physics.legacy_step = legacy
        physics.reset()
        physics.initialize_muscles(0.0)
        physics.forward()  # the callback runs here with u = 0
        physics.set_stimulation("fpl", 1.0)
        physics.step()
        h = physics.muscles()[0]
        p = h.muscle.activation
        expected = activation_step(0.0, 1.0, physics.model.opt.timestep, p.tau_rise, p.tau_fall)
        assert_allclose(
            h.state(physics.data.ptr).activation,
            expected,
            rtol=1e-12,
            err_msg=f"legacy_step={legacy}",
        )


def test_attach_rejects_models_without_the_actuators():
    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><site name="a"/><body><joint name="j"/><geom size="0.1"/>'
        '<site name="b" pos="0 0 1"/></body></worldbody>'
        '<tendon><spatial name="x"><site site="a"/><site site="b"/></spatial></tendon>'
        '<actuator><motor name="x" tendon="x"/></actuator></mujoco>'
    )
    from forearm_sim.musculotendon import Musculotendon
    from forearm_sim.parameters import fpl

    with pytest.raises(ValueError, match="model has no actuator 'x_activation'"):
        coupling.attach(model, {"x": Musculotendon(fpl())}, reference_qpos={})

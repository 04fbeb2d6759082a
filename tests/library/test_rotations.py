"""Rotations against SciPy; the rigid body against analytic motions."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import CoordinateRotation, CoordinateRotationConversion, RigidBody

RNG = np.random.default_rng(0)
ROTATIONS = Rotation.random(6, random_state=1)
RPY = np.array([[0.1, -0.4, 2.5], [-2.0, 1.2, -0.3], [0.0, 0.0, 0.0], [3.0, -1.4, 1.0]])


def feed(block, *values):
    for port, value in zip(block.input_ports, values):
        port.fix_value(jnp.asarray(value))
    return np.asarray(block.output_ports[0].eval(block.create_context()))


def scalar_first(r: Rotation) -> np.ndarray:
    x, y, z, w = r.as_quat()
    q = np.array([w, x, y, z])
    return q if w >= 0 else -q


def test_coordinate_rotation_matches_scipy_for_each_representation():
    v = RNG.normal(size=3)
    quat = CoordinateRotation("quaternion")
    rpy = CoordinateRotation("roll_pitch_yaw")
    dcm = CoordinateRotation("DCM", inverse=True)
    for r in ROTATIONS:
        np.testing.assert_allclose(feed(quat, v, scalar_first(r)), r.apply(v), atol=1e-12)
        np.testing.assert_allclose(feed(dcm, v, r.as_matrix()), r.inv().apply(v), atol=1e-12)
    for angles in RPY:
        r = Rotation.from_euler("ZYX", angles[::-1])
        np.testing.assert_allclose(feed(rpy, v, angles), r.apply(v), atol=1e-12)


def test_coordinate_rotation_from_a_parameter():
    angles = np.array([0.3, -0.2, 1.1])
    block = CoordinateRotation("roll_pitch_yaw", enable_external_rotation_definition=False, roll_pitch_yaw=angles)
    assert len(block.input_ports) == 1
    v = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(feed(block, v), Rotation.from_euler("ZYX", angles[::-1]).apply(v), atol=1e-12)
    ctx = block.create_context().with_parameter("roll_pitch_yaw", np.zeros(3))
    np.testing.assert_allclose(block.output_ports[0].eval(ctx), v, atol=1e-12)


def test_rotation_conversions_match_scipy():
    to_rpy = CoordinateRotationConversion("quaternion_to_RPY")
    to_dcm = CoordinateRotationConversion("quaternion_to_DCM")
    rpy_q = CoordinateRotationConversion("RPY_to_quaternion")
    rpy_dcm = CoordinateRotationConversion("RPY_to_DCM")
    dcm_q = CoordinateRotationConversion("DCM_to_quaternion")
    dcm_rpy = CoordinateRotationConversion("DCM_to_RPY")
    for r in ROTATIONS:
        q, R, angles = scalar_first(r), r.as_matrix(), r.as_euler("ZYX")[::-1]
        np.testing.assert_allclose(feed(to_rpy, q), angles, atol=1e-10)
        np.testing.assert_allclose(feed(to_dcm, q), R, atol=1e-12)
        np.testing.assert_allclose(feed(rpy_q, angles), q, atol=1e-10)
        np.testing.assert_allclose(feed(rpy_dcm, angles), R, atol=1e-10)
        np.testing.assert_allclose(feed(dcm_q, R), q, atol=1e-10)
        np.testing.assert_allclose(feed(dcm_rpy, R), angles, atol=1e-10)
    # Each of Shepperd's four branches (largest pivot: trace, R00, R11, R22).
    for axis in np.eye(3):
        r = Rotation.from_rotvec(3.0 * axis)
        np.testing.assert_allclose(feed(dcm_q, r.as_matrix()), scalar_first(r), atol=1e-12)


def simulate_body(body, force, torque, t_end):
    builder = jx.DiagramBuilder()
    f = builder.add(jx.library.Constant(jnp.asarray(force, float), name="f"))
    tau = builder.add(jx.library.Constant(jnp.asarray(torque, float), name="tau"))
    builder.add(body)
    builder.connect(f.output_ports[0], body.input_ports[0])
    builder.connect(tau.output_ports[0], body.input_ports[1])
    diagram = builder.build()
    opts = jx.SimulatorOptions(rtol=1e-11, atol=1e-12)
    signals = {name: body.get_output_port(name) for name in ("position", "orientation", "velocity",
                                                               "angular_velocity")}
    return jx.simulate(diagram, diagram.create_context(), (0.0, t_end), options=opts, recorded_signals=signals)


@pytest.mark.parametrize("orientation", [[0.1, 0.2, 0.3], list(scalar_first(Rotation.from_euler("ZYX", [0.3, 0.2, 0.1])))])
def test_rigid_body_constant_force_without_rotation(orientation):
    g = np.array([0.0, 0.0, -9.81])
    F, m, t = np.array([1.0, -2.0, 3.0]), 2.0, 1.5
    p0, v0 = np.array([1.0, 0.0, -1.0]), np.array([0.5, 0.2, 3.0])
    body = RigidBody(p0, orientation, v0, np.zeros(3), mass=m, gravity_vector=g)
    res = simulate_body(body, F, np.zeros(3), t)
    R = Rotation.from_euler("ZYX", [0.3, 0.2, 0.1]).as_matrix()
    a = R @ F / m + g
    np.testing.assert_allclose(res.outputs["position"][-1], p0 + v0 * t + 0.5 * a * t ** 2, atol=1e-9)
    np.testing.assert_allclose(res.outputs["velocity"][-1], v0 + a * t, atol=1e-9)
    np.testing.assert_allclose(res.outputs["orientation"][-1], orientation, atol=1e-12)


def test_rigid_body_torque_free_axisymmetric_spin():
    I1, I3 = 2.0, 0.5
    J = np.diag([I1, I1, I3])
    a, c = 0.4, 2.0
    w0 = np.array([a, 0.0, c])
    angles0 = np.array([0.1, 0.2, -0.3])
    q0 = scalar_first(Rotation.from_euler("ZYX", angles0[::-1]))
    t_end = 2.0
    quat_res = simulate_body(RigidBody(np.zeros(3), q0, np.zeros(3), w0, inertia_matrix=J), np.zeros(3),
                             np.zeros(3), t_end)
    euler_res = simulate_body(RigidBody(np.zeros(3), angles0, np.zeros(3), w0, inertia_matrix=J), np.zeros(3),
                              np.zeros(3), t_end)
    omega = (I3 - I1) / I1 * c
    for res in (quat_res, euler_res):
        t, w = res.time, res.outputs["angular_velocity"]
        expected = np.stack([a * np.cos(omega * t), a * np.sin(omega * t), c * np.ones_like(t)], axis=1)
        np.testing.assert_allclose(w, expected, atol=1e-8)
    # Angular momentum is constant in the world frame; both representations give the same attitude.
    L0 = Rotation.from_euler("ZYX", angles0[::-1]).as_matrix() @ J @ w0
    q = quat_res.outputs["orientation"]
    for k in range(0, len(q), max(1, len(q) // 10)):
        R = Rotation.from_quat(np.r_[q[k, 1:], q[k, 0]]).as_matrix()
        np.testing.assert_allclose(R @ J @ quat_res.outputs["angular_velocity"][k], L0, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    R_quat = Rotation.from_quat(np.r_[q[-1, 1:], q[-1, 0]]).as_matrix()
    R_euler = Rotation.from_euler("ZYX", euler_res.outputs["orientation"][-1][::-1]).as_matrix()
    np.testing.assert_allclose(R_quat, R_euler, atol=1e-8)


def test_rigid_body_external_mass_and_derivative_outputs():
    body = RigidBody(np.zeros(3), [1.0, 0, 0, 0], np.zeros(3), np.zeros(3), enable_external_mass=True,
                     enable_output_state_derivatives=True, gravity_vector=[0, 0, -9.81])
    names = [p.name for p in body.input_ports]
    assert names == ["force", "torque", "mass"]
    body.input_ports[0].fix_value(jnp.array([4.0, 0.0, 0.0]))
    body.input_ports[1].fix_value(jnp.zeros(3))
    body.input_ports[2].fix_value(2.0)
    ctx = body.create_context()
    np.testing.assert_allclose(body.get_output_port("velocity_dot").eval(ctx), [2.0, 0.0, -9.81])
    np.testing.assert_allclose(body.get_output_port("orientation_dot").eval(ctx), np.zeros(4))


def test_rotation_errors_are_explicit():
    with pytest.raises(ParameterError, match=r"rotation_type='euler' is not one of"):
        CoordinateRotation("euler")
    with pytest.raises(ParameterError, match="give roll_pitch_yaw"):
        CoordinateRotation("roll_pitch_yaw", enable_external_rotation_definition=False)
    with pytest.raises(ParameterError, match="quaternion is given but the rotation is the external input"):
        CoordinateRotation("quaternion", quaternion=[1, 0, 0, 0])
    with pytest.raises(ParameterError, match="conversion_type='a_to_b' is not one of"):
        CoordinateRotationConversion("a_to_b")
    with pytest.raises(ParameterError, match=r"initial_orientation has shape \(2,\)"):
        RigidBody(np.zeros(3), [1.0, 0.0], np.zeros(3), np.zeros(3))


def test_coordinate_rotation_gradient_matches_finite_differences():
    import jax

    block = CoordinateRotation("roll_pitch_yaw", enable_external_rotation_definition=False,
                               roll_pitch_yaw=[0.3, -0.2, 1.1])
    block.input_ports[0].fix_value(jnp.array([1.0, 2.0, 3.0]))
    ctx = block.create_context()

    def first_component(angles):
        return block.output_ports[0].eval(ctx.with_parameter("roll_pitch_yaw", angles))[0]

    angles = jnp.array([0.3, -0.2, 1.1])
    grad = jax.grad(first_component)(angles)
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1e-6
        fd = (first_component(angles + e) - first_component(angles - e)) / 2e-6
        assert float(grad[k]) == pytest.approx(float(fd), rel=1e-6, abs=1e-9)

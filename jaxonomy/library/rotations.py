"""Rotations and 6-DOF rigid-body motion.

Conventions, used by every block here:

- A quaternion is `[w, x, y, z]` (scalar first, Hamilton product) of unit norm.
- A rotation (DCM) `R` maps body-frame coordinates to world-frame coordinates:
  `v_world = R @ v_body`.
- Roll-pitch-yaw `[phi, theta, psi]` are the aerospace Z-Y-X (intrinsic) angles:
  `R = Rz(psi) @ Ry(theta) @ Rx(phi)` (SciPy: `Rotation.from_euler("ZYX", [psi, theta, phi])`).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np

from ..framework.errors import ParameterError, ShapeError
from ..framework.leaf_system import LeafSystem
from ..framework.metadata import ParamDoc, PortDoc, block_info

__all__ = ["CoordinateRotation", "CoordinateRotationConversion", "RigidBody"]


# -- conversions (pure functions of arrays) -------------------------------------------
def quaternion_product(p, q):
    pw, px, py, pz = p[0], p[1], p[2], p[3]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return jnp.stack([
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ])


def quaternion_to_dcm(q):
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rpy_to_dcm(rpy):
    phi, theta, psi = rpy[0], rpy[1], rpy[2]
    cf, sf, ct, st, cp, sp = jnp.cos(phi), jnp.sin(phi), jnp.cos(theta), jnp.sin(theta), jnp.cos(psi), jnp.sin(psi)
    return jnp.array([
        [ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
        [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
        [-st, sf * ct, cf * ct],
    ])


def dcm_to_rpy(R):
    theta = -jnp.arcsin(jnp.clip(R[2, 0], -1.0, 1.0))
    return jnp.stack([jnp.arctan2(R[2, 1], R[2, 2]), theta, jnp.arctan2(R[1, 0], R[0, 0])])


def rpy_to_quaternion(rpy):
    hf, ht, hp = rpy[0] / 2, rpy[1] / 2, rpy[2] / 2
    cf, sf, ct, st, cp, sp = jnp.cos(hf), jnp.sin(hf), jnp.cos(ht), jnp.sin(ht), jnp.cos(hp), jnp.sin(hp)
    q = jnp.stack([
        cf * ct * cp + sf * st * sp,
        sf * ct * cp - cf * st * sp,
        cf * st * cp + sf * ct * sp,
        cf * ct * sp - sf * st * cp,
    ])
    return q * jnp.where(q[0] < 0, -1.0, 1.0)


def quaternion_to_rpy(q):
    q = q / jnp.linalg.norm(q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack([
        jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
        jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0)),
        jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
    ])


def dcm_to_quaternion(R):
    """Shepperd's method: the branch with the largest pivot, written branch-free for JAX."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    pivots = jnp.stack([tr, R[0, 0], R[1, 1], R[2, 2]])
    k = jnp.argmax(pivots)
    s = 2 * jnp.sqrt(jnp.maximum(1.0 + 2 * pivots - tr, 1e-300))  # 4 * (the pivot component)
    candidates = jnp.stack([
        jnp.stack([s[0] / 4, (R[2, 1] - R[1, 2]) / s[0], (R[0, 2] - R[2, 0]) / s[0], (R[1, 0] - R[0, 1]) / s[0]]),
        jnp.stack([(R[2, 1] - R[1, 2]) / s[1], s[1] / 4, (R[0, 1] + R[1, 0]) / s[1], (R[0, 2] + R[2, 0]) / s[1]]),
        jnp.stack([(R[0, 2] - R[2, 0]) / s[2], (R[0, 1] + R[1, 0]) / s[2], s[2] / 4, (R[1, 2] + R[2, 1]) / s[2]]),
        jnp.stack([(R[1, 0] - R[0, 1]) / s[3], (R[0, 2] + R[2, 0]) / s[3], (R[1, 2] + R[2, 1]) / s[3], s[3] / 4]),
    ])
    q = candidates[k]
    q = q * jnp.where(q[0] < 0, -1.0, 1.0)
    return q / jnp.linalg.norm(q)


_CONVERSIONS = {
    "quaternion_to_rpy": (quaternion_to_rpy, 4),
    "quaternion_to_dcm": (quaternion_to_dcm, 4),
    "rpy_to_quaternion": (rpy_to_quaternion, 3),
    "rpy_to_dcm": (rpy_to_dcm, 3),
    "dcm_to_quaternion": (dcm_to_quaternion, (3, 3)),
    "dcm_to_rpy": (dcm_to_rpy, (3, 3)),
}

_ROTATION_TYPES = {"quaternion": "quaternion", "roll_pitch_yaw": "roll_pitch_yaw", "rpy": "roll_pitch_yaw",
                   "dcm": "dcm", "direction_cosine_matrix": "dcm"}
_ROTATION_SHAPES = {"quaternion": (4,), "roll_pitch_yaw": (3,), "dcm": (3, 3)}
_TO_DCM = {"quaternion": quaternion_to_dcm, "roll_pitch_yaw": rpy_to_dcm, "dcm": lambda R: R}


def _check_shape(label: str, what: str, value, shape) -> None:
    if tuple(jnp.shape(value)) != tuple(shape):
        raise ShapeError(f"{label}: {what} must have shape {tuple(shape)}, got {tuple(jnp.shape(value))}")


@block_info(
    category="physics",
    summary="Rotates a 3-vector by a quaternion, roll-pitch-yaw angles or a direction cosine matrix.",
    description=(
        "y = R @ v, or R.T @ v with inverse=True, where R maps body to world coordinates. Quaternions are "
        "[w, x, y, z]; roll-pitch-yaw are Z-Y-X angles [phi, theta, psi] in radians (R = Rz(psi) Ry(theta) "
        "Rx(phi)). The rotation comes from the second input when enable_external_rotation_definition is "
        "True, otherwise from the parameter that matches rotation_type."
    ),
    parameters={
        "rotation_type": ParamDoc("How the rotation is given.", choices=("quaternion", "roll_pitch_yaw", "DCM"),
                                  type="str"),
        "enable_external_rotation_definition": "True: the rotation is the `rotation` input; False: a parameter.",
        "quaternion": ParamDoc("[w, x, y, z] when rotation_type='quaternion' and the rotation is a parameter.",
                               type="array"),
        "roll_pitch_yaw": ParamDoc("[phi, theta, psi] when rotation_type='roll_pitch_yaw' and the rotation is a "
                                   "parameter.", unit="rad", type="array"),
        "direction_cosine_matrix": ParamDoc("3x3 matrix when rotation_type='DCM' and the rotation is a parameter.",
                                            type="array"),
        "inverse": "Apply the inverse rotation (world to body).",
    },
    inputs=[PortDoc("vector", "The vector v.", shape="(3,)"),
            PortDoc("rotation", "Quaternion (4,), roll-pitch-yaw (3,) or DCM (3, 3); only with "
                                "enable_external_rotation_definition.", shape="(4,)")],
    outputs=[PortDoc("out_0", "The rotated vector.", shape="(3,)")],
    example="CoordinateRotation('roll_pitch_yaw', enable_external_rotation_definition=False, "
            "roll_pitch_yaw=[0.1, 0.2, 0.3])",
    example_args={"rotation_type": "quaternion"},
)
class CoordinateRotation(LeafSystem):
    def __init__(self, rotation_type: str, enable_external_rotation_definition: bool = True, quaternion=None,
                 roll_pitch_yaw=None, direction_cosine_matrix=None, inverse: bool = False, **kwargs):
        super().__init__(**kwargs)
        label = f"CoordinateRotation '{self.name}'"
        kind = _ROTATION_TYPES.get(str(rotation_type).lower())
        if kind is None:
            raise ParameterError(f"{label}: rotation_type={rotation_type!r} is not one of "
                                 "['quaternion', 'roll_pitch_yaw', 'DCM']")
        self._label, self._kind, self._external, self._inverse = label, kind, bool(enable_external_rotation_definition), bool(inverse)
        self.declare_static_parameters(rotation_type=kind, inverse=self._inverse,
                                       enable_external_rotation_definition=self._external)
        given = {"quaternion": quaternion, "roll_pitch_yaw": roll_pitch_yaw, "dcm": direction_cosine_matrix}
        names = {"quaternion": "quaternion", "roll_pitch_yaw": "roll_pitch_yaw", "dcm": "direction_cosine_matrix"}
        for k, value in given.items():
            if value is not None and (k != kind or self._external):
                why = "the rotation is the external input" if self._external else f"rotation_type is {kind!r}"
                raise ParameterError(f"{label}: {names[k]} is given but {why}; drop it")
        self.declare_input_port("vector")
        if self._external:
            self.declare_input_port("rotation")
        else:
            value = given[kind]
            if value is None:
                raise ParameterError(f"{label}: with enable_external_rotation_definition=False, give {names[kind]}")
            value = np.asarray(value, dtype=float)
            _check_shape(label, names[kind], value, _ROTATION_SHAPES[kind])
            self.declare_dynamic_parameter(names[kind], value)
        self._param = names[kind]
        self.declare_output_port(self._output, requires_inputs=True)

    def _output(self, time, state, v, *rotation, **params):
        rot = rotation[0] if self._external else params[self._param]
        _check_shape(self._label, "the vector", v, (3,))
        _check_shape(self._label, "the rotation", rot, _ROTATION_SHAPES[self._kind])
        R = _TO_DCM[self._kind](jnp.asarray(rot))
        return (R.T if self._inverse else R) @ v


@block_info(
    category="physics",
    summary="Converts between quaternions, roll-pitch-yaw angles and direction cosine matrices.",
    description=(
        "conversion_type is '<from>_to_<to>' with <from>, <to> among quaternion ([w, x, y, z]), RPY "
        "(Z-Y-X angles [phi, theta, psi], rad) and DCM (3x3, body to world). Quaternions come out with w >= 0; "
        "angles with theta in [-pi/2, pi/2]."
    ),
    parameters={
        "conversion_type": ParamDoc("The conversion.", type="str", choices=(
            "quaternion_to_RPY", "quaternion_to_DCM", "RPY_to_quaternion", "RPY_to_DCM", "DCM_to_quaternion",
            "DCM_to_RPY")),
    },
    inputs=[PortDoc("in_0", "The rotation to convert.", shape="(4,)")],
    outputs=[PortDoc("out_0", "The same rotation in the target form.")],
    example="CoordinateRotationConversion('quaternion_to_RPY')",
    example_args={"conversion_type": "quaternion_to_RPY"},
)
class CoordinateRotationConversion(LeafSystem):
    def __init__(self, conversion_type: str, **kwargs):
        super().__init__(**kwargs)
        key = str(conversion_type).lower()
        if key not in _CONVERSIONS:
            raise ParameterError(
                f"CoordinateRotationConversion '{self.name}': conversion_type={conversion_type!r} is not one of "
                "['quaternion_to_RPY', 'quaternion_to_DCM', 'RPY_to_quaternion', 'RPY_to_DCM', "
                "'DCM_to_quaternion', 'DCM_to_RPY']"
            )
        self._fn, shape = _CONVERSIONS[key]
        self._shape = (shape,) if isinstance(shape, int) else shape
        self.declare_static_parameter("conversion_type", key)
        self.declare_input_port()
        self.declare_output_port(self._output, requires_inputs=True)

    def _output(self, time, state, u, **params):
        _check_shape(f"CoordinateRotationConversion '{self.name}'", "the input", u, self._shape)
        return self._fn(jnp.asarray(u))


def _euler_rates(rpy, omega):
    """[phi', theta', psi'] from body rates omega (singular at theta = +-pi/2)."""
    phi, theta = rpy[0], rpy[1]
    sf, cf, tt, ct = jnp.sin(phi), jnp.cos(phi), jnp.tan(theta), jnp.cos(theta)
    E = jnp.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])
    return E @ omega


# Pulls |q| back to 1 at this rate (1/s); the exact dynamics keep |q| = 1, so it only removes drift.
_QUATERNION_STABILISATION = 1.0


@block_info(
    category="physics",
    summary="6-DOF rigid body: position, orientation, velocity and body rates under body forces and torques.",
    description=(
        "State [p, orientation, v, w]: p and v in the world frame, w (angular velocity) in the body frame. "
        "The orientation is a quaternion [w, x, y, z] when initial_orientation has 4 entries, or roll-pitch-yaw "
        "Z-Y-X angles (rad, singular at pitch = +-pi/2) when it has 3. Dynamics: p' = v, "
        "m v' = R(q) F + m g, J w' = tau - w x (J w), with the force F and torque tau given in the body frame, "
        "R the body-to-world rotation and g the gravity vector in the world frame. Mass and inertia are "
        "parameters or inputs (their rates of change are not modelled)."
    ),
    parameters={
        "initial_position": ParamDoc("p(0), world frame.", unit="m", type="array"),
        "initial_orientation": ParamDoc("Quaternion [w, x, y, z] (4 entries) or roll-pitch-yaw (3 entries, rad) "
                                        "at t0; also picks the state representation.", type="array"),
        "initial_velocity": ParamDoc("v(0), world frame.", unit="m/s", type="array"),
        "initial_angular_velocity": ParamDoc("w(0), body frame.", unit="rad/s", type="array"),
        "enable_external_mass": "Read the mass from the `mass` input instead of the parameter.",
        "mass": ParamDoc("Mass (when not an input).", unit="kg"),
        "enable_external_inertia_matrix": "Read the inertia from the `inertia` input instead of the parameter.",
        "inertia_matrix": ParamDoc("3x3 inertia about the centre of mass, body frame (when not an input).",
                                   unit="kg*m^2", type="array"),
        "enable_output_state_derivatives": "Add outputs with p', the orientation's derivative, v' and w'.",
        "gravity_vector": ParamDoc("Gravitational acceleration, world frame (e.g. [0, 0, -9.81]).", unit="m/s^2",
                                   type="array"),
    },
    inputs=[
        PortDoc("force", "Applied force F, body frame.", shape="(3,)"),
        PortDoc("torque", "Applied torque tau about the centre of mass, body frame.", shape="(3,)"),
        PortDoc("mass", "Mass (only with enable_external_mass).", shape="()"),
        PortDoc("inertia", "Inertia matrix (only with enable_external_inertia_matrix).", shape="(3, 3)"),
    ],
    outputs=[
        PortDoc("position", "p, world frame.", shape="(3,)"),
        PortDoc("orientation", "Unit quaternion (4,) or roll-pitch-yaw (3,).", shape="(4,)"),
        PortDoc("velocity", "v, world frame.", shape="(3,)"),
        PortDoc("angular_velocity", "w, body frame.", shape="(3,)"),
        PortDoc("position_dot", "p' (only with enable_output_state_derivatives).", shape="(3,)"),
        PortDoc("orientation_dot", "Derivative of the orientation state.", shape="(4,)"),
        PortDoc("velocity_dot", "v', world frame.", shape="(3,)"),
        PortDoc("angular_velocity_dot", "w', body frame.", shape="(3,)"),
    ],
    example="RigidBody([0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 1.0], gravity_vector=[0, 0, -9.81])",
    example_args={"initial_position": [0.0, 0.0, 0.0], "initial_orientation": [1.0, 0.0, 0.0, 0.0],
                  "initial_velocity": [0.0, 0.0, 0.0], "initial_angular_velocity": [0.0, 0.0, 1.0]},
)
class RigidBody(LeafSystem):
    def __init__(self, initial_position: Any, initial_orientation: Any, initial_velocity: Any,
                 initial_angular_velocity: Any, enable_external_mass: bool = False, mass: float = 1.0,
                 enable_external_inertia_matrix: bool = False, inertia_matrix: Any = np.eye(3),
                 enable_output_state_derivatives: bool = False, gravity_vector: Any = np.zeros(3), **kwargs):
        super().__init__(**kwargs)
        label = f"RigidBody '{self.name}'"
        vecs = {"initial_position": initial_position, "initial_velocity": initial_velocity,
                "initial_angular_velocity": initial_angular_velocity, "gravity_vector": gravity_vector}
        for name, value in vecs.items():
            _check_shape(label, name, np.asarray(value, dtype=float), (3,))
        orient = np.asarray(initial_orientation, dtype=float)
        if orient.shape not in ((4,), (3,)):
            raise ParameterError(f"{label}: initial_orientation has shape {orient.shape}; give a quaternion "
                                 "[w, x, y, z] (4,) or roll-pitch-yaw angles (3,)")
        if orient.shape == (4,):
            norm = np.linalg.norm(orient)
            if not norm > 0:
                raise ParameterError(f"{label}: initial_orientation={orient.tolist()} is a zero quaternion")
            orient = orient / norm
        self._quaternion = orient.shape == (4,)
        self._no = orient.size
        self._external_mass = bool(enable_external_mass)
        self._external_inertia = bool(enable_external_inertia_matrix)
        self.declare_static_parameters(enable_external_mass=self._external_mass,
                                       enable_external_inertia_matrix=self._external_inertia,
                                       enable_output_state_derivatives=bool(enable_output_state_derivatives))
        if not self._external_mass:
            if not float(mass) > 0:
                raise ParameterError(f"{label}: mass={mass} must be positive")
            self.declare_dynamic_parameter("mass", float(mass))
        if not self._external_inertia:
            J = np.asarray(inertia_matrix, dtype=float)
            _check_shape(label, "inertia_matrix", J, (3, 3))
            self.declare_dynamic_parameter("inertia_matrix", J)
        self.declare_dynamic_parameter("gravity_vector", np.asarray(gravity_vector, dtype=float))
        self.declare_input_port("force")
        self.declare_input_port("torque")
        if self._external_mass:
            self.declare_input_port("mass")
        if self._external_inertia:
            self.declare_input_port("inertia")
        x0 = np.concatenate([np.asarray(initial_position, float), orient, np.asarray(initial_velocity, float),
                             np.asarray(initial_angular_velocity, float)])
        self.declare_continuous_state(default_value=x0, ode=self._ode)
        no = self._no
        self.declare_output_port(lambda t, s, *u, **p: s.continuous_state[0:3], name="position",
                                 requires_inputs=False)
        self.declare_output_port(self._orientation, name="orientation", requires_inputs=False)
        self.declare_output_port(lambda t, s, *u, **p: s.continuous_state[3 + no:6 + no], name="velocity",
                                 requires_inputs=False)
        self.declare_output_port(lambda t, s, *u, **p: s.continuous_state[6 + no:9 + no], name="angular_velocity",
                                 requires_inputs=False)
        if enable_output_state_derivatives:
            pieces = [(0, 3, "position_dot"), (3, 3 + no, "orientation_dot"), (3 + no, 6 + no, "velocity_dot"),
                      (6 + no, 9 + no, "angular_velocity_dot")]
            for a, b, name in pieces:
                self.declare_output_port(self._derivative_slice(a, b), name=name, requires_inputs=True)

    def _orientation(self, time, state, *inputs, **params):
        o = state.continuous_state[3:3 + self._no]
        return o / jnp.linalg.norm(o) if self._quaternion else o

    def _mass_inertia(self, inputs, params):
        k = 2
        if self._external_mass:
            m, k = jnp.reshape(inputs[k], ()), k + 1
        else:
            m = params["mass"]
        J = inputs[k] if self._external_inertia else params["inertia_matrix"]
        return m, J

    def _ode(self, time, state, force, torque, *extra, **params):
        x = state.continuous_state
        no = self._no
        o, v, w = x[3:3 + no], x[3 + no:6 + no], x[6 + no:9 + no]
        m, J = self._mass_inertia((force, torque) + extra, params)
        if self._quaternion:
            R = quaternion_to_dcm(o)
            n2 = jnp.dot(o, o)
            o_dot = 0.5 * quaternion_product(o, jnp.concatenate([jnp.zeros(1), w])) \
                + _QUATERNION_STABILISATION * (1.0 - n2) * o
        else:
            R = rpy_to_dcm(o)
            o_dot = _euler_rates(o, w)
        v_dot = R @ force / m + params["gravity_vector"]
        w_dot = jnp.linalg.solve(J, torque - jnp.cross(w, J @ w))
        return jnp.concatenate([v, o_dot, v_dot, w_dot])

    def _derivative_slice(self, a: int, b: int):
        def output(time, state, *inputs, **params):
            return self._ode(time, state, *inputs, **params)[a:b]

        return output

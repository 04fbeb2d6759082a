"""Nonlinear MPC blocks: a torque-limited pendulum swung up and held upright."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library import DirectShootingNMPC, DirectTranscriptionNMPC, HermiteSimpsonNMPC, catalog
from jaxonomy.library.base import SourceBlock

U_MAX = 4.0  # below m g l = 9.81: the controller has to pump energy in over several swings


class Pendulum(jx.LeafSystem):
    """theta'' = -9.81 sin(theta) - 0.1 theta' + u, starting at rest hanging down."""

    def __init__(self, x0=(0.0, 0.0), **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=jnp.asarray(x0, jnp.float64), ode=self._ode)
        self.declare_continuous_state_output()

    def _ode(self, t, state, u):
        th, w = state.continuous_state
        return jnp.array([w, -9.81 * jnp.sin(th) - 0.1 * w + jnp.reshape(u, (-1,))[0]])


COMMON = dict(Q=[1.0, 0.1], QN=[100.0, 10.0], R=[0.01], N=30, dt=0.1, lb_u=-U_MAX, ub_u=U_MAX, warm_start=True,
              u_optvars_0=[0.5], max_iter=20)


def closed_loop(controller, x0=(0.0, 0.0), t_end=7.0):
    b = jx.DiagramBuilder()
    plant = b.add(Pendulum(x0=x0, name="plant"))
    mpc = b.add(controller)
    x_ref = b.add(SourceBlock(lambda t: jnp.array([jnp.pi, 0.0]), name="x_ref"))
    u_ref = b.add(SourceBlock(lambda t: jnp.zeros(1), name="u_ref"))
    b.connect(plant.output_ports[0], mpc.input_ports[0])
    b.connect(x_ref.output_ports[0], mpc.input_ports[1])
    b.connect(u_ref.output_ports[0], mpc.input_ports[2])
    b.connect(mpc.output_ports[0], plant.input_ports[0])
    d = b.build()
    return jx.simulate(d, d.create_context(), (0.0, t_end),
                       recorded_signals={"x": plant.output_ports[0], "u": mpc.output_ports[0]})


@pytest.mark.parametrize("make", [
    lambda: DirectShootingNMPC(Pendulum(name="model"), nh=2, name="mpc", **COMMON),
    pytest.param(lambda: DirectTranscriptionNMPC(Pendulum(name="model"), nh=2, lb_x=[-10.0, -6.0],
                                                 ub_x=[10.0, 6.0], name="mpc", **COMMON), marks=pytest.mark.slow),
    pytest.param(lambda: HermiteSimpsonNMPC(Pendulum(name="model"), name="mpc", **COMMON), marks=pytest.mark.slow),
], ids=["shooting", "transcription", "hermite_simpson"])
def test_nmpc_swings_the_pendulum_up_within_five_seconds(make):
    res = closed_loop(make())
    th, w, u = res.outputs["x"][:, 0], res.outputs["x"][:, 1], res.outputs["u"][:, 0]
    late = res.time >= 5.0
    assert np.all(np.abs(th[late] - np.pi) < 0.1), np.abs(th[late] - np.pi).max()
    assert np.all(np.abs(w[late]) < 0.3)
    assert np.all(np.abs(u) <= U_MAX + 1e-8)
    # It really had to swing: the angle went the other way first, and the limit was used.
    assert th.min() < -0.1 and np.abs(u).max() > U_MAX - 1e-6
    # Unconstrained, the rate peaks above 4 rad/s (test_state_bounds_hold_in_closed_loop caps it).
    assert np.abs(w).max() > 4.2


def test_state_bounds_hold_in_closed_loop():
    # From 0.3 rad below upright, rising with the rate capped at 0.3 rad/s (unconstrained it peaks higher).
    kw = dict(COMMON, Q=[10.0, 0.1], warm_start=True)
    runs = {ub: closed_loop(DirectTranscriptionNMPC(Pendulum(name="model"), nh=2, lb_x=[-10.0, -ub],
                                                    ub_x=[10.0, ub], name="mpc", **kw), x0=(np.pi - 0.3, 0.0),
                            t_end=4.0) for ub in (0.3, 10.0)}
    capped, free = runs[0.3].outputs["x"], runs[10.0].outputs["x"]
    assert np.abs(free[:, 1]).max() > 0.5  # the bound is active
    # The predicted states respect |w| <= 0.3 at the knots; the plant between knots stays close.
    assert np.abs(capped[:, 1]).max() < 0.3 + 0.01
    assert abs(capped[-1, 0] - np.pi) < 0.02 and abs(free[-1, 0] - np.pi) < 0.02


def test_state_guess_replaces_the_rollout_in_the_first_solve():
    guess = np.linspace([0.0, 0.0], [np.pi, 0.0], 6)
    block = HermiteSimpsonNMPC(Pendulum(), Q=1.0, QN=None, R=1.0, N=5, dt=0.1, x_optvars_0=guess,
                               u_optvars_0=[0.3])
    z = block._cold_guess(jnp.array([0.1, 0.0]), block.dynamic_parameters)
    X, U = block.problem.split(z)
    np.testing.assert_allclose(X[1:], guess[1:])
    np.testing.assert_allclose(X[0], [0.1, 0.0])  # the measured state
    np.testing.assert_allclose(U, 0.3)


def test_ipopt_solver_asks_for_cyipopt():
    try:
        import cyipopt  # noqa: F401
        pytest.skip("cyipopt is installed")
    except ImportError:
        pass
    with pytest.raises(ParameterError, match=r"DirectShootingNMPC 'm': solver='ipopt' needs cyipopt.*"
                                             r"pip install cyipopt"):
        DirectShootingNMPC(Pendulum(), Q=1.0, QN=1.0, R=1.0, N=5, nh=1, dt=0.1, solver="ipopt", name="m")


def test_argument_errors():
    with pytest.raises(ParameterError, match="cannot bound the states"):
        DirectShootingNMPC(Pendulum(), Q=1.0, QN=1.0, R=1.0, N=5, nh=1, dt=0.1, lb_x=[0.0, 0.0])
    with pytest.raises(ParameterError, match=r"'m': Q has shape \(3,\)"):
        DirectTranscriptionNMPC(Pendulum(), Q=[1.0, 2.0, 3.0], QN=None, R=1.0, N=5, nh=1, dt=0.1, name="m")
    with pytest.raises(ParameterError, match="x_optvars_0 has 3 values"):
        DirectTranscriptionNMPC(Pendulum(), Q=1.0, QN=None, R=1.0, N=5, nh=1, dt=0.1, x_optvars_0=[0.0, 1.0, 2.0])
    with pytest.raises(ParameterError, match="solver='cvxpy' is not one of"):
        HermiteSimpsonNMPC(Pendulum(), Q=1.0, QN=None, R=1.0, N=5, dt=0.1, solver="cvxpy")


def test_metadata():
    blocks = catalog("control")
    for name in ("DirectShootingNMPC", "DirectTranscriptionNMPC", "HermiteSimpsonNMPC"):
        info = blocks[name]
        assert [p.name for p in info.inputs] == ["x_0", "x_ref", "u_ref"]
        assert [p.name for p in info.outputs] == ["u_opt"]
        assert not info.mcp and all(p.description for p in info.parameters)

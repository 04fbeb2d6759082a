"""Discrete blocks against SciPy: holds, delays and filters sample for sample, rate changes."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as sig

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library.base import SourceBlock
from jaxonomy.library.math_ops import Adder, Offset
from jaxonomy.library.discrete import (
    Decimator,
    DerivativeDiscrete,
    DiscreteInitializer,
    FilterDiscrete,
    LeadLag,
    LowPassDiscrete,
    Notch,
    RateTransition,
    UnitDelay,
    ZeroOrderHold,
)

DT = 0.1
T_END = 2.0
TICKS = np.arange(int(round(T_END / DT))) * DT


def signal(t):
    return jnp.sin(3.0 * t) + 0.5 * t


class Accumulate(jx.LeafSystem):
    """x' = u: gives the solver a continuous state, so it also steps between ticks."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.declare_input_port()
        self.declare_continuous_state(default_value=0.0, ode=lambda t, s, u: u)
        self.declare_continuous_state_output()


def held_values(time, values, ticks, dt):
    """The value shown over [t_k, t_k + dt) for each tick, and a check that it is constant there."""
    out = []
    for tk in ticks:
        inside = (time > tk + 1e-12) & (time < tk + dt - 1e-12)
        after = np.searchsorted(time, tk + 0.5 * dt, side="right") - 1
        if inside.any():
            np.testing.assert_array_equal(values[inside], values[after])
        out.append(values[after])
    return np.asarray(out)


def bilinear_prewarped_notch(f0, bw, depth, dt):
    w = 2.0 / dt * np.tan(np.pi * f0 * dt)
    zeta_p = bw / (2.0 * f0)
    return sig.bilinear([1.0, 2.0 * (1.0 - depth) * zeta_p * w, w * w], [1.0, 2.0 * zeta_p * w, w * w], fs=1.0 / dt)


@pytest.fixture(scope="module")
def filter_bank():
    builder = jx.DiagramBuilder()
    src = builder.add(SourceBlock(signal, name="src"))
    blocks = {
        "ud": UnitDelay(DT, 2.0, name="ud"),
        "zoh": ZeroOrderHold(DT, name="zoh"),
        "fir": FilterDiscrete(DT, [0.5, 0.3, 0.2], name="fir"),
        "lp": LowPassDiscrete(DT, cutoff_hz=1.0, initial_state=0.7, name="lp"),
        "ll": LeadLag(DT, K=2.0, T_lead=0.5, T_lag=0.1, initial_state=1.0, name="ll"),
        "notch": Notch(DT, frequency_hz=2.0, bandwidth_hz=0.5, depth=0.9, initial_state=0.3, name="notch"),
        "der": DerivativeDiscrete(DT, name="der"),
        "der_bil": DerivativeDiscrete(DT, filter_type="bilinear", filter_coefficient=20.0, name="der_bil"),
        "der_fwd": DerivativeDiscrete(DT, filter_type="forward", filter_coefficient=5.0, name="der_fwd"),
        "der_bwd": DerivativeDiscrete(DT, filter_type="backward", filter_coefficient=20.0, name="der_bwd"),
        "init": DiscreteInitializer(DT, name="init"),
    }
    acc = builder.add(Accumulate(name="acc"))
    for blk in blocks.values():
        builder.add(blk)
        if blk.input_ports:
            builder.connect(src.output_ports[0], blk.input_ports[0])
    builder.connect(blocks["zoh"].output_ports[0], acc.input_ports[0])
    diagram = builder.build()
    recorded = {k: b.output_ports[0] for k, b in blocks.items()}
    recorded["acc"] = acc.output_ports[0]
    return diagram, blocks, recorded


def test_holds_delays_and_filters_match_lfilter(filter_bank):
    diagram, blocks, recorded = filter_bank
    res = jx.simulate(diagram, diagram.create_context(), (0.0, T_END), recorded_signals=recorded)
    u = np.asarray(signal(TICKS))
    got = {k: held_values(res.time, np.asarray(v), TICKS, DT) for k, v in res.outputs.items() if k != "acc"}

    # (tick times may differ from k * DT by an ulp, hence the tolerance)
    np.testing.assert_allclose(got["zoh"], u, atol=1e-14)
    np.testing.assert_allclose(got["ud"], np.r_[2.0, u[:-1]], atol=1e-14)  # initial state over [0, dt), u(0), ...
    np.testing.assert_allclose(got["fir"], sig.lfilter([0.5, 0.3, 0.2], [1.0], u), atol=1e-14)
    alpha = 1.0 - np.exp(-2.0 * np.pi * 1.0 * DT)
    b, a = [alpha], [1.0, alpha - 1.0]
    np.testing.assert_allclose(got["lp"], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * 0.7)[0], atol=1e-13)
    b, a = sig.bilinear([2.0 * 0.5, 2.0], [0.1, 1.0], fs=1.0 / DT)
    np.testing.assert_allclose(got["ll"], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * 1.0 / 2.0)[0], atol=1e-12)
    b, a = bilinear_prewarped_notch(2.0, 0.5, 0.9, DT)
    np.testing.assert_allclose(got["notch"], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * 0.3)[0], atol=1e-12)
    assert abs(sig.freqz(b, a, worN=[2.0], fs=1.0 / DT)[1][0]) == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(got["der"], np.r_[0.0, np.diff(u) / DT], atol=1e-12)
    for name, analog_b, analog_a in (("der_bil", [20.0, 0.0], [1.0, 20.0]),):
        b, a = sig.bilinear(analog_b, analog_a, fs=1.0 / DT)
        np.testing.assert_allclose(got[name], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * u[0])[0], atol=1e-12)
    # Euler rules written out: forward s -> (z-1)/dt, backward s -> (z-1)/(z dt), for N s / (s + N).
    n = 5.0
    y_fwd = [0.0]
    for k in range(1, len(u)):
        y_fwd.append((1.0 - n * DT) * y_fwd[-1] + n * (u[k] - u[k - 1]))
    np.testing.assert_allclose(got["der_fwd"], y_fwd, atol=1e-12)
    n = 20.0
    y_bwd = [0.0]
    for k in range(1, len(u)):
        y_bwd.append((y_bwd[-1] + n * (u[k] - u[k - 1])) / (1.0 + n * DT))
    np.testing.assert_allclose(got["der_bwd"], y_bwd, atol=1e-12)
    np.testing.assert_array_equal(got["init"], np.r_[True, np.zeros(len(u) - 1, bool)])

    # Sample-exact switching: at every tick one row before (old value) and one after (new value).
    for k, tk in enumerate(TICKS[1:], start=1):
        rows = np.flatnonzero(np.abs(res.time - tk) < 1e-12)
        assert len(rows) == 2
        assert res.outputs["zoh"][rows[0]] == pytest.approx(u[k - 1])
        assert res.outputs["zoh"][rows[1]] == pytest.approx(u[k])
    # The integral of the held input is the sum of the held samples.
    assert float(res.outputs["acc"][-1]) == pytest.approx(DT * u.sum(), rel=1e-9)


def test_new_parameter_values_reuse_the_program(filter_bank):
    diagram, blocks, recorded = filter_bank
    ctx = diagram.create_context().with_parameters({
        "fir.b_coefficients": [1.0, -1.0, 0.25], "lp.cutoff_hz": 3.0, "ll.K": 0.5, "notch.depth": 0.5})
    program_count = len(diagram._plan_cache)
    res = jx.simulate(diagram, ctx, (0.0, T_END), recorded_signals=recorded)
    assert len(diagram._plan_cache) == program_count
    u = np.asarray(signal(TICKS))
    got = {k: held_values(res.time, np.asarray(res.outputs[k]), TICKS, DT) for k in ("fir", "lp", "ll", "notch")}
    np.testing.assert_allclose(got["fir"], sig.lfilter([1.0, -1.0, 0.25], [1.0], u), atol=1e-13)
    alpha = 1.0 - np.exp(-2.0 * np.pi * 3.0 * DT)
    b, a = [alpha], [1.0, alpha - 1.0]
    np.testing.assert_allclose(got["lp"], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * 0.7)[0], atol=1e-13)
    b, a = sig.bilinear([0.5 * 0.5, 0.5], [0.1, 1.0], fs=1.0 / DT)
    np.testing.assert_allclose(got["ll"], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * 1.0 / 0.5)[0], atol=1e-12)
    b, a = bilinear_prewarped_notch(2.0, 0.5, 0.5, DT)
    np.testing.assert_allclose(got["notch"], sig.lfilter(b, a, u, zi=sig.lfilter_zi(b, a) * 0.3)[0], atol=1e-12)


def test_gradient_of_a_filtered_signal_matches_finite_differences():
    builder = jx.DiagramBuilder()
    src = builder.add(SourceBlock(signal, name="src"))
    lp = builder.add(LowPassDiscrete(DT, cutoff_hz=1.0, name="lp"))
    ll = builder.add(LeadLag(DT, K=2.0, T_lead=0.5, T_lag=0.2, name="ll"))
    builder.connect(src.output_ports[0], lp.input_ports[0])
    builder.connect(lp.output_ports[0], ll.input_ports[0])
    diagram = builder.build()
    base = diagram.create_context()
    # Forward mode (jacfwd) compiles much faster than the checkpointed reverse loop; the reverse
    # path is exercised in test_integrators.
    options = jx.SimulatorOptions(diff_mode="forward")

    def final_output(params):
        ctx = base.with_parameters({"lp.cutoff_hz": params[0], "ll.T_lead": params[1]})
        res = jx.simulate(diagram, ctx, (0.0, 1.05), options=options)
        return res.context[ll.system_id].cache[0]  # the held output y[k] of the last tick

    p = jnp.array([1.0, 0.5])
    grad = jax.jacfwd(final_output)(p)
    eps = 1e-6
    fd = [(final_output(p + eps * e) - final_output(p - eps * e)) / (2 * eps) for e in jnp.eye(2)]
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_decimator_and_rate_transition_between_two_rates():
    fast, slow = 0.1, 0.3
    builder = jx.DiagramBuilder()
    src = builder.add(SourceBlock(lambda t: t * t, name="src"))
    zoh_fast = builder.add(ZeroOrderHold(fast, name="zoh_fast"))
    zoh_slow = builder.add(ZeroOrderHold(slow, name="zoh_slow"))
    pick = builder.add(RateTransition(fast, slow, name="pick"))
    mean = builder.add(Decimator(fast, slow, mode="mean", name="mean"))
    up = builder.add(RateTransition(slow, fast, name="up"))
    assert isinstance(pick, Decimator) and isinstance(up, ZeroOrderHold)
    for blk in (zoh_fast, zoh_slow):
        builder.connect(src.output_ports[0], blk.input_ports[0])
    builder.connect(zoh_fast.output_ports[0], pick.input_ports[0])
    builder.connect(zoh_fast.output_ports[0], mean.input_ports[0])
    builder.connect(zoh_slow.output_ports[0], up.input_ports[0])
    diagram = builder.build()
    recorded = {"pick": pick.output_ports[0], "mean": mean.output_ports[0], "up": up.output_ports[0]}
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.8), recorded_signals=recorded)

    # Outputs due at one tick are computed before the updates and in dependency order, so a
    # block reads this tick's sample of a discrete block that ticks at the same time.
    z = np.arange(18) * fast
    z = z * z  # fast ZOH samples z[j] = u(j fast)
    s = (np.arange(6) * slow) ** 2  # slow ZOH samples
    k_slow = np.arange(6)
    pick_ref = z[3 * k_slow]
    mean_ref = np.array([z[0]] + [z[3 * k - 2:3 * k + 1].mean() for k in k_slow[1:]])  # fewer at the first tick
    j = np.arange(18)
    up_ref = s[j // 3]
    np.testing.assert_allclose(held_values(res.time, res.outputs["pick"], k_slow * slow, slow), pick_ref, atol=1e-12)
    np.testing.assert_allclose(held_values(res.time, res.outputs["mean"], k_slow * slow, slow), mean_ref, atol=1e-12)
    np.testing.assert_allclose(held_values(res.time, res.outputs["up"], j * fast, fast), up_ref, atol=1e-12)


@pytest.mark.parametrize(
    "build, words",
    [
        (lambda: UnitDelay(0.0, 1.0, name="d"), ["UnitDelay 'd'", "dt=0.0", "positive"]),
        (lambda: ZeroOrderHold("fast", name="z"), ["ZeroOrderHold 'z'", "dt='fast'", "not a number"]),
        (lambda: FilterDiscrete(0.1, [], name="f"), ["FilterDiscrete 'f'", "b_coefficients=[]"]),
        (lambda: DerivativeDiscrete(0.1, filter_type="tustin", name="d"),
         ["DerivativeDiscrete 'd'", "filter_type='tustin'", "bilinear"]),
        (lambda: LowPassDiscrete(0.1, cutoff_hz=-1.0, name="lp"), ["LowPassDiscrete 'lp'", "cutoff_hz=-1.0"]),
        (lambda: LeadLag(0.1, T_lag=0.0, name="ll"), ["LeadLag 'll'", "T_lag=0.0"]),
        (lambda: LeadLag(0.1, T_lead=-1.0, name="ll"), ["LeadLag 'll'", "T_lead=-1.0"]),
        (lambda: Notch(0.1, frequency_hz=6.0, name="n"), ["Notch 'n'", "frequency_hz=6.0", "Nyquist"]),
        (lambda: Notch(0.1, bandwidth_hz=0.0, name="n"), ["Notch 'n'", "bandwidth_hz=0.0"]),
        (lambda: Notch(0.1, depth=1.5, name="n"), ["Notch 'n'", "depth=1.5", "[0, 1]"]),
        (lambda: Decimator(0.1, 0.25, name="dec"), ["Decimator 'dec'", "output_dt=0.25", "input_dt=0.1"]),
        (lambda: Decimator(0.1, 0.3, mode="median", name="dec"), ["Decimator 'dec'", "mode='median'"]),
    ],
)
def test_validation_errors_name_block_parameter_and_value(build, words):
    with pytest.raises(ParameterError) as info:
        build()
    for word in words:
        assert word in str(info.value)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: LowPassDiscrete(DT, cutoff_hz=1.5, initial_state=0.2), "cutoff_hz"),
        (lambda: LeadLag(DT, K=2.0, T_lead=0.5, T_lag=0.1), "T_lag"),
        (lambda: Notch(DT, frequency_hz=2.0, bandwidth_hz=0.5, depth=0.9), "depth"),
        (lambda: Notch(DT, frequency_hz=2.0, bandwidth_hz=0.5, depth=0.9), "frequency_hz"),
        (lambda: DerivativeDiscrete(DT, filter_type="bilinear", filter_coefficient=20.0), "filter_coefficient"),
    ],
)
def test_filter_update_gradients_match_finite_differences(make, name):
    """jax.grad of three filter steps (first sample, then two more) in a coefficient and the input."""
    block = make()
    block.input_ports[0].fix_value(0.0)
    ctx = block.create_context()

    def run(value, u0):
        params = dict(ctx.parameters)
        params[name] = value
        state, y = ctx.state, None
        for u in (u0, 0.3, -0.2):
            y = block._output(0.0, state, u, **params)  # y[k] from x[k] and u[k], then x[k+1]
            state = state.with_discrete_state(block._update(0.0, state, u, **params))
        return y

    p0 = float(ctx.parameters[name])
    grad_p, grad_u = jax.grad(run, argnums=(0, 1))(p0, 0.7)
    eps = 1e-6
    assert float(grad_p) == pytest.approx(float((run(p0 + eps, 0.7) - run(p0 - eps, 0.7)) / (2 * eps)), rel=1e-6,
                                          abs=1e-9)
    assert float(grad_u) == pytest.approx(float((run(p0, 0.7 + eps) - run(p0, 0.7 - eps)) / (2 * eps)), rel=1e-6,
                                          abs=1e-9)


def test_loop_through_one_unit_delay_counts_one_per_tick():
    """y = UnitDelay(y + 1): exactly one sample of delay around the loop, so 0, 1, 2, 3, ..."""
    builder = jx.DiagramBuilder()
    delay = builder.add(UnitDelay(1.0, 0.0, name="delay"))
    plus = builder.add(Offset(1.0, name="plus"))
    builder.connect(delay.output_ports[0], plus.input_ports[0])
    builder.connect(plus.output_ports[0], delay.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 5.5), recorded_signals={"y": delay.output_ports[0]})
    ticks = np.arange(6) * 1.0
    np.testing.assert_array_equal(held_values(res.time, np.asarray(res.outputs["y"]), ticks, 1.0),
                                  [0.0, 1.0, 2.0, 3.0, 4.0, 5.0])


def test_filter_in_a_loop_with_a_unit_delay_matches_the_difference_equation():
    """y = FIR(r - UnitDelay(y)) at one rate: y[k] = sum_i b[i] e[k-i], e[k] = r[k] - y[k-1]."""
    b = np.array([0.6, 0.3, -0.1])
    builder = jx.DiagramBuilder()
    ref = builder.add(SourceBlock(signal, name="ref"))
    error = builder.add(Adder(2, operators="+-", name="error"))
    fir = builder.add(FilterDiscrete(DT, b, name="fir"))
    delay = builder.add(UnitDelay(DT, 0.25, name="delay"))
    builder.connect(ref.output_ports[0], error.input_ports[0])
    builder.connect(delay.output_ports[0], error.input_ports[1])
    builder.connect(error.output_ports[0], fir.input_ports[0])
    builder.connect(fir.output_ports[0], delay.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, T_END), recorded_signals={"y": fir.output_ports[0]})
    r = np.asarray(signal(TICKS))
    y, e = [], []
    for k in range(len(r)):
        e.append(r[k] - (0.25 if k == 0 else y[-1]))
        y.append(sum(b[i] * e[k - i] for i in range(len(b)) if k - i >= 0))
    np.testing.assert_allclose(held_values(res.time, np.asarray(res.outputs["y"]), TICKS, DT), y, atol=1e-13)


def test_decimator_after_a_hold_at_the_same_rate_picks_this_ticks_sample():
    builder = jx.DiagramBuilder()
    src = builder.add(SourceBlock(signal, name="src"))
    zoh = builder.add(ZeroOrderHold(DT, name="zoh"))
    pick = builder.add(Decimator(DT, DT, name="pick"))
    delayed = builder.add(UnitDelay(DT, -1.0, name="delayed"))
    builder.connect(src.output_ports[0], zoh.input_ports[0])
    builder.connect(zoh.output_ports[0], pick.input_ports[0])
    builder.connect(pick.output_ports[0], delayed.input_ports[0])
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, T_END),
                      recorded_signals={"pick": pick.output_ports[0], "delayed": delayed.output_ports[0]})
    u = np.asarray(signal(TICKS))
    np.testing.assert_allclose(held_values(res.time, np.asarray(res.outputs["pick"]), TICKS, DT), u, atol=1e-14)
    # A chain hold -> decimator -> delay adds exactly the delay's one sample.
    np.testing.assert_allclose(held_values(res.time, np.asarray(res.outputs["delayed"]), TICKS, DT),
                               np.r_[-1.0, u[:-1]], atol=1e-14)

"""Jaxonomy 3.1 compatibility: SimulatorOptions, ResultsOptions, SimulationResults and
the simulate/simulate_batch/DiagramBuilder keywords (API-GAPS.md section 3, issue 13 §2)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy import library as lib
from jaxonomy.framework.errors import BuilderError, OptionsError, StepBudgetExceededError
from jaxonomy.simulation import ResultsMode, ResultsOptions, simulate_batch


@pytest.fixture(scope="module")
def ramp():
    """x' = k with x(0) = 0: x(t) = k t (linear interpolation of it is exact)."""
    b = jx.DiagramBuilder()
    c = b.add(lib.Constant(2.0, name="c"))
    i = b.add(lib.Integrator(0.0, name="i"))
    b.connect(c.output_ports[0], i.input_ports[0])
    return b.build(), c, i


def test_enable_tracing_false_runs_the_same_program_uncompiled(ramp):
    d, _, i = ramp
    rec = {"x": i.output_ports[0]}
    jitted = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals=rec)
    eager = jx.simulate(d, d.create_context(), (0.0, 1.0), options=jx.SimulatorOptions(enable_tracing=False),
                        recorded_signals=rec)
    np.testing.assert_array_equal(eager.time, jitted.time)
    np.testing.assert_allclose(eager.outputs["x"], 2.0 * eager.time, rtol=0, atol=1e-12)


def test_save_time_series_follows_recorded_signals(ramp):
    d, _, i = ramp
    res = jx.simulate(d, d.create_context(), (0.0, 1.0), options=jx.SimulatorOptions(save_time_series=True),
                      recorded_signals={"x": i.output_ports[0]})
    np.testing.assert_allclose(res.outputs["x"][-1], 2.0, atol=1e-12)
    assert jx.SimulatorOptions().save_time_series is False
    with pytest.raises(OptionsError, match=r"save_time_series=True\) needs recorded_signals"):
        jx.simulate(d, d.create_context(), (0.0, 1.0), options=jx.SimulatorOptions(save_time_series=True))
    with pytest.raises(OptionsError, match="save_time_series must be True or False"):
        jx.SimulatorOptions(save_time_series="yes")


def test_int_time_scale_is_validated():
    assert jx.SimulatorOptions().int_time_scale == "auto"
    assert jx.SimulatorOptions(int_time_scale=1e-10).int_time_scale == 1e-10
    for bad in (0.0, -1e-12, "fine"):
        with pytest.raises(OptionsError, match="int_time_scale=.* must be 'auto' or a positive number"):
            jx.SimulatorOptions(int_time_scale=bad)


def test_record_event_times_off_gives_none(ramp):
    """Off, `event_times` is None (on: tests/compat/test_event_times.py)."""
    d, _, i = ramp
    res = jx.simulate(d, d.create_context(), (0.0, 0.5), options=jx.SimulatorOptions(record_event_times=False),
                      recorded_signals={"x": i.output_ports[0]})
    assert res.event_times is None


def test_query_raises_value_error_with_the_key_phrases(ramp):
    d, _, i = ramp
    res = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals={"x": i.output_ports[0]})
    np.testing.assert_allclose(res.query(0.25, "x"), 0.5, atol=1e-12)
    with pytest.raises(ValueError, match="out of range"):
        res.query(2.0, "x")
    with pytest.raises(ValueError, match="unknown signal 'y'"):
        res.query(0.5, "y")
    with pytest.raises(KeyError, match="unknown signal"):  # still a KeyError for signal look-ups
        res.time_for("y")
    bare = jx.simulate(d, d.create_context(), (0.0, 1.0))
    with pytest.raises(ValueError, match="no recorded signals"):
        bare.query(0.5)


def test_results_options_max_interval_caps_the_sample_spacing(ramp):
    d, _, i = ramp
    rec = {"x": i.output_ports[0]}
    free = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals=rec)
    assert np.max(np.diff(free.time)) > 0.05  # the constant slope needs few steps
    capped = jx.simulate(d, d.create_context(), (0.0, 1.0), results_options=ResultsOptions(max_results_interval=0.05),
                         recorded_signals=rec)
    assert np.max(np.diff(capped.time)) <= 0.05 + 1e-12
    np.testing.assert_allclose(capped.outputs["x"], 2.0 * capped.time, atol=1e-12)


def test_results_options_fixed_interval_gives_the_grid(ramp):
    d, _, i = ramp
    res = jx.simulate(d, d.create_context(), (0.0, 1.0), results_options=ResultsOptions(fixed_results_interval=0.1),
                      recorded_signals={"x": i.output_ports[0]})
    np.testing.assert_allclose(res.time, np.linspace(0.0, 1.0, 11), atol=1e-15)
    np.testing.assert_allclose(res.outputs["x"], 2.0 * res.time, atol=1e-12)
    assert res.num_samples == 11


def test_results_options_errors():
    with pytest.raises(NotImplementedError, match="only ResultsMode.auto"):
        ResultsOptions(mode="discrete_only")
    assert ResultsOptions().mode is ResultsMode.auto
    with pytest.raises(OptionsError, match="max_results_interval=0.0.* positive"):
        ResultsOptions(max_results_interval=0.0)


def test_simulate_rejects_postprocess_flatten_and_bad_results_options(ramp):
    d, _, i = ramp
    ctx = d.create_context()
    with pytest.raises(OptionsError, match=r"postprocess=False\) is not supported"):
        jx.simulate(d, ctx, (0.0, 1.0), postprocess=False)
    with pytest.raises(OptionsError, match=r"flatten=True\) is not supported"):
        jx.simulate(d, ctx, (0.0, 1.0), flatten=True)
    with pytest.raises(OptionsError, match="needs a ResultsOptions, got dict"):
        jx.simulate(d, ctx, (0.0, 1.0), results_options={"max_results_interval": 0.1})


def test_simulate_batch_results_options(ramp):
    d, c, i = ramp
    res = simulate_batch(d, (0.0, 1.0), {"c.value": np.array([1.0, 3.0])}, recorded_signals={"x": i.output_ports[0]},
                         results_options=ResultsOptions(fixed_results_interval=0.25))
    np.testing.assert_allclose(res.time, [0.0, 0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(res.outputs["x"], np.outer([1.0, 3.0], res.time), atol=1e-12)
    with pytest.raises(OptionsError, match="needs a ResultsOptions"):
        simulate_batch(d, (0.0, 1.0), {"c.value": np.array([1.0])}, recorded_signals={"x": i.output_ports[0]},
                       results_options=0.1)
    with pytest.raises(OptionsError, match="either time_grid or ResultsOptions"):
        simulate_batch(d, (0.0, 1.0), {"c.value": np.array([1.0])}, recorded_signals={"x": i.output_ports[0]},
                       time_grid=[0.0, 1.0], results_options=ResultsOptions(fixed_results_interval=0.5))


def test_step_budget_message_says_end_time(ramp):
    d, _, _ = ramp
    with pytest.raises(StepBudgetExceededError, match="before the end time"):
        jx.simulate(d, d.create_context(), (0.0, 10.0),
                    options=jx.SimulatorOptions(max_steps=2, max_minor_step_size=0.01))


class _Out(jx.LeafSystem):
    def __init__(self, units=None, period=None, **kw):
        super().__init__(**kw)
        self.declare_output_port(lambda t, s: t, requires_inputs=False, units=units, period=period)


class _In(jx.LeafSystem):
    def __init__(self, units=None, period=None, **kw):
        super().__init__(**kw)
        self.declare_input_port(units=units)
        if period is not None:
            self.declare_discrete_state(default_value=0.0)
            self.declare_periodic_update(lambda t, s, u: u, period=period)


def test_builder_unit_check():
    for mode in (None, "warn", "error"):
        b = jx.DiagramBuilder(unit_conversion=mode)
        src, dst = b.add(_Out("m", name="a"), _In("m", name="b"))
        b.connect(src.output_ports[0], dst.input_ports[0])  # same units: fine
    b = jx.DiagramBuilder(unit_conversion="error")
    src, dst = b.add(_Out("m", name="a"), _In("mm", name="b"))
    with pytest.raises(BuilderError, match=r"a\.out_0 is in m but b\.in_0 expects mm"):
        b.connect(src.output_ports[0], dst.input_ports[0])
    b = jx.DiagramBuilder(unit_conversion="warn")
    src, dst = b.add(_Out("m", name="a"), _In("mm", name="b"))
    with pytest.warns(UserWarning, match="is in m but"):
        b.connect(src.output_ports[0], dst.input_ports[0])
    b = jx.DiagramBuilder()  # default: no check
    src, dst = b.add(_Out("m", name="a"), _In("mm", name="b"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b.connect(src.output_ports[0], dst.input_ports[0])
    with pytest.raises(BuilderError, match="unit_conversion='auto'\\) is not supported.*'warn' or 'error'"):
        jx.DiagramBuilder(unit_conversion="auto")
    with pytest.raises(BuilderError, match="unit_conversion='strict'\\) must be None, 'warn' or 'error'"):
        jx.DiagramBuilder(unit_conversion="strict")


def test_builder_rate_check():
    b = jx.DiagramBuilder(validate_rates_at_connect=True)
    src, dst = b.add(_Out(period=0.1, name="a"), _In(period=0.3, name="b"))
    with pytest.raises(BuilderError, match=r"a runs at period\(s\) \[0.1\] but b at \[0.3\]"):
        b.connect(src.output_ports[0], dst.input_ports[0])
    b = jx.DiagramBuilder(validate_rates_at_connect="warn")
    src, dst = b.add(_Out(period=0.1, name="a"), _In(period=0.3, name="b"))
    with pytest.warns(UserWarning, match="runs at period"):
        b.connect(src.output_ports[0], dst.input_ports[0])
    b = jx.DiagramBuilder(validate_rates_at_connect="error")
    src, dst, cont = b.add(_Out(period=0.1, name="a"), _In(period=0.1, name="b"), _In(name="c"))
    b.connect(src.output_ports[0], dst.input_ports[0])  # one rate
    b.connect(src.output_ports[0], cont.input_ports[0])  # into a block without rate
    with pytest.raises(BuilderError, match="validate_rates_at_connect='maybe'\\) must be"):
        jx.DiagramBuilder(validate_rates_at_connect="maybe")
    with pytest.raises(BuilderError, match="auto_insert_rate_transitions=True\\) is not supported"):
        jx.DiagramBuilder(auto_insert_rate_transitions=True)


def test_result_arrays_are_writable(ramp):
    d, _, i = ramp
    rec = {"x": i.output_ports[0]}
    res = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals=rec)
    res.outputs["x"][0] = 42.0
    res.time[0] = -1.0
    again = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals=rec)  # the reused host call
    assert again.outputs["x"][0] == 0.0 and again.time[0] == 0.0
    long = jx.simulate(d, d.create_context(), (0.0, 1.0), recorded_signals=rec,
                       options=jx.SimulatorOptions(buffer_length=3))  # several chunks, concatenated
    long.outputs["x"][1] = 7.0
    np.testing.assert_allclose(long.outputs["x"][2:], 2.0 * long.time[2:], atol=1e-12)

"""DataSource (CSV, .npy, .npz) and SimulationResultsSource: values, switch times, errors."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxonomy as jx
from jaxonomy.framework.errors import ParameterError
from jaxonomy.library.base import SourceBlock
from jaxonomy.library.data_source import DataSource, SimulationResultsSource
from jaxonomy.library.discrete import ZeroOrderHold
from jaxonomy.library.integrators import Integrator

T = np.array([0.0, 0.3, 0.5, 1.1, 1.7, 2.0])
A = np.array([1.0, 2.0, -1.0, 0.5, 3.0, 2.0])
B = A**2


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    csv = d / "signals.csv"
    np.savetxt(csv, np.c_[T, A, B], delimiter=",", header="time,a,b", comments="")
    plain = d / "plain.csv"
    np.savetxt(plain, np.c_[T, A, B], delimiter=",")
    npy = d / "table.npy"
    np.save(npy, np.c_[A, B])
    npz = d / "columns.npz"
    np.savez(npz, time=T, a=A, b=B)
    return {"csv": str(csv), "plain": str(plain), "npy": str(npy), "npz": str(npz), "dir": d}


def at(res, name, t):
    return res.outputs[name][np.searchsorted(res.time, t, side="right") - 1]


def test_data_sources_play_back_their_columns(files):
    held = DataSource(files["csv"], data_columns="a", header_as_first_row=True, time_samples_as_column=True,
                      time_column="time", name="held")
    both = DataSource(files["plain"], data_columns="1:3", time_samples_as_column=True, name="both")
    grid = DataSource(files["npy"], data_columns="0,1", sampling_interval=0.25, interpolation="linear", name="grid")
    lin = DataSource(files["npz"], column="b", time_column="time", time_samples_as_column=True,
                     interpolation="linear", extrapolation="zero", name="lin")
    builder = jx.DiagramBuilder()
    for blk in (held, both, grid, lin):
        builder.add(blk)
    integ = builder.add(Integrator(0.0, name="integ"))
    builder.connect(held.output_ports[0], integ.input_ports[0])
    diagram = builder.build()
    recorded = {"held": held.output_ports[0], "both": both.output_ports[0], "grid": grid.output_ports[0],
                "lin": lin.output_ports[0], "integ": integ.output_ports[0]}
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 2.5), recorded_signals=recorded,
                      options=jx.SimulatorOptions(rtol=1e-10, atol=1e-12))
    t = res.time
    # Zero-order hold: the value of the last sample at or before t, held after the end.
    k = np.clip(np.searchsorted(T, t, side="right") - 1, 0, len(T) - 1)
    np.testing.assert_array_equal(res.outputs["held"], A[k])
    np.testing.assert_array_equal(res.outputs["both"], np.c_[A, B][k])
    # Each switch is an event located at the sample time.
    jumps = t[1:][np.diff(t) == 0]
    for ts in T[1:]:
        assert np.min(np.abs(jumps - ts)) < 1e-9
    assert res.stats.event_counts["held.sample_switch"] == len(T) - 1
    assert float(res.outputs["integ"][-1]) == pytest.approx(np.sum(np.diff(np.r_[T, 2.5]) * A), abs=1e-6)
    # Evenly spaced rows (sampling_interval): linear interpolation, with the solver stopping on the grid.
    grid_t = np.arange(len(A)) * 0.25
    np.testing.assert_allclose(res.outputs["grid"], np.stack([np.interp(t, grid_t, A), np.interp(t, grid_t, B)], 1),
                               atol=1e-14)
    for ts in grid_t[1:]:
        assert np.any(t == ts)
    # Linear with zero extrapolation after the last sample.
    inside = t <= T[-1]
    np.testing.assert_allclose(res.outputs["lin"][inside], np.interp(t[inside], T, B), atol=1e-14)
    np.testing.assert_array_equal(res.outputs["lin"][t > T[-1] + 1e-12], 0.0)


def test_extrapolation_before_the_first_sample(files, tmp_path):
    late = tmp_path / "late.csv"
    np.savetxt(late, np.c_[T + 1.0, A], delimiter=",")
    for mode, expected in (("hold", A[0]), ("zero", 0.0), ("nan", np.nan)):
        block = DataSource(str(late), time_samples_as_column=True, extrapolation=mode)
        ctx = block.create_context()
        for t, value in ((0.5, expected), (1.35, A[1]), (3.5, A[-1] if mode == "hold" else expected)):
            got = block.output_ports[0].callback(jnp.asarray(t), ctx.state, **ctx.parameters)
            np.testing.assert_equal(float(got), value)


def test_simulation_results_source_reproduces_a_recording():
    builder = jx.DiagramBuilder()
    src = builder.add(SourceBlock(lambda t: jnp.sin(3.0 * t), name="src"))
    zoh = builder.add(ZeroOrderHold(0.2, name="zoh"))
    integ = builder.add(Integrator(0.0, name="integ"))
    builder.connect(src.output_ports[0], zoh.input_ports[0])
    builder.connect(src.output_ports[0], integ.input_ports[0])
    diagram = builder.build()
    rec = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0),
                      recorded_signals={"held": zoh.output_ports[0], "x": integ.output_ports[0]})

    smooth = SimulationResultsSource(rec, "x", name="smooth")
    steps = SimulationResultsSource(rec, "held", name="steps")
    ctx_s, ctx_h = smooth.create_context(), steps.create_context()

    def play(block, ctx, t):
        return float(block.output_ports[0].callback(jnp.asarray(t), ctx.state, **ctx.parameters))

    for t, x in zip(rec.time[::3], rec.outputs["x"][::3]):
        assert play(smooth, ctx_s, t) == pytest.approx(float(x), abs=1e-14)
    # The held signal jumps at the ticks: just before a tick the old sample, at the tick the new one.
    for k in range(1, 5):
        tk = 0.2 * k
        assert play(steps, ctx_h, tk - 1e-9) == pytest.approx(float(np.sin(3.0 * 0.2 * (k - 1))), abs=1e-12)
        assert play(steps, ctx_h, tk) == pytest.approx(float(np.sin(3.0 * tk)), abs=1e-12)
    # In a simulation the jumps are events.
    builder = jx.DiagramBuilder()
    playback = builder.add(SimulationResultsSource(rec, "held", interpolation="linear", name="playback"))
    diagram = builder.build()
    res = jx.simulate(diagram, diagram.create_context(), (0.0, 1.0), recorded_signals={"y": playback.output_ports[0]})
    assert res.stats.event_counts["playback.sample_switch"] == 4


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(file_name="missing.csv"), ["DataSource 'ds'", "file_name='missing.csv'", "does not exist"]),
        (dict(file_name="{dir}/x.json"), ["DataSource 'ds'", "extension '.json'"]),
        (dict(file_name="{csv}", header_as_first_row=True, data_columns="c"),
         ["DataSource 'ds'", "data_columns='c'", "no column 'c'", "['time', 'a', 'b']"]),
        (dict(file_name="{plain}", data_columns="7"), ["DataSource 'ds'", "data_columns='7'", "3 columns"]),
        (dict(file_name="{plain}", column="2:2"), ["DataSource 'ds'", "column='2:2'", "selects no column"]),
        (dict(file_name="{csv}"), ["DataSource 'ds'", "row 0", "header_as_first_row=True"]),
        (dict(file_name="{npy}", interpolation="cubic"), ["DataSource 'ds'", "interpolation='cubic'"]),
        (dict(file_name="{npy}", extrapolation="wrap"), ["DataSource 'ds'", "extrapolation='wrap'"]),
        (dict(file_name="{npy}", sampling_interval=0.0), ["DataSource 'ds'", "sampling_interval=0.0"]),
        (dict(file_name="{backwards}", time_samples_as_column=True),
         ["DataSource 'ds'", "time_column='0'", "strictly increasing", "t=0.5 after t=1.0"]),
    ],
)
def test_data_source_errors_name_block_parameter_and_value(files, kwargs, words):
    backwards = files["dir"] / "backwards.csv"
    np.savetxt(backwards, np.c_[[0.0, 1.0, 0.5], [1.0, 2.0, 3.0]], delimiter=",")
    (files["dir"] / "x.json").write_text("[1, 2, 3]")
    paths = {**files, "backwards": str(backwards)}
    kwargs = {k: v.format(**paths) if isinstance(v, str) else v for k, v in kwargs.items()}
    with pytest.raises(ParameterError) as info:
        DataSource(name="ds", **kwargs)
    for word in words:
        assert word in str(info.value)


def test_results_source_errors_name_the_signal():
    block = SourceBlock(lambda t: t, name="clock")
    res = jx.simulate(block, block.create_context(), (0.0, 1.0), recorded_signals={"t": block.output_ports[0]})
    with pytest.raises(ParameterError) as info:
        SimulationResultsSource(res, "y", name="play")
    assert "SimulationResultsSource 'play'" in str(info.value) and "signal_name='y'" in str(info.value)
    assert "['t']" in str(info.value)
    empty = jx.simulate(block, block.create_context(), (0.0, 1.0))
    with pytest.raises(ParameterError, match="no recorded signals"):
        SimulationResultsSource(empty, "t", name="play")

"""The plotting helpers draw what the analysis functions return."""

from __future__ import annotations

import numpy as np

from jaxonomy.analysis import bode_data
from jaxonomy.analysis.plotting import bode_plot, nyquist_plot, pole_zero_plot, step_plot

SYS = (np.array([[0.0, 1.0], [-4.0, -0.8]]), np.array([[0.0], [2.0]]), np.array([[1.0, 0.0]]), np.array([[0.0]]))


def test_plots_draw_the_data():
    import matplotlib.pyplot as plt

    omega = np.logspace(-1, 1, 30)
    fig, (ax_mag, ax_phase) = bode_plot(SYS, omega)
    np.testing.assert_allclose(ax_mag.lines[0].get_ydata(), bode_data(SYS, omega).magnitude_db[:, 0, 0])
    assert ax_phase.get_xlabel() == "frequency [rad/s]"
    _, ax = nyquist_plot(SYS, omega)
    assert len(ax.lines) == 3  # curve, mirror, critical point
    _, ax = step_plot(SYS, np.linspace(0, 5, 51))
    assert ax.lines[0].get_xdata()[-1] == 5.0
    _, ax = pole_zero_plot(SYS + (0.1,))
    assert len(ax.lines[0].get_xdata()) == 2
    plt.close("all")

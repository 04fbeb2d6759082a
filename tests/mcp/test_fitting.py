"""The fit tool's data parsing (dict or CSV) and its errors; the fit itself is tested in
tests/optimization/test_fitting.py and through the server in test_server.py."""

from __future__ import annotations

import numpy as np
import pytest

from mcp_server.errors import ToolError
from mcp_server.fitting import check_fit_request, parse_data
from mcp_server.limits import Limits

@pytest.mark.parametrize("data, message", [
    ({"plant.out_0": [1, 2]}, "data needs a 'time' list"),
    ({"time": [0, 1, 0.5], "plant.out_0": [1, 2, 3]}, "non-decreasing"),
    ({"time": [0, 1]}, "no measured signal"),
    ({"time": [0, 1], "plant.out_0": [1, float("nan")]}, "non-finite"),
    ("time,y\n0,1\n1,x\n", "not a number"),
    ("time\n", "header row and at least two data rows"),
])
def test_bad_data_is_explained(data, message):
    with pytest.raises(ToolError, match=message.replace("(", r"\(")):
        parse_data(data, Limits())


def test_csv_data_is_read():
    t = np.linspace(0.0, 1.0, 5)
    data = parse_data("time,plant.out_0[0]\n" + "\n".join(f"{a},{2 * a}" for a in t), Limits())
    np.testing.assert_allclose(data.time, t)
    np.testing.assert_allclose(data.signals["plant.out_0[0]"], 2 * t)


@pytest.mark.parametrize("args, message", [
    (([], 10, "auto"), "give at least one parameter"),
    ((["a.b"], 0, "auto"), "max_iterations must be between 1 and 500"),
    ((["a.b"], 10, "newton"), "method='newton' is not known"),
    (([f"a.p{i}" for i in range(17)], 10, "auto"), "17 parameters; the limit is 16"),
])
def test_fit_request_limits(args, message):
    with pytest.raises(ToolError, match=message):
        check_fit_request(*args, Limits())

"""Imports point one way: the library imports analysis, analysis does not import the library."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from jaxonomy.framework.errors import ParameterError


def test_importing_analysis_loads_no_library_module():
    code = ("import sys, jaxonomy.analysis; "
            "print(sorted(m for m in sys.modules if m.startswith(('jaxonomy.library', 'jaxonomy.optimization'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_state_space_helper_lives_in_analysis_and_the_library_reuses_it():
    from jaxonomy.analysis.state_space import state_space_matrices
    from jaxonomy.library import linear_system, lqr

    assert linear_system.state_space_matrices is state_space_matrices is lqr.state_space_matrices
    A, B, C, D = state_space_matrices("plant", [[0.0, 1.0], [-2.0, -0.3]], [0.0, 1.0], [1.0, 0.0], 0.0)
    assert B.shape == (2, 1) and C.shape == (1, 2) and D.shape == (1, 1) and np.all(D == 0)
    with pytest.raises(ParameterError, match=r"plant: C has shape \(1, 3\), but A is 2x2; C must be \(p, 2\)"):
        state_space_matrices("plant", np.eye(2), np.ones((2, 1)), np.ones((1, 3)), 0.0)

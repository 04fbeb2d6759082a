"""The Modelica Reference FMUs, from ../shared beside the checkout."""

from __future__ import annotations

import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
CORPUS = (ROOT / ".." / "shared" / "fmi" / "reference-fmus").resolve()

pytest.importorskip("fmpy", reason="FMI tests need fmpy (pip install 'jaxonomy[fmi]')")


def reference_fmu(version: str, name: str) -> str:
    """Path of a Reference FMU (`version` "fmi2" or "fmi3"); skips when the corpus is absent."""
    path = CORPUS / version / f"{name}.fmu"
    if not CORPUS.is_dir():
        pytest.skip(f"the Reference FMU corpus is not at {CORPUS} (CI has ../shared beside the checkout)")
    if not path.exists():
        pytest.fail(f"Reference FMU {path} is missing from the corpus")
    return str(path)


@pytest.fixture
def fmu():
    """`fmu("fmi2", "Dahlquist")` -> the path of that Reference FMU."""
    return reference_fmu

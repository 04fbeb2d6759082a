"""Each catalog block's docstring is its declared documentation, so help(Block) shows it."""

from __future__ import annotations

import pydoc

import jaxonomy as jx
from jaxonomy.framework.metadata import get_block_info


def test_help_of_a_block_shows_its_parameters_ports_and_example():
    text = pydoc.render_doc(jx.library.Gain, renderer=pydoc.plaintext)
    assert "Multiplies the input by a gain" in text
    assert "- `gain` (any, required): Factor; a scalar or an array that broadcasts with the input." in text
    assert "- `in_0`: Input u." in text and "Example: `Gain(2.0)`" in text


def test_every_catalog_block_has_its_info_in_its_docstring():
    for name, info in jx.library.catalog().items():
        cls = info.cls
        assert get_block_info(cls) is info and cls.__doc__.endswith(info.docstring()), name
        for p in info.parameters:
            assert f"- `{p.name}` ({p.type}, " in cls.__doc__, (name, p.name)

"""docs/blocks.md is generated from the catalog and kept up to date."""

from __future__ import annotations

from jaxonomy.library import catalog, categories
from jaxonomy.library.docgen import default_path, generate, main


def test_blocks_md_is_up_to_date():
    path = default_path()
    assert path.exists(), "docs/blocks.md is missing; run python -m jaxonomy.library.docgen"
    assert path.read_text() == generate(), "docs/blocks.md is stale; run python -m jaxonomy.library.docgen"


def test_reference_lists_every_block_with_its_parameters_and_ports():
    text = generate()
    assert generate() == text  # deterministic (no addresses, no set ordering)
    assert "0x" not in text
    for cat in categories():
        assert sum(info.category == cat for info in catalog().values()) > 0
    for name, info in catalog().items():
        section = text.split(f"\n### {name}\n", 1)[1].split("\n### ", 1)[0]
        assert info.summary in section
        assert info.example in section
        for p in info.parameters:
            assert f"| `{p.name}` |" in section, f"{name}: parameter {p.name} missing"
        for port in info.inputs + info.outputs:
            assert f"`{port.name.replace('|', chr(92) + '|')}`" in section, f"{name}: port {port.name} missing"


def test_check_mode_reports_a_stale_file(tmp_path, capsys):
    out = tmp_path / "blocks.md"
    out.write_text("old\n")
    assert main(["--output", str(out), "--check"]) == 1
    assert "is stale" in capsys.readouterr().err
    assert main(["--output", str(out)]) == 0
    assert main(["--output", str(out), "--check"]) == 0

"""docs/configuration.md is the output of `python -m hmasar_ti.config_doc` (regenerate it when
configs/default.yaml changes), and it names every key of configs/default.yaml."""
from conftest import ROOT

from hmasar_ti import config_doc
from hmasar_ti.config import DEFAULT_CONFIG


def test_configuration_page_is_current():
    page = (ROOT / "docs" / "configuration.md").read_text()
    assert page == config_doc.render(), (
        "docs/configuration.md is out of date: python -m hmasar_ti.config_doc > docs/configuration.md")


def test_every_key_has_a_row_and_a_meaning():
    page = config_doc.render()
    for entry in config_doc.parse(DEFAULT_CONFIG.read_text()):
        if entry[0] in ("top", "key"):
            _, key, value, comment = entry
            assert f"| `{key}` |" in page
            assert comment, f"configs/default.yaml: {key} has no comment to document it"

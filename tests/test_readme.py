"""The README documents every config key of configs/default.yaml."""
import re

from conftest import ROOT

from hmasar_ti.config import DEFAULT_CONFIG


def default_keys():
    section = None
    for line in DEFAULT_CONFIG.read_text().splitlines():
        m = re.match(r"^(\s*)([A-Za-z_]+):\s*(.*?)\s*(#.*)?$", line)
        if not m or line.lstrip().startswith("#"):
            continue
        indent, key, value, _ = m.groups()
        if not indent and not value:
            section = key
            continue
        yield f"{section}.{key}" if indent else key


def test_every_config_key_is_in_the_readme():
    readme = (ROOT / "README.md").read_text()
    missing = [k for k in default_keys() if f"`{k}`" not in readme]
    assert not missing, f"README.md does not document: {missing}"

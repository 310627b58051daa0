"""The configuration reference, generated from the comments of configs/default.yaml.

    python -m hmasar_ti.config_doc > docs/configuration.md

Every key of configs/default.yaml becomes a row (key, default, the comment beside it); a comment
beside a section header, or a comment line inside a section, becomes a note of that section.
tests/test_config_doc.py checks that docs/configuration.md equals this output.
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

from hmasar_ti.config import DEFAULT_CONFIG

_LINE = re.compile(r"^(?P<indent>\s*)(?P<key>[A-Za-z_][A-Za-z0-9_]*):\s*(?P<value>.*?)\s*(?:#\s?(?P<comment>.*))?$")

HEADER = """# Configuration reference

Every key of `configs/default.yaml`, its default and what it sets. Other files in `configs/` and
`dotted.key=value` overrides on the command line may change only these keys. This page is generated:

    python -m hmasar_ti.config_doc > docs/configuration.md

and `tests/test_config_doc.py` fails when it is out of date. The rules these keys refer to are in
[rules.md](rules.md); the keys that depart from the paper are collected in [departures.md](departures.md).
"""


def _split_value_comment(rest: str) -> tuple[str, str]:
    """Split 'value   # comment' at the first '#' outside quotes."""
    quote = None
    for i, ch in enumerate(rest):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return rest[:i].strip(), rest[i + 1:].strip()
    return rest.strip(), ""


def parse(text: str):
    """Yield ('top', key, value, comment), ('section', name, comment), ('subsection', dotted name,
    comment), ('key', dotted key, value, comment) and ('note', section, text). A key with no value
    inside a section opens a sub-section (algo.ppo): its keys are named below it, two spaces deeper."""
    section = None
    parents: list[str] = []     # the open sub-sections, one per two spaces of indent past the section's
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            if section is not None and line.startswith(" "):
                yield ("note", section, stripped.lstrip("#").strip())
            continue
        m = re.match(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*):(.*)$", line)
        if not m:
            continue
        indent, key, rest = m.groups()
        value, comment = _split_value_comment(rest)
        if not indent:
            if value:
                section = None
                yield ("top", key, value, comment)
            else:
                section = key
                yield ("section", key, comment)
        else:
            parents = parents[:len(indent) // 2 - 1]
            dotted = ".".join([section, *parents, key])
            if value:
                yield ("key", dotted, value, comment)
            else:
                parents.append(key)
                yield ("subsection", dotted, comment)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render(path: Path = DEFAULT_CONFIG) -> str:
    out = [HEADER]
    rows_open = False

    def table_head():
        out.append("| key | default | meaning |")
        out.append("| --- | --- | --- |")

    top = [e for e in parse(path.read_text()) if e[0] == "top"]
    out.append("## Top level\n")
    table_head()
    for _, key, value, comment in top:
        out.append(f"| `{key}` | `{_cell(value)}` | {_cell(comment)} |")
    for entry in parse(path.read_text()):
        kind = entry[0]
        if kind == "section":
            out.append("")
            out.append(f"## {entry[1]}\n")
            if entry[2]:
                out.append(f"{entry[2]}\n")
            rows_open = False
        elif kind == "subsection":
            if rows_open:
                out.append("")
            out.append(f"### {entry[1]}\n")
            if entry[2]:
                out.append(f"{entry[2]}\n")
            rows_open = False
        elif kind == "note":
            if rows_open:
                out.append("")
            out.append(f"*{entry[2]}*\n")
            rows_open = False
        elif kind == "key":
            if not rows_open:
                table_head()
                rows_open = True
            _, key, value, comment = entry
            out.append(f"| `{key}` | `{_cell(value)}` | {_cell(comment)} |")
    return "\n".join(out) + "\n"


def main() -> None:
    sys.stdout.write(render())


if __name__ == "__main__":
    main()

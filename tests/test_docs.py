"""The README and docs/*.md hold no broken link and name no missing file; docs, comments and
docstrings speak of the project, not of how it was developed; the README's results table equals
the JSON it names."""
import json
import re

from conftest import ROOT

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")),
         ROOT / "benchmarks" / "RESULTS.md", ROOT / "models" / "README.md"]

# paths the docs name that a command writes (not in the tree) or that live outside the repository
GENERATED = {
    "benchmarks/results/hct_scratch_alpha_progress.png",   # benchmarks/curriculum_progress.py --out
    "renders/hct-hybrid_beta_2a_ep0000.gif", "renders/belief_beta_2a_ep0000.gif",  # --render 1
    "runs/hct/best.pt", "runs/imitate_alpha/last.pt", "runs/ft_hct_alpha/best.pt",   # train.py examples
    "models/hct_alpha", "hct_beta_old.pt", "results.json", "runs/<name>/last.pt",
    "runs/<train.name>/tb/", "runs/<train.name>/", "renders/",
}
EXTERNAL = ("../shared/", "../../shared/")
EXT = re.compile(r"\.(py|md|json|yaml|yml|png|gif|pt|csv|txt|npz|pgm|toml|sh)$")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
CODE = re.compile(r"`([^`\n]+)`")
TOP_LEVEL = {p.name for p in ROOT.iterdir()}


def _path_like(token):
    token = token.strip().strip("\"'")
    if " " in token or any(c in token for c in "<>{}*=$|") and token not in GENERATED:
        return None
    token = token.split(":")[0] if not token.startswith("generated") else None
    if not token:
        return None
    if "/" in token and (EXT.search(token) or token.endswith("/")):
        return token
    if "/" not in token and EXT.search(token) and token in TOP_LEVEL:
        return token
    return None


def test_links_resolve():
    broken = []
    for page in PAGES:
        for target in LINK.findall(page.read_text()):
            if re.match(r"^[a-z]+://", target) or target.startswith("#"):
                continue
            path = target.split("#")[0]
            if path and not (page.parent / path).exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
    assert not broken, f"broken links: {broken}"


def test_named_paths_exist():
    missing = []
    for page in PAGES:
        for token in CODE.findall(page.read_text()):
            path = _path_like(token)
            if not path or path in GENERATED or path.startswith(EXTERNAL):
                continue
            if not ((ROOT / path).exists() or (page.parent / path).exists()):
                missing.append(f"{page.relative_to(ROOT)}: {path}")
    assert not missing, f"docs name files that do not exist: {missing}"


NARRATION = re.compile(
    r"\b[Ss]ession \d|\b[Ss]essions \d|\b[Ii]ssue \d|\b[Ii]ssues \d|\bas before\b|"
    r"written before it existed|\w_s\d+\b(?=[._ /)`]|$)")


def _sources():
    yield from PAGES
    yield from (ROOT / "hmasar_ti").rglob("*.py")
    yield ROOT / "train.py"
    yield ROOT / "evaluate.py"
    yield from (ROOT / "benchmarks").glob("*.py")
    yield from (ROOT / "configs").rglob("*.yaml")


def test_no_development_narration():
    found = []
    for path in _sources():
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if NARRATION.search(line):
                found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:100]}")
    assert not found, "development narration:\n" + "\n".join(found)


def test_result_files_are_named_by_content():
    dated = [p.name for p in (ROOT / "benchmarks" / "results").rglob("*")
             if re.search(r"_s\d+(?=[._])", p.name)]
    assert not dated, f"result files named by when they were made: {dated}"


def _fmt(r):
    return (f"{r['SR']:.1f} [{r['SR_ci'][0]:.1f}, {r['SR_ci'][1]:.1f}]",
            f"{r['ASC']:.2f} [{r['ASC_ci'][0]:.1f}, {r['ASC_ci'][1]:.1f}]")


def test_readme_results_equal_the_json():
    rows = {(r["policy"], r["scenario"]): r for r in
            json.loads((ROOT / "benchmarks/results/tables_2agents.json").read_text())["results"]}
    checked = 0
    for line in (ROOT / "README.md").read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 8 or not cells[3].startswith("`"):
            continue
        policy = cells[3].split("`")[1]
        assert tuple(cells[4:6]) == _fmt(rows[(policy, "alpha")]), line
        assert tuple(cells[6:8]) == _fmt(rows[(policy, "beta")]), line
        checked += 1
    assert checked >= 6

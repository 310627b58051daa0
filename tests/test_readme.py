"""The README's set-up, main-job and test commands are the ones .ci/run and the docs rely on."""
from conftest import ROOT

SETUP = """python3 -m venv .venv && . .venv/bin/activate
pip install torch==2.13.0          # the CPU build; a bare `torch` pulls a multi-GB CUDA build
pip install -e ".[test,marl,robot]"
"""


def test_setup_and_test_commands():
    readme = (ROOT / "README.md").read_text()
    assert SETUP in readme
    assert "python -m pytest -q" in readme
    ci = (ROOT / ".ci" / "run").read_text()
    assert "pip install -q torch==2.13.0" in ci and 'pip install -q -e ".[test,marl,robot]"' in ci


def test_main_job_command():
    readme = (ROOT / "README.md").read_text()
    assert ("python evaluate.py --policy hct,belief eval.episodes=50 eval.num_envs=50 "
            "eval.scenarios=[beta] --render 1") in readme


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 170

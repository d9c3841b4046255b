"""The README's configuration reference is generated from the config models: it cannot drift."""

from __future__ import annotations

import re

from slam.config import reference_markdown

from .conftest import ROOT, run_slam


def test_readme_configuration_reference_is_current():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"<!-- config-reference:start -->\n(.*?)<!-- config-reference:end -->", text, re.S)
    assert m, "README.md lacks the config-reference markers"
    assert m.group(1) == reference_markdown(), "regenerate with: slam config-reference --markdown (see README)"


def test_every_command_has_help():
    res = run_slam("--help")
    assert res.returncode == 0
    for cmd in ("info", "convert", "run", "batch", "demo", "synth", "perturb", "eval", "report", "view", "config-reference"):
        assert cmd in res.stdout, cmd
        sub = run_slam(cmd, "--help")
        assert sub.returncode == 0 and "Usage" in sub.stdout, cmd

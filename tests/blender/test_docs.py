"""The generated references (issue 38, item 5): docs/settings.md from Settings and docs/cli.md
from the option table stay what scripts/make_docs.py makes of the code, and say what the code
holds."""

import os
import subprocess
import sys

import make_docs

from addon.blender.properties import label
from addon.cli import options
from addon.solver import settings

from .conftest import ROOT


def test_the_committed_references_are_what_the_code_makes():
    p = subprocess.run(
        [sys.executable, os.path.join(ROOT, "scripts", "make_docs.py"), "--check"], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr + p.stdout
    for path, text in make_docs.outputs(label).items():
        with open(path, encoding="utf-8") as fh:
            assert fh.read() == text, f"{path} is out of date: run `make docs`"


def test_every_setting_has_its_row_with_unit_range_default_and_tooltip():
    text = make_docs.settings_reference(label)
    rows = {line.split(" | ")[0].strip("| `"): line for line in text.splitlines() if line.startswith("| `")}
    for f in settings.describe_fields():
        row = rows[f["name"]]
        assert f"| {make_docs._value(f['default'])} |" in row, (f["name"], row)
        assert f["doc"].replace("|", "\\|") in row, f["name"]
        assert label(f) in row and make_docs._range(f) in row, row
    for name, changes in settings.PRESETS.items():
        assert all(f"`{k}` {make_docs._value(v)}" in rows[name] for k, v in changes.items()), rows[name]


def test_a_changed_default_changes_the_reference(monkeypatch):
    """The reference is made from the dataclass: a different default gives a different row."""
    fields = settings.describe_fields()
    changed = [dict(f, default=0.123) if f["name"] == "stiffness_spine" else f for f in fields]
    monkeypatch.setattr(settings, "describe_fields", lambda: changed)
    row = next(
        line for line in make_docs.settings_reference(label).splitlines() if line.startswith("| `stiffness_spine`")
    )
    assert "| 0.123 |" in row and "| 0.05 |" not in row, row


def test_every_option_of_every_subcommand_is_in_the_cli_reference():
    text = make_docs.cli_reference()
    table = {flags[0]: kw for flags, kw in options.OPTIONS}
    for name, (doc, positional, opts) in options.SUBCOMMANDS.items():
        section = text.split(f"## `ridealong {name}`", 1)[1].split("\n## ", 1)[0]
        assert doc[1:] in section, name
        for flag in opts:
            shown = flag if flag.startswith("-") else flag.upper()
            assert f"| `{shown}` |" in section and table[flag]["help"] in section, (name, flag)
        for flag in positional:
            assert options._POSITIONAL[flag] in section, (name, flag)


def test_the_readme_is_a_short_guide_whose_links_lead_somewhere():
    import re

    readme = os.path.join(ROOT, "README.md")
    assert os.path.getsize(readme) <= 15_000, f"README.md is {os.path.getsize(readme)} bytes"
    with open(readme, encoding="utf-8") as fh:
        text = fh.read()
    for heading in ("## Install", "## The two commands", "## A first bake in the UI", "## The command line in brief"):
        assert heading in text, heading
    assert "## Limits" in text and "## Links" in text
    links = re.findall(r"\]\(([^)#]+)(#[^)]*)?\)", text)
    assert len(links) >= 8, links
    for target, anchor in links:
        path = os.path.join(ROOT, target)
        assert os.path.exists(path), target
        if anchor:
            with open(path, encoding="utf-8") as fh:
                slugs = {
                    re.sub(r"[^a-z0-9 -]", "", h.lower()).replace(" ", "-")
                    for h in re.findall(r"(?m)^#+ (.+)$", fh.read())
                }
            assert anchor[1:] in slugs, f"{target}{anchor}: no such heading"

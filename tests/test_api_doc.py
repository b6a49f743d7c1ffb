"""docs/api.md stays in step with the code: top-level names, module names, commands and options."""

import importlib
import re
from pathlib import Path

import typer

import ese_toolkit

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _text():
    return DOC.read_text(encoding="utf-8")


def test_top_level_names_equal_all():
    block = re.search(r"<!-- top-level.*?-->(.*?)<!-- /top-level -->", _text(), flags=re.S).group(1)
    listed = re.findall(r"^- `([A-Za-z_][A-Za-z0-9_]*)`", block, flags=re.M)
    assert sorted(listed) == sorted(ese_toolkit.__all__)
    for name in ese_toolkit.__all__:  # and every one is served
        assert getattr(ese_toolkit, name) is not None


def test_module_names_exist():
    sections = re.split(r"^### ", _text().split("## Commands")[0], flags=re.M)[1:]
    checked = 0
    for sec in sections:
        mods = re.findall(r"`(ese_toolkit(?:\.[a-z_]+)+)`", sec.splitlines()[0])
        if not mods:
            continue
        exported = set().union(*(importlib.import_module(m).__all__ for m in mods))
        for line in re.findall(r"^- (.*)$", sec, flags=re.M):
            head = line.split(":")[0]
            for name in re.findall(r"`([A-Za-z_][A-Za-z0-9_]*)`", head):
                assert name in exported, f"docs/api.md lists {name} under {mods}, which do not export it"
                checked += 1
    assert checked > 60


def test_commands_and_options_documented():
    from ese_toolkit.cli.app import app

    text = _text()
    def walk(c, prefix):
        subs = getattr(c, "commands", None)
        if subs:
            for name, sub in subs.items():
                yield from walk(sub, prefix + [name])
            return
        yield " ".join(prefix), c

    n = 0
    for name, cmd in walk(typer.main.get_command(app), []):
        assert f"### `ese {name}`" in text, name
        section = text.split(f"### `ese {name}`")[1].split("###")[0]
        for p in cmd.params:
            if p.param_type_name == "option" and p.name != "help":
                assert p.opts[0] in section, f"ese {name} {p.opts[0]} is not in docs/api.md"
                n += 1
    assert n > 30


def test_readme_points_at_api_md():
    readme = (DOC.parents[1] / "README.md").read_text(encoding="utf-8")
    assert "../shared" not in readme and "docs/api.md" in readme

import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app

runner = CliRunner()


@pytest.mark.parametrize(
    "args, word",
    [
        (["analyze", "x", "--workers", "abc"], "--workers"),
        (["analyze"], "renders"),
        (["no-such-command"], "No such command"),
        (["render", "toy", "--runs", "many"], "--runs"),
    ],
)
def test_usage_errors_are_one_line_exit_2(args, word):
    r = runner.invoke(app, args)
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("ese: error:") and word in lines[0]


def test_top_level_help_lists_commands():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0
    for cmd in ("analyze", "demo", "render"):
        assert cmd in r.output


@pytest.mark.parametrize("flag", ["--version", "-V"])
def test_version_prints_the_package_version(flag):
    import ese_toolkit

    r = runner.invoke(app, [flag])
    assert r.exit_code == 0
    assert r.output.strip() == f"ese-toolkit {ese_toolkit.__version__}"

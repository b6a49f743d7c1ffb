import pytest
from typer.testing import CliRunner

from ese_toolkit.cli.app import app

runner = CliRunner()


@pytest.mark.parametrize(
    "args, word",
    [
        (["analyze", "x", "--workers", "abc"], "--workers"),
        (["analyze"], "Missing argument 'RENDERS'"),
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


@pytest.mark.parametrize(
    "cmd, usage",
    [
        (["analyze"], "ese analyze [OPTIONS] RENDERS..."),
        (["check"], "ese check [OPTIONS] RENDERS..."),
        (["compare"], "ese compare [OPTIONS] BASELINE CANDIDATE"),
        (["convergence"], "ese convergence [OPTIONS] SET..."),
        (["plot"], "ese plot [OPTIONS] FOLDERS..."),
        (["report"], "ese report [OPTIONS] FOLDERS..."),
        (["render", "toy"], "ese render toy [OPTIONS]"),
    ],
)
def test_usage_lines_name_arguments_in_capitals(cmd, usage):
    r = runner.invoke(app, [*cmd, "--help"], env={"COLUMNS": "200"})
    assert r.exit_code == 0
    line = next(ln for ln in r.output.splitlines() if "Usage:" in ln)
    assert line.split("Usage:")[1].strip() == usage and "{" not in line


def test_extra_arguments_hint_at_quoting(tmp_path):
    r = runner.invoke(app, ["compare", "a", "b", "c.exr", "d.exr"])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "quote a glob" in lines[0] and "d.exr" not in lines[0]


def test_a_command_stops_the_worker_pool_before_exit(render_folder, tmp_path):
    from ese_toolkit import parallel

    r = runner.invoke(app, ["analyze", str(render_folder), "--out", str(render_folder / "inside"), "--workers", "2"])
    assert r.exit_code == 2 and "inside the input folder" in r.output
    assert parallel._POOL.get("pool") is None  # no pool left for the interpreter's exit to race with


def test_extra_arguments_hint_fits_the_command(tmp_path):
    r = runner.invoke(app, ["render", "toy", str(tmp_path / "out")])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1
    assert "takes no positional arguments" in lines[0] and "quote a glob" not in lines[0]


def test_a_list_of_missing_files_is_one_line(tmp_path):
    r = runner.invoke(app, ["analyze", str(tmp_path / "a.exr"), str(tmp_path / "b.exr")])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1
    assert lines[0] == f"ese: error: no such file: {tmp_path / 'a.exr'} (and 1 more: none of the listed files exists)"

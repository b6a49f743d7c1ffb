from typer.testing import CliRunner

from ese_toolkit.cli.app import app


def test_demo_cli_prints_table_and_report(tmp_path):
    out = tmp_path / "demo"
    r = CliRunner().invoke(app, ["demo", "--out", str(out), "--runs", "12", "--size", "32", "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output
    assert "RMSE" in r.output and "mcmc" in r.output and "report:" in r.output
    assert (out / "report.html").is_file()
    # Running it again replaces the previous demo.
    r = CliRunner().invoke(app, ["demo", "--out", str(out), "--runs", "12", "--size", "32", "--workers", "1", "-q"])
    assert r.exit_code == 0, r.output


def test_demo_cli_bad_args_one_line(tmp_path):
    r = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "d"), "--runs", "1"])
    assert r.exit_code == 2 and r.output.strip().startswith("ese: error:") and len(r.output.strip().splitlines()) == 1

"""The read and executor options are declared once (cli/_common.py): every command shows the same help and builds the same ReadSpec."""

import pytest
import typer

from ese_toolkit.cli import _common
from ese_toolkit.cli.app import app
from ese_toolkit.errors import InputError
from ese_toolkit.spec import ReadSpec

SHARED = {
    "--color": _common.COLOR_HELP,
    "--layer": _common.LAYER_HELP,
    "--channels": _common.CHANNELS_HELP,
    "--reference-layer": _common.REFERENCE_LAYER_HELP,
    "--reference-channels": _common.REFERENCE_CHANNELS_HELP,
    "--input-transfer": _common.INPUT_TRANSFER_HELP,
    "--crop": _common.CROP_HELP,
    "--workers": _common.WORKERS_HELP,
    "--dask": _common.DASK_HELP,
}
READERS = ("analyze", "check", "compare", "convergence")


def _options(name):
    cmd = typer.main.get_command(app).commands[name]
    return {p.opts[0]: p for p in cmd.params if p.param_type_name == "option"}


def test_every_reader_shows_one_help_per_shared_option():
    seen = {opt: 0 for opt in SHARED}
    for name in READERS:
        opts = _options(name)
        for opt, text in SHARED.items():
            if opt in opts:
                assert opts[opt].help == text, f"ese {name} {opt} has its own help"
                seen[opt] += 1
        for opt in ("--color", "--layer", "--channels", "--input-transfer", "--crop", "--workers"):
            assert opt in opts, f"ese {name} lacks {opt}"
        assert opts["--color"].default == "luminance"
    assert seen["--reference-layer"] == 3 and seen["--color"] == 4


def test_cli_read_spec_parses_what_is_typed():
    spec = _common.cli_read_spec(layer="beauty", channels="R, G,B", reference_channels="Y", color="rgb", crop="1,2,3,4",
                                 input_transfer="srgb")
    assert spec == ReadSpec(layer="beauty", channels=("R", "G", "B"), reference_channels=("Y",), color="rgb", crop=(1, 2, 3, 4),
                            input_transfer="srgb")
    with pytest.raises(InputError, match="--crop must be X,Y,W,H"):
        _common.cli_read_spec(crop="1,2,3")
    with pytest.raises(InputError, match="--channels must list channel names"):
        _common.cli_read_spec(channels=" , ")
    with pytest.raises(InputError, match="color must be one of"):
        _common.cli_read_spec(color="grey")

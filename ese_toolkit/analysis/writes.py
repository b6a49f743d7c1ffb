"""Writing the EXR outputs of :meth:`Analysis.save <ese_toolkit.analysis.Analysis.save>`: which compression each file gets, and one writer thread."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["SAVED_COMPRESSION", "TABLES_S", "ExrWrites", "saved_compression", "write_seconds"]

#: Lossless compression of each EXR file ``Analysis.save`` writes, by stem (measured on render statistics,
#: ``benchmarks/bench_outputs.py``, ``docs/benchmarks.md`` "Writing the outputs"): ZIP gains 0-6 % over
#: no compression on float32 noise-like pixels and most of its gain on renders comes from constant regions
#: (a black background: zero mean, spread and error), which RLE takes at about a third of ZIP's CPU; the
#: spectrum has no constant region, so it is stored as it is. The pixels read back are the ones written.
SAVED_COMPRESSION: dict[str, str] = {"mean": "RLE", "std": "RLE", "sdpp": "RLE", "mean_error": "RLE", "error_lowest": "RLE",
                                     "error_median": "RLE", "error_highest": "RLE", "spectrum": "NO"}

#: CPU seconds of the tables (JSON, CSV, npz), and per MB of float32 pixels by compression (to split the figures evenly).
TABLES_S = 0.05
_S_PER_MB = {"NO": 0.0015, "RLE": 0.0035, "ZIPS": 0.009, "ZIP": 0.009, "PIZ": 0.035}


def saved_compression(name: str) -> str:
    """The compression ``Analysis.save`` writes ``<name>.exr`` with (:data:`SAVED_COMPRESSION`; RLE for a name it does not list)."""
    return SAVED_COMPRESSION.get(name, "RLE")


def write_seconds(images: dict[str, np.ndarray]) -> float:
    """Estimated CPU seconds of writing ``images`` (float32)."""
    return sum(np.size(img) * 4e-6 * _S_PER_MB[saved_compression(k)] for k, img in images.items())


@dataclass
class ExrWrites:
    """The EXR outputs being written by one thread of this process (OpenEXR compresses without the interpreter lock)."""

    thread: threading.Thread
    errors: list[BaseException]

    @classmethod
    def start(cls, out: Path, images: dict[str, np.ndarray]) -> ExrWrites:
        from ..io import write_exr

        errors: list[BaseException] = []

        def run() -> None:
            try:
                for name, img in images.items():
                    write_exr(out / f"{name}.exr", img, compression=saved_compression(name))
            except BaseException as exc:  # raised again by wait(), in the caller's thread
                errors.append(exc)

        t = threading.Thread(target=run, name="ese-exr-writes")
        t.start()
        return cls(t, errors)

    def wait(self) -> None:
        """Wait for the files; an error writing one is raised here."""
        self.thread.join()
        if self.errors:
            raise self.errors[0]

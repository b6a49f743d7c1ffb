"""A reader that crashes its process on chosen files, for the worker-crash tests.

``install()`` (run in each pool worker through
``ese_toolkit.parallel.WORKER_SETUP``) wraps the OpenEXR reader:

- a file whose name contains ``abort`` calls ``os.abort()`` (SIGABRT), every time;
- a file whose name contains ``killonce`` kills its process with SIGKILL the
  first time it is read (a marker in ``<folder>/../killed/`` remembers it),
  as an out-of-memory kill would.

Importing the module changes nothing.
"""

from __future__ import annotations

import faulthandler
import os
import signal
from pathlib import Path

__all__ = ["install"]


def install() -> None:
    from ese_toolkit.io import readers

    inner = readers.READ_IMAGE_METHODS["OpenEXR"]

    def crashing(path, **kw):
        p = Path(path)
        if "abort" in p.name:
            faulthandler.disable()  # pytest's dump of the worker's stack is noise here
            os.abort()
        if "killonce" in p.name:
            marks = p.parent.parent / "killed"
            marks.mkdir(exist_ok=True)
            m = marks / p.name
            if not m.exists():
                m.touch()
                os.kill(os.getpid(), signal.SIGKILL)
        return inner(path, **kw)

    readers.READ_IMAGE_METHODS["OpenEXR"] = crashing

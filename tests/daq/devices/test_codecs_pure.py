"""The protocol codecs stay pure: importing them loads no threads, sockets, serial port or python-can."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

CODECS = ("daq.devices.xbus_codec", "daq.devices.rft80_codec", "daq.devices.mvn_codec")
IO_MODULES = ("threading", "socket", "serial", "can", "daq.devices.base")


def test_codec_modules_import_no_io() -> None:
    code = (
        "import sys\n"
        + "".join(f"import {name}\n" for name in CODECS)
        + f"print(','.join(m for m in {IO_MODULES!r} if m in sys.modules))\n"
    )
    root = str(Path(__file__).resolve().parents[3])  # this checkout, whatever is installed
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH"))))}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert proc.stdout.strip() == ""

"""``hybridform.load`` refuses what is not a model file before reading it, as the CLI does:
a device (``/dev/zero`` would be read until memory runs out) and a file beyond the size
bound are refused with the file named and the fix, nothing read."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import hybridform as hf
from hybridform.model import MAX_MODEL_BYTES


def _load_in_child(path: str) -> subprocess.CompletedProcess:
    # a child with a deadline: the old behaviour (reading /dev/zero to exhaustion) must not
    # take the test process's memory with it
    code = ("import sys, hybridform as hf\n"
            "try:\n    hf.load(sys.argv[1])\nexcept hf.ModelError as e:\n    print(e)\n    sys.exit(2)\n")
    return subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="needs /dev/zero (Linux)")
def test_a_device_is_refused_before_reading():
    r = _load_in_child("/dev/zero")
    assert r.returncode == 2, r.stderr[-500:]
    assert "/dev/zero" in r.stdout and "is a device, not a regular file" in r.stdout and "fix:" in r.stdout


def test_a_file_beyond_the_bound_is_refused(tmp_path):
    p = tmp_path / "huge.toml"
    with open(p, "wb") as fh:  # sparse: no disk is used
        fh.truncate(MAX_MODEL_BYTES + 1)
    with pytest.raises(hf.ModelError, match=r"more than the 256 MB a model file may have"):
        hf.load(p)

"""The official openpi-client as a real peer of `mmhri serve`.

openpi-client pins numpy < 2, so it lives in its own virtual environment (made on first use
under build/, from PyPI; the test skips with the reason if that cannot be done).
"""

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest

from mmhri.policy import codec

ROOT = Path(__file__).resolve().parents[2]
ENV = ROOT / "build" / "openpi-client-env"
PIN = "openpi-client==0.1.2"
EXTRA = "typing_extensions"  # imported by openpi-client 0.1.2 but not declared in its metadata


def openpi_python() -> Path:
    py = ENV / "bin" / "python"
    if (
        py.exists()
        and subprocess.run([py, "-c", "import openpi_client.websocket_client_policy"], capture_output=True).returncode
        == 0
    ):
        return py
    venv.create(ENV, with_pip=True, clear=True)
    r = subprocess.run([py, "-m", "pip", "install", "-q", PIN, EXTRA], capture_output=True, text=True, timeout=600)
    if r.returncode:
        pytest.skip(f"cannot install {PIN} into {ENV}: {r.stderr.strip().splitlines()[-1:]}")
    return py


@pytest.fixture(scope="module")
def peer_python():
    return os.environ.get("MMHRI_OPENPI_PYTHON") or openpi_python()


def test_openpi_client_gets_chunks_from_mmhri_serve(server, peer_python):
    r = subprocess.run(
        [str(peer_python), str(Path(__file__).with_name("openpi_peer.py")), str(server.bound_port), "s3cret"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["numpy"].startswith("1.")  # really the pinned openpi environment
    assert got["metadata"]["server"] == "mmhri" and got["metadata"]["action_horizon"] == 20
    assert got["actions_shape"] == [20, 14] and got["actions_dtype"] == "float32"
    assert got["object"] == "cup" and got["stage"] == "pause" and got["n_points"] == 25
    assert got["error"] is not None and "state" in got["error"]  # openpi-client raises on the text frame
    assert got["again_shape"] == [20, 14]  # and the connection survived it
    reference = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.int64(7), "c": "text", "d": [1, 2.5, None]}
    assert codec.packb(reference).hex() == got["reference_hex"]  # byte-identical encoding
    back = codec.unpackb(bytes.fromhex(got["reference_hex"]))
    assert np.array_equal(back["a"], reference["a"]) and back["b"] == 7 and back["b"].dtype == np.int64


def test_interpreter_is_not_ours(peer_python):
    assert Path(peer_python).resolve() != Path(sys.executable).resolve()

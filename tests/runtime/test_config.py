"""The runtime configuration: one tracker for serve, live, trials and demo; bad files are one line."""

import subprocess
import sys

import pytest

from mmhri.errors import MmhriError
from mmhri.reasoning.stage import TrackerConfig
from mmhri.runtime.config import RuntimeConfig, runtime_config


def test_defaults_are_the_measured_tracker():
    cfg = runtime_config()
    assert cfg == RuntimeConfig() and cfg.tracker == TrackerConfig() and cfg.tracker.safety_distance_m == 1.2
    assert "safety distance 1.20 m" in cfg.describe()


def test_a_toml_file_overrides_and_is_checked(tmp_path):
    good = tmp_path / "rt.toml"
    good.write_text("[tracker]\nsafety_distance_m = 1\nstale_after_s = 0.25\n")
    cfg = runtime_config(good)
    assert not cfg.compile_perception and "perception step eager" in cfg.describe()
    assert (
        cfg.tracker.safety_distance_m == 1.0
        and cfg.tracker.stale_after_s == 0.25
        and cfg.tracker.confirm_k == TrackerConfig().confirm_k
    )
    for text, msg in [
        ("[tracker]\nsafety_distnce_m = 1\n", "unknown key tracker.safety_distnce_m"),
        ("[tracker]\nconfirm_k = 2.5\n", "tracker.confirm_k: expected int"),
        ("[tracker]\nconfirm_k = 9\n", "invalid confirm_k"),
        ("[tracker]\nsafety_distance_m = true\n", "expected float"),
        ("speed = 3\n", "unknown key 'speed'"),
        ("checkpoint = 'no/such/dir'\n", "not a checkpoint directory"),
        ("[tracker\n", "not a valid UTF-8 TOML"),
        ("compile_perception = 1\n", "compile_perception: expected bool"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        with pytest.raises(MmhriError, match=msg):
            runtime_config(bad)
    latin = tmp_path / "latin.toml"
    latin.write_bytes(b"# caf\xe9\n")
    with pytest.raises(MmhriError, match="UTF-8"):
        runtime_config(latin)


def test_the_cli_refuses_a_bad_config_in_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker]\npause_on = 0\n")
    r = subprocess.run(
        [sys.executable, "-m", "mmhri.cli", "trials", "--episodes", "1", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "invalid pause_on" in r.stderr and "Traceback" not in r.stderr

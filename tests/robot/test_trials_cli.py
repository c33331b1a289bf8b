"""The closed loop through the CLI: a short trials run (scores computed from the run) and the main demo."""

import json
import subprocess
import sys

import pytest


def mmhri(*args, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", "mmhri.cli", *map(str, args)], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.slow
def test_trials_json_has_table_ii_shape_with_computed_scores():
    res = mmhri("trials", "--condition", "clear", "--episodes", "2", "--workers", "2", "--json")
    assert res.returncode == 0, res.stderr[-2000:]
    tab = json.loads(res.stdout)["table"]
    assert set(tab) == {
        "Side Decision & Grasping",
        "Object Delivery",
        "Box Retrieval",
        "Collision Avoidance",
        "Pause When Blind",
    }
    assert tab["Pause When Blind"]["radar"]["n"] == 0  # no fault injected: the row does not apply
    side = tab["Side Decision & Grasping"]
    assert (
        side["MA"] == 100.0 and side["rgb"]["Success"] == 100.0
    )  # true states / a camera that sees: the policy delivers
    assert side["radar"]["PA"] in (0.0, 50.0, 100.0) and side["radar"]["n"] == 2
    assert tab["Collision Avoidance"]["radar"]["n"] == 1  # trial 1 of 2 steps close


@pytest.mark.slow
def test_a_radar_that_dies_mid_delivery_makes_the_robot_pause_and_hold_still():
    res = mmhri(
        "trials",
        "--condition",
        "occlusion",
        "--episodes",
        "1",
        "--workers",
        "1",
        "--fault",
        "stall",
        "--modes",
        "radar",
        "--json",
    )
    assert res.returncode == 0, res.stderr[-2000:]
    out = json.loads(res.stdout)
    blind = out["table"]["Pause When Blind"]["radar"]
    assert out["fault"] == "stall" and blind["n"] == 1 and blind["PA"] == 100.0 and blind["Success"] == 100.0
    assert "safety distance 1.20 m" in out["runtime"]  # scored with the served configuration


def test_trials_bad_condition_is_one_line():
    res = mmhri("trials", "--condition", "moon")
    assert res.returncode == 2 and "--condition must be one of" in res.stderr and res.stderr.strip().count("\n") == 0


@pytest.mark.slow
def test_demo_runs_the_closed_loop_and_writes_its_report(tmp_path):
    out = tmp_path / "demo"
    res = mmhri("demo", "-o", out)
    assert res.returncode == 0, res.stderr[-2000:]
    for name in ("adc_data.cfg", "adc_data.bin", "timeline.json", "report.png"):
        assert (out / name).stat().st_size > 0, name
    tl = json.loads((out / "timeline.json").read_text())
    assert len(tl["t_s"]) > 200 and set(tl["stage"]) <= {"idle", "deliver", "wait", "retrieve", "pause"}
    assert "pause" in tl["stage"]  # at least while nothing is seen yet and while the person is close
    done = {k: v[1] for k, v in tl["scores"].items()}
    # the shipped model in the occluded office, seed 0 (docs/results.md): the whole task is done
    assert done["Object Delivery"] and done["Box Retrieval"] and done["Collision Avoidance"], tl["scores"]
    processed = mmhri("radar", "process", out / "adc_data.cfg", out / "adc_data.bin", "-o", tmp_path / "p.npz")
    assert processed.returncode == 0, processed.stderr  # the demo's radar frames are a real capture

"""The layer arrows: every package imports only the layers below it (every import, lazy ones too)."""

import ast
from pathlib import Path

import mmhri

SRC = Path(mmhri.__file__).parent
BASE = {"constants", "errors", "labels", "io_utils", "embodiment", "cluster"}  # the definitions everyone shares
# What each layer may use besides BASE and itself. The simulator is a radar source: the data layer
# generates from it, the simulated robot and the live sources run it; perception never sees it.
BELOW = {
    "radar": set(),
    "dsp": {"radar"},
    "sim": {"radar"},
    "data": {"radar", "dsp", "sim"},
    "perception": {"radar", "dsp", "data"},
    "reasoning": {"perception"},
    "policy": {"radar", "dsp", "data", "perception", "reasoning"},
    "runtime": {"radar", "dsp", "perception", "reasoning", "policy"},
    "robot": {"radar", "dsp", "sim", "data", "perception", "reasoning", "policy", "runtime"},
    "live": {"radar", "dsp", "sim", "perception", "reasoning", "runtime"},
    "viz": {"dsp", "perception", "reasoning"},
    "server": {"radar", "dsp", "sim", "data", "perception", "reasoning", "policy", "runtime", "robot", "live"},
}
TOP = {"commands", "cli", "__init__"}  # the command line may use every layer


def _imported_layers(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        out |= {n.split(".")[1] for n in names if n.startswith("mmhri.")}
    return out


def test_no_layer_arrow_runs_back_up():
    wrong = []
    for path in sorted(SRC.rglob("*.py")):
        layer = path.relative_to(SRC).parts[0].removesuffix(".py")
        if layer in TOP:
            continue
        assert layer in BELOW or layer in BASE, f"{path}: a package the layer table does not know"
        allowed = BASE | BELOW.get(layer, set()) | {layer}
        wrong += [f"{path.relative_to(SRC)} imports mmhri.{x}" for x in sorted(_imported_layers(path) - allowed)]
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_a_backward_arrow(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from mmhri.robot.env import DeliveryEnv\n")
    assert _imported_layers(bad) == {"robot"}
    assert "robot" not in BELOW["policy"] and "sim" not in BELOW["perception"] and "sim" not in BELOW["policy"]


def test_worker_pools_start_fresh_interpreters_with_one_blas_thread():
    """Workers forked from a process whose BLAS thread pool is loaded can spin forever in LAPACK
    (trial workers hung in `eigvalsh`); every pool the project starts spawns fresh interpreters
    whose OpenBLAS runs on one thread, and leaves this process's environment as it was."""
    import os

    from mmhri.cluster import process_pool

    before = os.environ.get("OPENBLAS_NUM_THREADS")
    with process_pool(2) as pool:
        assert pool.submit(os.getenv, "OPENBLAS_NUM_THREADS").result() == "1"
        assert pool._mp_context.get_start_method() == "spawn"
    assert os.environ.get("OPENBLAS_NUM_THREADS") == before
    src = "\n".join(p.read_text() for p in SRC.rglob("*.py"))
    assert src.count("ProcessPoolExecutor(") == 1  # the one in `process_pool`


def test_a_simulator_process_keeps_freed_memory_on_glibc():
    """`keep_freed_memory` (glibc's mallopt) takes effect where the C library is glibc, and the
    simulator and training ask for it; elsewhere it is a no-op that says so."""
    import platform
    import subprocess
    import sys

    code = (
        "from mmhri.cluster import keep_freed_memory as k; from mmhri.radar.profiles import load_profile;"
        "from mmhri.sim.scene import load_scene; from mmhri.sim.simulator import SceneSimulator;"
        "SceneSimulator(load_profile(), load_scene('office')); print(k.cache_info().misses, k())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    calls, took = out.stdout.split()
    assert calls == "1"  # the simulator asked for it
    assert took == str(platform.system() == "Linux" and platform.libc_ver()[0] == "glibc")

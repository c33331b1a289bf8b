"""Fine-tuning pi0.5 in openpi on demonstrations recorded by `mmhri demos record`.

openpi reads LeRobot datasets through its ALOHA data config: a repack transform renames the
dataset's keys to the policy's inputs, the prompt comes from each frame's task (the structured
instruction, `prompt_from_task`), and actions are read as chunks of `ACTION_HORIZON` steps from
the "action" key. `OPENPI_REPACK` is that mapping for mmHRI's datasets, `check_for_openpi` what
a dataset must hold for it (every key, shape, the frame rate, episodes long enough for a chunk);
docs/demos.md has the openpi TrainConfig that uses them.
"""

from __future__ import annotations

from mmhri.policy.protocol import ACTION_DIM, IMAGE_KEYS, IMAGE_SHAPE

ACTION_HORIZON = 20  # steps per chunk: what mmHRI's server returns and pi0.5 is fine-tuned to predict
OPENPI_IMAGES = {k: f"observation.images.{k}" for k in IMAGE_KEYS}  # openpi camera name -> dataset key
OPENPI_REPACK = {
    "images": OPENPI_IMAGES,
    "state": "observation.state",
    "actions": "action",
}


def check_for_openpi(info: dict, episode_lengths: list[int], task_texts: list[str]) -> list[str]:
    """What stops openpi's ALOHA data config from training on a LeRobot dataset (empty: nothing).

    `info`: meta/info.json; `episode_lengths`: frames per episode; `task_texts`: the task table."""
    problems = []
    feats = info.get("features", {})
    want = {
        **{key: ("video", [IMAGE_SHAPE[1], IMAGE_SHAPE[2], IMAGE_SHAPE[0]]) for key in OPENPI_IMAGES.values()},
        OPENPI_REPACK["state"]: ("float32", [ACTION_DIM]),
        OPENPI_REPACK["actions"]: ("float32", [ACTION_DIM]),
        "task_index": ("int64", [1]),
    }
    for key, (dtype, shape) in want.items():
        f = feats.get(key)
        if f is None:
            problems.append(f"no feature {key}")
        elif f.get("dtype") != dtype or list(f.get("shape", [])) != shape:
            problems.append(f"{key}: {f.get('dtype')} {f.get('shape')}, openpi's ALOHA inputs need {dtype} {shape}")
    if info.get("codebase_version") != "v3.0":
        problems.append(f"LeRobot codebase_version {info.get('codebase_version')}, not v3.0")
    if not info.get("fps"):
        problems.append("no fps")
    short = [i for i, n in enumerate(episode_lengths) if n < ACTION_HORIZON]
    if short:
        problems.append(f"episodes {short[:5]} are shorter than one {ACTION_HORIZON}-step action chunk")
    if not task_texts or any(not t.strip() for t in task_texts):
        problems.append("an empty task text: the prompt would be empty")
    return problems

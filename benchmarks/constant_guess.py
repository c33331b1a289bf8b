"""The constant guess: the mean training root and root-normalised pose, scored on other splits.

What any learned localisation and pose must beat. TE and MPJPE as `mmhri evaluate` reports them
(`mmhri.perception.metrics.pose_errors`), and MPJPE per joint.

    python benchmarks/constant_guess.py --data DATASET [--train clear_train+random_train] \
        [--splits clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val]
"""

from __future__ import annotations

import argparse

import numpy as np

from mmhri.data.format import Dataset
from mmhri.perception.metrics import pose_errors

SPLITS = "clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val"


def root_and_pose(ds: Dataset, split: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(root [N, 3], pose [N, J, 3] = joints − root, episode index [N]) over the split's frames."""
    roots, poses, episode = [], [], []
    for i, ep in enumerate(ds.episodes(split)):
        a = ds.load(ep, ("joints_m", "root_m"))
        roots.append(a["root_m"])
        poses.append(a["joints_m"] - a["root_m"][:, None])
        episode.append(np.full(len(a["root_m"]), i))
    return np.concatenate(roots), np.concatenate(poses), np.concatenate(episode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--train", default="clear_train+random_train")
    ap.add_argument("--splits", default=SPLITS)
    args = ap.parse_args()
    ds = Dataset(args.data)
    parts = [root_and_pose(ds, s) for s in args.train.split("+")]
    mean_root = np.concatenate([p[0] for p in parts]).mean(0)
    mean_pose = np.concatenate([p[1] for p in parts]).mean(0)
    print(f"constant guess from {args.train}: root {np.round(mean_root, 2)} m")
    joints = ", ".join(ds.manifest["joints"])
    print(f"{'split':22s} {'TE (cm)':>8s} {'MPJPE (cm)':>11s}   MPJPE per joint (cm): {joints}")
    for split in args.splits.split(","):
        root, pose, episode = root_and_pose(ds, split)
        guess_root = np.broadcast_to(mean_root, root.shape)
        guess_pose = np.broadcast_to(mean_pose, pose.shape)
        e = pose_errors(root, guess_root, pose, guess_pose, episode)
        per_joint = 100 * np.linalg.norm(guess_pose - pose, axis=-1).mean(0)
        print(f"{split:22s} {e['TE_cm']:8.1f} {e['MPJPE_cm']:11.1f}   {' '.join(f'{v:5.1f}' for v in per_joint)}")


if __name__ == "__main__":
    main()

"""The constant guess: the mean training root and root-normalised pose, scored on other splits.

What any learned localisation and pose must beat. TE and MPJPE as `mmhri evaluate` reports them
(`mmhri.perception.metrics.pose_errors`), and MPJPE per joint, for three constant poses:

- `radar`: the mean pose in the radar frame (what a head that ignores the person's place gives);
- `radial`: the mean pose in the person's radial frame (`mmhri.perception.person_frame`), turned
  by the *true* root's azimuth — what the frame alone buys a head that knows where the person is;
- `radial+action`: the same, one mean per *true* action class — what knowing the action adds;
- `prior+action`: the pose prior (`mmhri.perception.train.pose_prior`: one *median* per class in
  the radial frame, what the pose head's L1-like loss converges to), for the true action class.

- `prior+habits`: the same median, one per true class *and* the subject's habits the class does
  not tell (seated or standing, the waving hand: `sim.motion.Subject`, rebuilt from the episode's
  subject seed, `data.generate.subject_seed_of`) — what a pose head that knew them could serve;
- `nearest K`: the pose prototype nearest the true pose (`mmhri.perception.train.pose_prototypes`,
  k-means of the training poses in the radial frame) — what a choice over K prototypes
  (`DRPConfig.pose_prototypes`) serves at best without its residual.

All but the first two use labels no model has (the true root, the true action, the habits, the
true pose): bounds to read the learned pose against, not methods.

With `--checkpoint CK`, the model's own MPJPE on each split (`evaluate.predict_split`, the served
path), overall and per habits (standing / seated x right / left hand): where its pose error is;
and for a model with a root track, how often the side of the moving returns near the served root
(`pose_track.pose_cues`) names the waving hand in the wave frames that have such returns.

    python benchmarks/constant_guess.py --data DATASET [--train clear_train+random_train] [--prototypes 32] \
        [--splits clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val] \
        [--checkpoint CK]
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np
import torch

from mmhri.data.format import Dataset
from mmhri.data.generate import subject_seed_of
from mmhri.labels import ACTIONS, AZIMUTH_WAVE, RADIAL_WAVE
from mmhri.perception.checkpoint import load_checkpoint, shipped_checkpoint
from mmhri.perception.drp import DRPConfig
from mmhri.perception.evaluate import predict_split
from mmhri.perception.metrics import pose_errors
from mmhri.perception.person_frame import from_radial, to_radial
from mmhri.perception.train import nearest_prototype, pose_prior, pose_prototypes
from mmhri.sim.motion import make_subject

HABITS = 4  # seated or not x left hand or not: the groups of `prior+habits`
HABIT_NAMES = ("standing right", "standing left", "seated right", "seated left")  # index 2 · seated + left

SPLITS = "clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val"


def load_split(ds: Dataset, split: str) -> dict[str, np.ndarray]:
    """root [N, 3], pose [N, J, 3] = joints − root, radial pose [N, J, 3], action [N], episode [N],
    habits [N] (2 · seated + left hand; -1 where the dataset does not tell its subjects)."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("root", "pose", "action", "episode", "habits")}
    for i, ep in enumerate(ds.episodes(split)):
        a = ds.load(ep, ("joints_m", "root_m", "action"))
        parts["root"].append(a["root_m"])
        parts["pose"].append(a["joints_m"] - a["root_m"][:, None])
        parts["action"].append(a["action"].astype(np.int64))
        parts["episode"].append(np.full(len(a["root_m"]), i))
        record = ds.meta(ep)
        seed = subject_seed_of(record, ds.manifest.get("info", {}))
        habits = -1
        if seed is not None:
            subject = make_subject(record["subject"], np.random.default_rng(seed))
            habits = 2 * int(subject.sits) + int(subject.hand == "left")
        parts["habits"].append(np.full(len(a["root_m"]), habits))
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["radial"] = to_radial(torch.from_numpy(out["pose"]), torch.from_numpy(out["root"])).numpy()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--train", default="clear_train+random_train")
    ap.add_argument("--splits", default=SPLITS)
    ap.add_argument("--prototypes", type=int, default=32, help="K of the `nearest K` bound")
    ap.add_argument("--checkpoint", help="also the model's MPJPE per habits (a DRP checkpoint, or 'shipped')")
    args = ap.parse_args()
    ds = Dataset(args.data)
    parts = [load_split(ds, s) for s in args.train.split("+")]
    train = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    mean_root = train["root"].mean(0)
    mean_pose = train["pose"].mean(0)
    mean_radial = train["radial"].mean(0)
    radial_by_action = np.stack([train["radial"][train["action"] == k].mean(0) for k in range(len(ACTIONS))])
    cfg = DRPConfig(n_classes=len(ACTIONS), pose_frame="radial", pose_prototypes=args.prototypes)
    joints_m, root_m = torch.from_numpy(train["pose"] + train["root"][:, None]), torch.from_numpy(train["root"])
    prior = pose_prior(joints_m, root_m, torch.from_numpy(train["action"]), replace(cfg, pose_prototypes=0)).numpy()
    # one median per (class, habits): the prior's classes times HABITS (a group without frames: its class's)
    grouped = torch.from_numpy(train["action"] * HABITS + train["habits"].clip(min=0))
    prior_habits = pose_prior(joints_m, root_m, grouped, replace(cfg, n_classes=len(ACTIONS) * HABITS)).numpy()
    prior_habits = np.where(
        np.bincount(grouped.numpy(), minlength=len(prior_habits))[:, None, None] > 0,
        prior_habits,
        np.repeat(prior, HABITS, axis=0),
    )
    prototypes = pose_prototypes(joints_m, root_m, cfg)
    model = None
    if args.checkpoint:
        model, _ = load_checkpoint(shipped_checkpoint() if args.checkpoint == "shipped" else args.checkpoint)
    print(f"constant guess from {args.train}: root {np.round(mean_root, 2)} m")
    joints = ", ".join(ds.manifest["joints"])
    print(f"{'split':22s} {'TE (cm)':>8s} {'pose guess':>14s} {'MPJPE (cm)':>11s}   MPJPE per joint (cm): {joints}")
    for split in args.splits.split(","):
        s = load_split(ds, split)
        root = torch.from_numpy(s["root"])
        guesses = {
            "radar": np.broadcast_to(mean_pose, s["pose"].shape),
            "radial": from_radial(torch.from_numpy(np.broadcast_to(mean_radial, s["pose"].shape).copy()), root).numpy(),
            "radial+action": from_radial(torch.from_numpy(radial_by_action[s["action"]]), root).numpy(),
            "prior+action": from_radial(torch.from_numpy(prior[s["action"]]), root).numpy(),
        }
        if (s["habits"] >= 0).all() and (train["habits"] >= 0).all():
            group = torch.from_numpy(s["action"] * HABITS + s["habits"])
            guesses["prior+habits"] = from_radial(torch.from_numpy(prior_habits[group]), root).numpy()
        nearest = nearest_prototype(torch.from_numpy(s["pose"]), root, prototypes, cfg)
        guesses[f"nearest {args.prototypes}"] = from_radial(prototypes[nearest], root).numpy()
        guess_root = np.broadcast_to(mean_root, s["root"].shape)
        for name, guess in guesses.items():
            e = pose_errors(s["root"], guess_root, s["pose"], guess, s["episode"])
            per_joint = 100 * np.linalg.norm(guess - s["pose"], axis=-1).mean(0)
            cells = " ".join(f"{v:5.1f}" for v in per_joint)
            print(f"{split:22s} {e['TE_cm']:8.1f} {name:>14s} {e['MPJPE_cm']:11.1f}   {cells}")
        if model is not None:
            p = predict_split(model, ds, split)
            err_cm = 100 * np.linalg.norm(p["pose_pred"] - p["pose_true"], axis=-1).mean(-1)
            groups = {"all": np.ones(len(err_cm), bool)}
            if (s["habits"] >= 0).all():
                groups |= {name: s["habits"] == h for h, name in enumerate(HABIT_NAMES)}
            cells = "  ".join(f"{g} {err_cm[m].mean():.1f} ({m.mean():.0%})" for g, m in groups.items() if m.any())
            print(f"{split:22s} the model's MPJPE (cm, share of frames): {cells}")
            if "pose_cues" in p and (s["habits"] >= 0).all():  # the waving hand, as the pose track's cues see it
                wave = np.isin(s["action"], [AZIMUTH_WAVE, RADIAL_WAVE])
                seen = wave & (p["pose_cues"][:, 1] > 0)  # moving returns near the served root
                left = s["habits"] % 2 == 1  # facing the radar, the left hand is on the radar's right (x' > 0)
                says = (p["pose_cues"][:, 0] > 0) == left
                print(
                    f"{split:22s} the waving hand in the cloud: moving returns near the served root in "
                    f"{seen.sum() / max(wave.sum(), 1):.0%} of wave frames; their side names the hand in "
                    f"{says[seen].mean():.1%} of those"
                )


if __name__ == "__main__":
    main()

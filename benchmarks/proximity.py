"""The non-learned proximity check on labelled radar data: how often it pauses for nothing, how
often it catches a person inside the safety distance.

    python benchmarks/proximity.py --data DATASET [--splits a,b] [--safety-m 1.2]

Per split, frame by frame through each episode (as on the robot): the share of frames where the
check trips while the person's true root is beyond the safety distance plus 0.3 m (false
pauses), and the share of frames with the person inside the safety distance where it trips
(hits; 'n/a' when no frame of the split has the person that close). No model is involved.
"""

from __future__ import annotations

import argparse

import numpy as np

from mmhri.data.format import Dataset
from mmhri.dsp.pointcloud import noise_floor_db
from mmhri.reasoning.proximity import ProximityCheck, ProximityConfig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument(
        "--splits",
        default="clear_test,occlusion_test,cross_env_test,unseen_subject_test,unseen_clutter_test,random_val",
    )
    ap.add_argument("--safety-m", type=float, default=1.2)
    ap.add_argument("--min-points", type=int, default=ProximityConfig().min_points)
    ap.add_argument("--min-speed", type=float, default=ProximityConfig().min_speed_mps)
    args = ap.parse_args()
    ds = Dataset(args.data)
    cfg = ProximityConfig(min_points=args.min_points, min_speed_mps=args.min_speed)
    print(
        f"proximity check: >= {cfg.min_points} moving returns (>= {cfg.min_speed_mps} m/s) in {cfg.window_frames} "
        f"frames inside {args.safety_m} m"
    )
    print("| split | frames | false pauses (person > safety + 0.3 m) | frames with the person inside | hits |")
    print("|---|---|---|---|---|")
    for split in [s for s in args.splits.split(",") if s in ds.splits]:
        far_trips = far = near = near_trips = 0
        for ep in ds.episodes(split):
            a = ds.load(ep, ("points", "points_valid", "root_m", "rd"))
            chk = ProximityCheck(cfg, args.safety_m)
            dist = np.hypot(a["root_m"][:, 0], a["root_m"][:, 1])
            for i in range(len(dist)):
                # the frame's floor from its stored RD map, as the session's DSP gives it (stored float16: ~0.01 dB)
                floor = noise_floor_db(a["rd"][i].astype(np.float32)) if "rd" in a else None
                tripped = chk.update(a["points"][i], a["points_valid"][i], floor) is not None
                if dist[i] > args.safety_m + 0.3:
                    far += 1
                    far_trips += tripped
                elif dist[i] < args.safety_m:
                    near += 1
                    near_trips += tripped
        hit = f"{100 * near_trips / near:.1f} %" if near else "n/a"
        print(f"| {split} | {far + near} | {100 * far_trips / max(far, 1):.2f} % | {near} | {hit} |")


if __name__ == "__main__":
    main()

"""Where the model alone fails the harness's penetration limit: for each grasp reaching 5 mm or more into the
object (the harness's measure: the object's surface samples inside the hand's collision shapes), the link
that reaches deepest, and the depth of the fingertips (the links named *tip*: LEAP's `fingertip*` links,
Allegro's `link_*_tip` spheres) against the rest of the hand.

A fingertip pressed a few millimetres in is a squeeze (AB-TTA relaxes it to the surface, the executor closes
the hand past it again); a palm or a proximal link inside the object is a misplaced hand.

    python bench/penetration_links.py --checkpoint planner/grasp_models/checkpoints/tro_leap.safetensors

Writes bench/results/penetration_links_<sha12>.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.object_set import load_object_set, named_object  # noqa: E402
from core.objects import surface_points  # noqa: E402
from deploy.provenance import file_sha256, provenance  # noqa: E402
from planner.grasp_data.loader import object_view  # noqa: E402
from planner.grasp_models import model_checkpoint  # noqa: E402
from planner.grasp_models.inference import GraspGenerator  # noqa: E402
from planner.metrics import MAX_PENETRATION  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SURFACE_POINTS = 6000


def link_depths(hand, joints: np.ndarray, wrist: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(B, L) the deepest of `points` (N, 3) inside each link's collision shapes (m, >= 0)."""
    poses = hand.link_poses(torch.as_tensor(joints, dtype=hand.dtype), torch.as_tensor(wrist, dtype=hand.dtype))
    cloud = torch.as_tensor(points, dtype=hand.dtype).expand(len(poses), -1, -1)
    links = torch.eye(poses.shape[1], dtype=torch.bool)
    with torch.no_grad():
        depths = [(-hand.signed_distance(cloud, poses, links[k])).clamp(min=0).amax(1) for k in range(len(links))]
    return torch.stack(depths, 1).numpy()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", type=Path, help="default: the shipped T(R,O) checkpoint for --hand")
    parser.add_argument("--hand", default="leap")
    parser.add_argument("--objects", type=int, default=30)
    parser.add_argument("--grasps", type=int, default=8)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    checkpoint = model_checkpoint("tro", args.checkpoint, args.hand)
    generator = GraspGenerator.from_checkpoint(checkpoint, refine=None)
    hand = generator.hands[args.hand]
    ids = [r.id for r in load_object_set().recipes("test")][: args.objects]
    deepest, grasps, failing = Counter(), 0, 0
    tips = [i for i, name in enumerate(hand.link_names) if "tip" in name]  # the collision links of the fingertips
    tip_depth, rest_depth = [], []
    for i, object_id in enumerate(tqdm(ids, unit="object")):
        shape = named_object(object_id)
        cloud, _ = object_view(shape, generator.points, np.random.default_rng(i), False)  # as bench/grasp_models.py
        proposed = generator.generate(cloud, args.hand, args.grasps, seed=1)
        depth = link_depths(hand, proposed.joints, proposed.wrist_pose, surface_points(shape, SURFACE_POINTS, seed=0)[0])
        grasps += len(depth)
        for row in depth[depth.max(1) >= MAX_PENETRATION]:
            failing += 1
            deepest[hand.link_names[int(row.argmax())]] += 1
            tip_depth.append(row[tips].max())
            rest_depth.append(np.delete(row, tips).max())
    tip_share = sum(n for name, n in deepest.items() if hand.link_names.index(name) in tips) / max(failing, 1)
    clear_but_tips = float(np.mean(np.array(rest_depth) < MAX_PENETRATION)) if failing else 0.0
    print(f"{failing} of {grasps} grasps reach {1000 * MAX_PENETRATION:.0f} mm or more into the object")
    print("| deepest link | grasps |\n| --- | ---: |")
    for name, n in deepest.most_common():
        print(f"| {name} | {n} |")
    print(f"deepest at a fingertip: {100 * tip_share:.1f} %; the rest of the hand within the limit: {100 * clear_but_tips:.1f} %")
    sha = file_sha256(checkpoint)
    out = args.out or REPO / "bench" / "results" / f"penetration_links_{sha[:12]}.json"
    record = dict(provenance=provenance(checkpoint, hand=args.hand, objects=args.objects, grasps=args.grasps,
                                        surface_points=SURFACE_POINTS),
                  grasps=grasps, failing=failing, deepest_link=dict(deepest.most_common()),
                  deepest_at_fingertip=tip_share, rest_of_hand_within_limit=clear_but_tips,
                  fingertip_depth_mm=[1000 * float(d) for d in tip_depth], rest_depth_mm=[1000 * float(d) for d in rest_depth])
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

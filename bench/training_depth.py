"""How deep the training grasps themselves reach into the clouds a run trains on: the object points inside
the hand (the depth PhysicsTerm punishes past its margin, planner/grasp_models/tro_model.py) at the data's own
link poses, on batches drawn as the run draws them (whole or partial views, point jitter).

A penetration term whose margin the data grasps pass contradicts Eq. 15 at the data: it pulls the model's
fingers off contacts the data make. This says which margins the data leave alone.

    python bench/training_depth.py --config configs/models/tro_leap_penetration_cpu.yaml --batches 20

Writes bench/results/training_depth_<hand>.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's code, not an installed one

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm import tqdm  # noqa: E402

from core.config_loader import from_dict, load_yaml  # noqa: E402
from deploy.provenance import provenance  # noqa: E402
from planner.grasp_models.train import TrainConfig, Trainer  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
MARGINS_MM = (0.0, 2.0, 3.5, 4.5, 5.0)


def data_depths(config: TrainConfig, batches: int, seed: int) -> dict[str, np.ndarray]:
    """hand -> (batches * batch_size,) the deepest object point inside the hand per data grasp (m), on batches
    drawn as `config`'s run draws them."""
    with tempfile.TemporaryDirectory() as out:
        trainer = Trainer(replace(config, out=out, init_from=None))
        rng = np.random.default_rng(seed)
        depths = {}
        for hand in config.hands:
            model, size = trainer.hand_models[hand], len(trainer.data[hand][0])
            values = []
            for _ in tqdm(range(batches), desc=hand, unit="batch"):
                clouds, poses = trainer._batch(hand, rng.choice(size, config.batch_size, replace=False))
                with torch.no_grad():
                    values.append((-model.signed_distance(clouds, poses)).clamp(min=0).amax(-1).numpy())
            depths[hand] = np.concatenate(values)
    return depths


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, required=True, help="a training config (configs/models/*.yaml)")
    parser.add_argument("--batches", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="default: bench/results/training_depth_<hand>.json")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = from_dict(TrainConfig, load_yaml(args.config), str(args.config))
    depths = data_depths(config, args.batches, args.seed)
    print("| hand | grasps | max depth p50 / p90 / p99 | " + " | ".join(f"past {m} mm" for m in MARGINS_MM) + " |")
    print("| --- | ---: | --- |" + " ---: |" * len(MARGINS_MM))
    for hand, depth in depths.items():
        mm = depth * 1000
        shares = {m: float((mm > m).mean()) for m in MARGINS_MM}
        p50, p90, p99 = np.percentile(mm, [50, 90, 99])
        print(f"| {hand} | {len(mm)} | {p50:.2f} / {p90:.2f} / {p99:.2f} mm | "
              + " | ".join(f"{100 * s:.1f} %" for s in shares.values()) + " |")
        out = args.out or REPO / "bench" / "results" / f"training_depth_{hand}.json"
        record = dict(provenance=provenance(None, config=str(args.config), batches=args.batches, seed=args.seed),
                      hand=hand, grasps=len(mm), percentiles_mm={str(p): float(np.percentile(mm, p)) for p in (50, 75, 90, 95, 99)},
                      share_past_mm={str(m): s for m, s in shares.items()})
        out.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

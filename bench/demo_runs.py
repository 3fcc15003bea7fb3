"""`make demo`'s run, again and again: how many of N consecutive runs lift and
hold the default cylinder (exit status 0 and a `verdict: lifted` line).

    python bench/demo_runs.py --runs 20
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]
sys.path.insert(0, str(REPO))  # this checkout's code, not an installed one

from deploy.provenance import provenance  # noqa: E402
from planner.grasp_models import DEFAULT_CHECKPOINT  # noqa: E402

COMMAND = ["-m", "deploy.cli", "run", "--graph", "configs/graphs/twin_tro_grasp.yaml", "--duration", "60", "--no-log"]
"""The Makefile's demo command (its log aside)."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "demo_runs.json")
    args = parser.parse_args()
    rows = []
    for k in range(args.runs):
        start = time.monotonic()
        done = subprocess.run([sys.executable, *COMMAND], cwd=REPO, capture_output=True, text=True)
        verdict = next((line for line in done.stdout.splitlines() if line.startswith("verdict:")), "verdict: none")
        rows.append(dict(run=k, exit=done.returncode, verdict=verdict, wall_s=time.monotonic() - start))
        print(f"{k:>2} exit {done.returncode} {time.monotonic() - start:5.0f} s  {verdict}", flush=True)
    lifted = sum(r["exit"] == 0 for r in rows)
    outcomes = Counter(r["verdict"].split(":")[1].strip() if ":" in r["verdict"] else r["verdict"] for r in rows)
    print(f"lifted and held in {lifted} of {len(rows)} consecutive runs; outcomes {dict(outcomes)}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(dict(provenance(DEFAULT_CHECKPOINT, command=" ".join(COMMAND), runs=args.runs),
                                        lifted=lifted, outcomes=dict(outcomes), rows=rows), indent=2))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

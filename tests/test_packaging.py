import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_ships_configs_and_descriptions(tmp_path):
    """An installed (not editable) package must find configs/ and the LEAP URDF."""
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(ROOT)],
        check=True, capture_output=True, cwd=tmp_path,
    )
    (wheel,) = tmp_path.glob("tro_deploy-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ("configs/robots/xarm7.yaml", "configs/robots/leap.yaml", "configs/robots/allegro.yaml",
                     "core/robots/descriptions/leap_hand_right.urdf", "deploy/cli/__init__.py"):
        assert required in names, required
    entry_points = next(n for n in names if n.endswith("entry_points.txt"))
    assert "deploy = deploy.cli:main" in zipfile.ZipFile(wheel).read(entry_points).decode()


def test_model_cards_quote_the_hash_of_the_weights_they_describe():
    import hashlib
    import re

    from planner.grasp_models import SHIPPED_CHECKPOINTS

    cards = sorted(ROOT.glob("planner/grasp_models/checkpoints/*.md"))
    shipped = [path for hands in SHIPPED_CHECKPOINTS.values() for path in hands.values()]
    assert sorted(p.with_suffix(".md") for p in shipped) == cards  # a card for every shipped model, no orphans
    for card in cards:
        weights = card.with_suffix(".safetensors")
        quoted = re.search(r"sha256: `([0-9a-f]{64})`", card.read_text())
        assert quoted, f"{card.name} quotes no sha256"
        assert quoted.group(1) == hashlib.sha256(weights.read_bytes()).hexdigest(), f"{card.name} != {weights.name}"


def test_grasp_model_results_name_the_shipped_weights_or_are_marked_history():
    """A figure names weights the repository holds (the shipped ones, or a candidate under data/checkpoints) by
    their hash, or is kept as history with a note saying so."""
    import hashlib
    import json

    held = [*ROOT.glob("planner/grasp_models/checkpoints/*.safetensors"), *ROOT.glob("data/checkpoints/**/*.safetensors")]
    shipped = {hashlib.sha256(p.read_bytes()).hexdigest() for p in held}
    results = [p for p in sorted((ROOT / "bench" / "results").glob("*.json"))
               if p.name.startswith(("grasp_models", "pipeline", "demo_runs", "candidate_lifts"))]
    assert results
    for path in results:
        record = json.loads(path.read_text())
        if "history" in record:
            assert isinstance(record["history"], str) and record["history"], f"{path.name}: history needs a note"
            continue
        checkpoint = record.get("checkpoint") or record.get("provenance", {}).get("checkpoint")
        assert checkpoint, f"{path.name} names no checkpoint"
        assert checkpoint["sha256"] in shipped, f"{path.name}: weights {checkpoint['sha256'][:12]} are not in the repository"


def test_a_result_names_its_checkpoint_as_the_repository_does(tmp_path):
    """Provenance records a checkpoint inside the checkout by its path there (a bench run from a temporary
    worktree would otherwise name /tmp/...), one outside by the path given, each with its hash."""
    from deploy.provenance import REPO, provenance

    shipped = REPO / "planner" / "grasp_models" / "checkpoints" / "tro_leap.safetensors"
    assert provenance(shipped)["checkpoint"]["path"] == "planner/grasp_models/checkpoints/tro_leap.safetensors"
    outside = tmp_path / "w.safetensors"
    outside.write_bytes(b"weights")
    record = provenance(outside)["checkpoint"]
    assert record["path"] == str(outside) and len(record["sha256"]) == 64

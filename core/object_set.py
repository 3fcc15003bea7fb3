"""The project's object set: recipes with fixed train / validation / test
splits by object, seeded, recorded in a manifest (package data), so every
dataset, model and benchmark refers to the same objects by id."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from core.object_generator import FAMILIES, ObjectRecipe, build_object, random_recipe
from core.objects import NAMED_OBJECTS, ObjectError, ObjectShape, load_mesh_object

MANIFEST = Path(__file__).with_name("object_set.json")
SPLITS = ("train", "val", "test")
FORMAT_VERSION = 1


@dataclass(frozen=True)
class ObjectSet:
    seed: int
    splits: dict[str, list[ObjectRecipe]]

    def recipes(self, split: str = "all") -> list[ObjectRecipe]:
        if split == "all":
            return [r for s in SPLITS for r in self.splits[s]]
        if split not in self.splits:
            raise KeyError(f"unknown split {split!r}; splits: {list(SPLITS)} or 'all'")
        return list(self.splits[split])

    def recipe(self, object_id: str) -> ObjectRecipe:
        for r in self.recipes():
            if r.id == object_id:
                return r
        raise KeyError(f"object {object_id!r} is not in the object set")

    def split_of(self, object_id: str) -> str:
        return next(s for s in SPLITS if any(r.id == object_id for r in self.splits[s]))

    def shape(self, object_id: str) -> ObjectShape:
        return build_object(self.recipe(object_id))

    def save(self, path: Path = MANIFEST) -> Path:
        payload = {"version": FORMAT_VERSION, "seed": self.seed,
                   "splits": {s: [r.to_dict() for r in self.splits[s]] for s in SPLITS}}
        path.write_text(json.dumps(payload, indent=1) + "\n")
        return path


def make_object_set(seed: int = 0, train: int = 150, val: int = 20, test: int = 30) -> ObjectSet:
    """Families round-robin with random sizes; splits stratified by family (a
    seeded shuffle within each family, then a repeating train/val/test pattern
    whose period is coprime with the number of families)."""
    rng = np.random.default_rng(seed)
    total = train + val + test
    families = [FAMILIES[i % len(FAMILIES)] for i in range(total)]
    recipes = [random_recipe(f, rng, f"{f}_{i // len(FAMILIES):03d}") for i, f in enumerate(families)]
    for family in FAMILIES:  # shuffle which objects of a family land where
        idx = [i for i, f in enumerate(families) if f == family]
        for i, j in zip(idx, rng.permutation(idx)):
            recipes[i], recipes[j] = recipes[j], recipes[i]
    period = int(np.gcd.reduce([train, val, test]))
    pattern = ["train"] * (train // period) + ["val"] * (val // period) + ["test"] * (test // period)
    splits: dict[str, list[ObjectRecipe]] = {s: [] for s in SPLITS}
    for i, recipe in enumerate(recipes):
        splits[pattern[i % len(pattern)]].append(recipe)
    return ObjectSet(seed, {s: sorted(v, key=lambda r: r.id) for s, v in splits.items()})


@lru_cache(maxsize=4)
def load_object_set(path: Path = MANIFEST) -> ObjectSet:
    if not path.is_file():
        raise FileNotFoundError(f"object set manifest not found: {path} (python -m core.object_set)")
    data = json.loads(path.read_text())
    if data.get("version") != FORMAT_VERSION:
        raise ValueError(f"{path}: object set format version {data.get('version')}, expected {FORMAT_VERSION}")
    splits = {s: [ObjectRecipe(r["id"], r["family"], r["params"]) for r in data["splits"][s]] for s in SPLITS}
    return ObjectSet(data["seed"], splits)


if __name__ == "__main__":
    print(f"wrote {make_object_set().save()}")


def named_object(name: str) -> ObjectShape:
    """A named primitive, a path to an OBJ/STL/GLB mesh file, or an id of the object set."""
    if name in NAMED_OBJECTS:
        return NAMED_OBJECTS[name]
    if Path(name).suffix.lower() in (".obj", ".stl", ".glb", ".gltf", ".ply"):
        return load_mesh_object(name)
    try:
        return load_object_set().shape(name)
    except KeyError:
        raise ObjectError(
            f"unknown object {name!r}; known: {', '.join(NAMED_OBJECTS)}, an object-set id, or a mesh file path"
        ) from None

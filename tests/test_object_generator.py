import numpy as np
import pytest

from core.object_generator import FAMILIES, build_object, random_recipe, resting_pose
from core.object_set import SPLITS, load_object_set, make_object_set
from core.object_set import named_object
from core.objects import ObjectError, triangle_mesh


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TRO_CACHE", str(tmp_path))


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_is_watertight_graspable_and_resting(family):
    rng = np.random.default_rng(1)
    for k in range(3):
        shape = build_object(random_recipe(family, rng, f"{family}_{k}"))
        vertices, _ = triangle_mesh(shape)  # validates closed manifold meshes
        extent = np.ptp(vertices, axis=0)
        assert 0.03 <= extent.max() <= 0.16 and extent.min() >= 0.02, extent
        if shape.kind == "mesh":  # outward winding: positive signed volume
            v, t = triangle_mesh(shape)
            tri = v[t]
            assert np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() > 0
        # object frame at the centroid: it rests with its lowest point on the table at -half_height
        assert vertices[:, 2].min() == pytest.approx(-shape.half_height(), abs=1e-9)


def test_recipes_are_deterministic():
    a = random_recipe("bottle", np.random.default_rng(5), "b")
    b = random_recipe("bottle", np.random.default_rng(5), "b")
    assert a == b
    va, _ = triangle_mesh(build_object(a))
    vb, _ = triangle_mesh(build_object(b))
    assert np.array_equal(va, vb)


def test_resting_pose_lays_a_long_box_flat():
    # a 12 x 2 x 2 cm bar standing on its end falls onto a long face
    from core.objects import ObjectShape

    v, t = triangle_mesh(ObjectShape("bar", "box", (0.02, 0.02, 0.12)))
    rested, _ = resting_pose(v, t)
    assert np.ptp(rested[:, 2]) == pytest.approx(0.02, abs=1e-9)


def test_object_set_splits_are_fixed_disjoint_and_balanced():
    committed = load_object_set()
    assert committed == make_object_set(seed=committed.seed)  # the manifest is what the seed makes
    ids = {s: {r.id for r in committed.recipes(s)} for s in SPLITS}
    assert len(ids["train"]) >= 150 and len(ids["val"]) >= 20 and len(ids["test"]) >= 30
    assert not (ids["train"] & ids["val"] or ids["train"] & ids["test"] or ids["val"] & ids["test"])
    test_families = {r.family for r in committed.recipes("test")}
    assert test_families == set(FAMILIES)
    some = committed.recipes("test")[0]
    assert named_object(some.id).name == some.id
    with pytest.raises(ObjectError, match="unknown object"):
        named_object("no_such_object_42")

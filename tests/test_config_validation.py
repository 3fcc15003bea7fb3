"""Values that would weaken safety are refused with the file and the field named; YAML is read strictly."""

from __future__ import annotations

from pathlib import Path

import pytest

from core.config_loader import ConfigError, parse_yaml
from deploy.graph import load_graph

GRAPH = """
name: probe
{extra}
nodes:
  src:
    class: tests.graph_nodes.CountingSource
    rate_hz: {rate}
    publishes: {{out: /a}}
  sink:
    class: tests.graph_nodes.FileSink
    params: {{path: /tmp/never-written.txt}}
    subscribes: {{in: /a}}
"""


def graph_file(tmp_path, extra="", rate="10"):
    path = tmp_path / "g.yaml"
    path.write_text(GRAPH.format(extra=extra, rate=rate))
    return path


def test_a_good_graph_loads(tmp_path):
    assert set(load_graph(graph_file(tmp_path)).nodes) == {"src", "sink"}


@pytest.mark.parametrize("extra, rate, field, why", [
    ("heartbeat_timeout_s: .nan", "10", "heartbeat_timeout_s", "finite"),
    ("", ".nan", "nodes.src.rate_hz", "finite"),
    ("", ".inf", "nodes.src.rate_hz", "finite"),
    ("heartbeat_period_s: 0", "10", "heartbeat_period_s", "positive"),
    ("heartbeat_timeout_s: -1", "10", "heartbeat_timeout_s", "positive"),
    ("heartbeat_period_s: 3.0", "10", "heartbeat_timeout_s", "not longer than the heartbeat period"),
    ("startup_timeout_s: 0", "10", "startup_timeout_s", "positive"),
])
def test_values_that_disable_a_safety_check_are_refused(tmp_path, extra, rate, field, why):
    path = graph_file(tmp_path, extra, rate)
    with pytest.raises(ConfigError, match=why) as err:
        load_graph(path)
    assert err.value.field == field and str(path) in str(err.value)


def test_a_key_given_twice_is_an_error_not_a_silent_override(tmp_path):
    path = graph_file(tmp_path)
    text = path.read_text().replace("  sink:", "  src:\n    class: tests.graph_nodes.Doubler\n  sink:")
    path.write_text(text)
    with pytest.raises(ConfigError, match="found key 'src' twice"):
        load_graph(path)


def test_yaml_1_2_numbers_are_numbers():
    data = parse_yaml("effort: 1.0e9\nsmall: 5e-3\nneg: -2E+2\nplain: 1.5\nint: 7\nword: e9\n")
    assert data == {"effort": 1.0e9, "small": 0.005, "neg": -200.0, "plain": 1.5, "int": 7, "word": "e9"}


def test_node_params_nest_their_domains_own_settings(tmp_path):
    """One default per setting: the motion node's params hold planner.motion.config's dataclasses, the
    perception node's the segmentation and tracker configs; a graph sets a field of them by nesting, and the
    old flat copy of a field is an unknown key."""
    import yaml

    from perception.nodes import PerceptionNode
    from planner.nodes.motion import MotionNode

    graph = yaml.safe_load((Path(__file__).resolve().parents[1] / "configs/graphs/twin_tro_grasp.yaml").read_text())
    graph["nodes"]["motion"]["params"]["plan"] = {"squeeze": 0.4}
    graph["nodes"]["motion"]["params"]["execution"] = {"hold_seconds": 1.5}
    graph["nodes"]["perception"].setdefault("params", {})["tracker"] = {"backend": "kiss"}
    graph["nodes"]["grasps"]["params"]["sampling"] = {"steps": 10}
    path = tmp_path / "nested.yaml"
    path.write_text(yaml.safe_dump(graph))
    nodes = load_graph(path).nodes
    params = MotionNode.make_params(nodes["motion"].params, path, "motion.params")
    assert params.plan.squeeze == 0.4 and params.plan.lift_height == 0.10 and params.execution.hold_seconds == 1.5
    seen = PerceptionNode.make_params(nodes["perception"].params, path, "perception.params")
    assert seen.tracker.backend == "kiss" and seen.tracker.estimation == "generalized" and seen.segmentation.pixel_stride == 2
    from planner.nodes.grasping import GraspModelNode

    model = GraspModelNode.make_params(nodes["grasps"].params, path, "grasps.params")
    assert model.sampling.steps == 10 and model.sampling.noise_scale == 0.2 and model.refine.penetration_margin == 0.0
    graph["nodes"]["motion"]["params"].pop("plan")
    graph["nodes"]["motion"]["params"]["squeeze"] = 0.4
    path.write_text(yaml.safe_dump(graph))
    with pytest.raises(ConfigError, match="squeeze: unknown key"):
        load_graph(path)


def test_every_training_recipe_reads_into_its_config():
    """Each recipe in configs/models is a valid config of the trainer its name says (a renamed or removed
    field fails here, not hours into a run)."""
    from core.config_loader import from_dict, load_yaml
    from planner.grasp_models.dgtr_train import DSMTConfig
    from planner.grasp_models.pretrain_patches import PatchPretrainConfig
    from planner.grasp_models.train import TrainConfig

    recipes = sorted((Path(__file__).resolve().parents[1] / "configs" / "models").glob("*.yaml"))
    assert len(recipes) >= 10
    for path in recipes:
        kind = DSMTConfig if path.name.startswith("dgtr") else \
            PatchPretrainConfig if path.name.startswith("patch") else TrainConfig
        config = from_dict(kind, load_yaml(path), path)
        if kind is DSMTConfig and config.start_from:
            assert Path(config.start_from).name in ("dmt.safetensors", "smw.safetensors"), path

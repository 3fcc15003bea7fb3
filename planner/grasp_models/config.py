"""The grasp generator's settings, light to import (graph nodes nest them in their params): the T(R,O)
sampler's (planner/grasp_models/sampling.py) and AB-TTA's (planner/grasp_models/refine.py)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SamplingConfig:
    steps: int = 20
    """DDIM steps M over the whole schedule (a conditioned run starts part-way, at t*)."""
    noise_scale: float = 0.2
    """lambda: the share of DDPM's noise each step injects (0: deterministic DDIM). It sets the grasps' own
    diversity: on the validation objects with AB-TTA (bench/diversity.py, 160 grasps) 0.2 succeeds most, 88 %
    at a joint std of 0.16 rad; 0.4: 85 %, 0.26 rad; 1.0: 66 %, 0.41 rad (the noise moves hands off grasps)."""
    guidance_strength: float = 0.5
    """g_s: the palm-orientation guidance step, ramped up over the run (the paper gives no value). It trades
    following the condition for success. On the validation objects with AB-TTA (20 x 4 grasps, each started
    from a good grasp turned 30 deg about its palm): g_s 0.5 keeps the palm 18 deg from the start and succeeds
    in 29 %; 0.2: 23 deg, 75 %; 0.1: 31 deg, 83 %; 0: 41 deg, 86 %. In the hand-only closed loop
    (bench/closed_loop.py, 10 validation objects x 2 motions) 0.5 held 60 %, 0.2 85 %. But the twin pipeline
    steers its grasps to the robot's side by conditioning on approach hand statuses, and there 0.2 lifted 27
    of the first 34 placements where 0.5 lifts 32 (`bench/results/pipeline_guidance_0.2_first34.json`; three of
    the five more failures had no executable candidate). So 0.5 is the default and a closed loop that follows a
    moving object sets 0.2 (`bench/closed_loop.py --guidance`, a graph's `sampling` param)."""
    condition_t: int = 583
    """t*: the noise an initial hand status is raised to (matching a ~90 deg rotation error)."""
    condition_steps: int = 20
    """DDIM steps over the whole schedule for a conditioned run, which runs those at or below t* (20: 12 of them).
    On the validation objects (conditioned from a good grasp turned 30 deg, g_s 0.2, with AB-TTA) 10 (6 from
    t*) succeed as often as 20 (73.8 vs 75.0 %, 80 grasps) in 25 % less time; the closed loop runs 10."""


FOLLOWING = SamplingConfig(guidance_strength=0.2, condition_steps=10)
"""The sampler of a closed loop that follows a moving object (bench/closed_loop.py, bench/grasp_latency.py; a
graph's `sampling` param): the weaker palm guidance, as many conditioned grasps succeed and the target jumps no
further between updates (see `guidance_strength`), and 6 denoising steps from t* (see `condition_steps`)."""


@dataclass(frozen=True)
class ABTTAConfig:
    """DGTR's alphas are (5, 3, 5) for its own loss scales; ours (sums over the 512-point cloud, in m) were
    tuned on the validation objects with the LEAP T(R,O) model (harness success 10 % raw, 36 % with DGTR's
    weights, 64 % with w_pen 20, 71 % with w_pen 50, 70 % with w_pen 50 and w_dist 10; freeing the
    translation, beta_t = 1, did not help; 64 % after this module's speed-ups, within the +-5 % noise of 80
    grasps). w_dist 10 rather than 3: with 3, a grasp pushed 1 cm into a cylinder came out by turning away
    and dropped it (tests/test_refine.py)."""

    iterations: int = 30
    step: float = 0.015
    """Adam step (rad for the wrist rotation and the joints). Larger, fewer steps (15 of 0.03, 20 of 0.02)
    score as well on the validation objects in half the time, but turn a nearly valid grasp off its
    contacts (tests/test_refine.py)."""
    w_pen: float = 50.0  # alpha_1
    w_dist: float = 10.0  # alpha_2
    w_spen: float = 5.0  # alpha_3
    translation_scale: float = 0.0
    """beta_t: the wrist translation's gradient scale (DGTR: 0, translation fixed)."""
    contact_threshold: float = 0.01
    """tau (m): a palmar point this close to the object cloud is in contact."""
    penetration_points: int = 128
    """Per grasp, the object points nearest the hand (or deepest in it) carry the penetration loss: the far
    side of the object cannot be reached by a small refinement, and the hand's SDF backward pass over all
    512 points was ~90 % of the cost."""
    repick_every: int = 10
    """Steps between re-picks of those points (and of each palmar point's nearest cloud point): a set fixed
    at the start lets the moving hand sink into points outside it; picking the nearest points at every step
    instead took a quarter of the time for the same validation success."""
    self_penetration_margin: float = 0.02
    w_support: float = 50.0
    support_clearance: float = 0.005
    """m: with a support plane (the table the object stands on), hand surface points closer to it than this,
    or under it, are pushed up: the whole-body IK refuses hands within 3 mm of the table."""
    penetration_margin: float = 0.003
    """m: object points closer than this to the hand's surface count as penetrating. The harness judges
    penetration on a 2,048-point surface sample, which finds fingers between the 512 cloud points. On the
    validation objects (20 x 8 grasps of the stage-1 LEAP model) 3 mm took the grasps judged too deep
    (> 5 mm) from 31 % to 6 % and success from 64 to 79 % (w_pen 30: 72 %, 20: 68 %; w_dist 20: 72 %;
    45 steps: 78 %; a 2,048-point refinement cloud instead of the margin: 62 % on test objects). The
    price: a power grasp squeezed into a cylinder comes out clear but with its palm pushed off, and drops
    it (tests/test_refine.py keeps contact there without the margin), and the twin's executor, which lifts
    against gravity, drops hands refined clear of the object: its grasp node runs without the margin
    (planner.nodes.grasping.GraspModelParams.refine)."""


FOLLOWING_REFINE = ABTTAConfig(iterations=10)
"""AB-TTA of a closed loop's update (bench/closed_loop.py, bench/grasp_latency.py): each update starts from the
previous refined grasp carried with the object, so it has less to correct than a grasp from noise, and a third
of the steps (10, one re-pick) is a third of the refinement's time, its largest share of an update. The grasp
the hand closes on, the last update, is refined in full (ABTTAConfig()): on the validation objects that took
T(R,O)'s hand-only closed loop from 85.0 to 92.5 % (bench/closed_loop.py --closing-refine-steps)."""

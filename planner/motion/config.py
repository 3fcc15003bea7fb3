"""The motion domain's settings, light to import (graph nodes nest them in their params): how a grasp is
planned (pre-grasp, squeeze, lift) and how it is executed (the contact-seeking close, the lift, the hold)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GraspPlanConfig:
    backoff: float = 0.08
    """m: the pre-grasp palm, backed off against the approach direction."""
    open_fraction: float = 0.8
    """Pre-shape: the grasp's hand joints opened this fraction of the way to the hand's home (open) pose;
    a fully open hand at the grasp pose would sweep through the object."""
    squeeze: float = 0.5
    """rad beyond the grasp joints, flexing the fingers further (the finger-flexion joints only)."""
    lift_height: float = 0.10
    depart_height: float = 0.10
    """m: a hand that starts near the object first rises this far, palm straight up, before it heads for the
    raised pre-grasp (planner.motion.grasp_execution.departure, via_departure)."""



@dataclass(frozen=True)
class ExecutionConfig:
    arm_tolerance: float = 0.02
    """rad: a motion phase ends when the trajectory is done and the arm is this close."""
    settle_seconds: float = 0.3
    """After each closing step, time for the fingers to stop against the object."""
    close_step: float = 0.25
    """rad: a closing step moves the flexing joints of fingers without contact this much further."""
    max_close_steps: int = 3
    blocked_error: float = 0.12
    """rad: a flexing joint this far short of its target is blocked (the twin's drive saturates its effort
    0.095 rad short; a finger squeezing an object is 0.3-0.5 rad short)."""
    min_fingers: int = 2
    """Fingers with a blocked joint that make a grasp at the close, the thumb among them (the twin's cylinder
    held by two fingers without the thumb slipped as the lift began, with it it held); when the closing steps
    run out without the thumb, the lift is tried anyway (backing off knocked the object over)."""
    hold_fingers: int = 1
    """Fingers that must stay blocked through the lift and the hold (with the palm, one finger can hold)."""
    lift_speed: float = 0.25
    """Fraction of the joints' velocity limits during the lift: a slow lift does not shake the object loose."""
    hold_seconds: float = 2.0
    """Held this long after the lift, the fingers still blocked: the grasp is done."""
    slip_seconds: float = 0.25
    """Fewer than hold_fingers blocked for this long, during the lift or the hold: the object slipped."""
    blocked_reach_seconds: float = 2.0
    """The reach (pre-grasp to grasp, 8 cm) takes about half a second; a palm still short of the grasp pose
    this long after the motion ended is blocked (by the object pinned against the table, or the table): the
    arm stops where it is and the hand closes there - a guarded move - instead of pushing on."""
    phase_timeout: float = 15.0
    follow_settle_seconds: float = 0.2
    """Following a moving object (the plan re-targeted every cycle, so the trajectory never finishes): a motion
    phase ends once the arm has stayed within arm_tolerance of its moving target this long."""


@dataclass(frozen=True)
class FollowConfig:
    """Grasping an object that moves (a conveyor: T(R,O)'s closed-loop test on the whole twin): plan without
    waiting for it to rest and keep the plan on it as it moves (planner.motion.moving_target)."""

    window_s: float = 1.0
    """s of tracked positions (capture times) the object's velocity is fitted over."""
    min_poses: int = 3
    """Tracked poses in the window before there is a velocity (and a plan)."""
    relinearise: float = 0.01
    """m of object travel after which the differential IK that moves the plan is linearised anew."""
    relinearise_turn: float = 0.05
    """rad (3 deg) of the object's turn about the vertical after which it is linearised anew."""
    follow_turn: bool = False
    """Follow the object's turn about the vertical as well as its shift (a tray that nudges it, T(R,O)'s
    random perturbation); off, the plan only translates with it. Off by default: on the nudging tray
    (`bench/pipeline.py --nudges`, 20 episodes, commit 6978927) following the turn lifted 10, translating
    only 12: the tracked yaw of a turning object seen from one view is noisy, and its rate, fitted over 1 s of
    a random walk and extrapolated, made plans look unfollowable ("cannot follow the object for 3 s (9 cm,
    277 deg)") or swung them about the object; the conveyor's object does not turn (16 of 20 either way)."""
    follow_tolerance: float = 0.005
    """m: a configuration still ahead whose palm the differential IK no longer keeps this close to where the
    moving plan wants it (the arm at the edge of its reach) ends the attempt (out of reach)."""
    lift_follow_s: float = 0.5
    """s the lift keeps following the object (its foot rides the conveyor until the lift has raised it off);
    then it heads, at rest, for where the lift target was (the object in the hand moves no further)."""
    plan_horizon_s: float = 3.0
    """A candidate is executed only if its plan can follow the object this long at its velocity (the approach,
    the reach and the close take 2-3 s): grasps at the edge of the arm's reach where the object is going are
    skipped."""
    lookahead_s: float = 0.5
    """An attempt whose plan would leave the drivers' workspace where the object will be this far ahead ends
    (out of reach) while the arm still has the time to turn away."""
    path_step_s: float = 0.1
    """s between the samples of the trajectory's path to its current target that are checked against the
    drivers' workspace (a followed lift can bulge out of the box between configurations that are in it)."""
    path_check_period_s: float = 0.1
    """s between two checks of that path: 20-30 palm poses a check, too many for every control cycle (120 Hz);
    the target the path runs to moves 5 mm in this time at 5 cm/s."""
    switch_shift: float = 0.0
    """m: during the approach, a newer candidate set's grasp whose palm (in the object's frame) is within this
    of the executed grasp's palm, and within `switch_turn`, replaces it - the closed loop's newest update of the
    same grasp, from the newest view - if its plan is clear, could follow the object and is a bounded switch
    (`switch_joint_step`). A grasp further off would need its lift predicted anew (seconds of CPU, too long
    for an arm in motion). 0 (the default): the attempt keeps the grasp it started with. With 0.02 the conveyor
    bench lifted 15 of 20 where it lifts 16: in composite_013's episode the switch replaced a grasp whose lift
    was predicted to hold by a near one (its palm within 2 cm / 20 deg, its fingers not) that slipped
    (docs/motion.md)."""
    switch_turn: float = 0.35
    """rad (20 deg): the palm turn bound of a switch."""
    switch_joint_step: float = 0.3
    """rad: a switch moves no arm joint of the pre-grasp, the reach or the closed configuration more than this
    from the followed plan's (the trajectory is re-targeted, not restarted)."""
    switch_tries: int = 2
    """Candidates of a newer set planned at most (each a whole-body IK in the control cycle)."""

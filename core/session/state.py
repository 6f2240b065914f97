"""The robot's state as the session's other stages read it: the belief snapshot, the percept, the plan ahead.

The snapshot is the only source of numbers in the robot's speech; the percept is what the
BDI agent perceives of it each control cycle.
"""

from __future__ import annotations

import math

from core.agent.bdi import Event, Percept
from core.language.types import NavState, PoseState, Snapshot, TargetState
from core.nav.navigator import NavEvent, Navigator
from core.nav.robot import Robot
from core.nav.status import IDLE
from core.world import World

CONFIDENCE_RADIUS = 0.05  # m: confidence = P(the true position is within this of the belief)
# The navigator's event kinds as the agent's event types.
NAV_EVENT_TYPES = {
    "accepted": "goal_accepted",
    "executing": "goal_accepted",
    "succeeded": "goal_reached",
    "aborted": "goal_aborted",
    "canceled": "goal_canceled",
    "recovery": "recovery",
}


def confidence_from_sigma(sigma: float) -> float:
    """P(|true - believed| < CONFIDENCE_RADIUS) for an isotropic Gaussian with total sigma."""
    if sigma <= 1e-9:
        return 1.0
    return 1.0 - math.exp(-(CONFIDENCE_RADIUS**2) / (sigma**2))


def belief_snapshot(world: World, robot: Robot, recovery: str = "") -> Snapshot:
    """The belief state now: pose and its confidence, the goal and its feedback, the command."""
    pose = robot.pose
    goal = robot.navigator.goal
    target = None
    if goal is not None:
        wp = next((w for w in world.waypoints if w.id == goal.label), None)
        target = TargetState(goal.label, wp.name if wp else goal.label, goal.pose.x, goal.pose.y, goal.pose.yaw)
        fb = goal.feedback
        nav = NavState(
            goal.status.name,
            fb.distance_remaining,
            fb.estimated_time_remaining,
            fb.navigation_time,
            fb.number_of_recoveries,
            goal.error_msg,
        )
    else:
        nav = NavState(IDLE)
    return Snapshot(
        t=robot.time,
        world=world.name,
        pose=PoseState(pose.x, pose.y, pose.yaw),
        confidence=confidence_from_sigma(robot.position_sigma),
        position_source="odometry",
        target=target,
        nav=nav,
        cmd_vel_linear=robot.cmd[0],
        cmd_vel_angular=robot.cmd[1],
        places=tuple(w.name for w in world.waypoints),
        recovery=recovery,
    )


def percept(snap: Snapshot) -> Percept:
    """What the agent perceives of a snapshot."""
    return Percept(
        snap.pose.x,
        snap.pose.y,
        snap.pose.yaw,
        snap.confidence,
        snap.nav.status,
        snap.target.id if snap.target else None,
        snap.nav.distance_remaining,
        snap.nav.eta,
        snap.nav.recoveries,
        snap.cmd_vel_linear,
        snap.cmd_vel_angular,
    )


def plan_ahead(navigator: Navigator) -> list[tuple[float, float]]:
    """The active goal's whole plan (empty when no goal is active), as a plan view draws it."""
    return list(navigator.plan.poses) if navigator.plan is not None and navigator.active else []


def plan_preview(navigator: Navigator) -> list[list[float]]:
    """The rest of the active plan thinned to about 20 cm, rounded to the millimetre (for keyframes)."""
    if navigator.plan is None or not navigator.active:
        return []
    poses = navigator.plan.poses[navigator.controller.closest_index :]
    thinned = poses[::4] + ([poses[-1]] if len(poses) % 4 != 1 else [])
    return [[round(x, 3), round(y, 3)] for x, y in thinned]


def bdi_event(e: NavEvent) -> Event:
    """A navigator event as the agent's event: its type, and the goal as the payload."""
    payload = {
        "goal_id": e.goal.goal_id,
        "target": e.goal.label,
        "status": e.goal.status.name,
        "detail": e.detail,
        "error_code": e.goal.error_code,
    }
    if e.kind == "canceled" and e.goal.error_code == "PREEMPTED":
        payload["preempted"] = True
    return Event(e.t, NAV_EVENT_TYPES.get(e.kind, f"nav_{e.kind}"), payload)

"""The simulated TurtleBot3 Waffle: PyBullet physics, wheel odometry, lidar, camera.

One PyBullet DIRECT client per :class:`Simulator`; every call passes
``physicsClientId``. The physics runs at a fixed step, sensors are scheduled
in whole physics ticks, and all noise comes from one seeded generator, so the
same seed and the same commands give bit-identical trajectories.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from importlib import resources

import numpy as np

from core.geometry import wrap_angle
from core.sim import renderer as render_choice
from core.sim.quiet import quiet_fds
from core.sim.visuals import Visuals

with quiet_fds():
    import pybullet as p

from core.world import Box, Pose2D, World

PHYSICS_HZ = 240
ODOM_EVERY = 8  # 30 Hz, as the Gazebo diff-drive plugin publishes
SCAN_EVERY = 48  # 5 Hz LDS-01

WHEEL_RADIUS = 0.033
WHEEL_SEPARATION = 0.287
MAX_LINEAR = 0.26
MAX_ANGULAR = 1.82
MAX_LINEAR_ACCEL = 1.0
MAX_ANGULAR_ACCEL = 3.2
WHEEL_TORQUE = 10.0
SCAN_OFFSET = (-0.064, 0.0, 0.132)  # base_scan in base_footprint
CAMERA_OFFSET = (0.064, -0.065, 0.104)
CAMERA_HFOV = 1.02974
SCAN_MIN, SCAN_MAX, SCAN_SIGMA, SCAN_RESOLUTION = 0.12, 3.5, 0.01, 0.015
SCAN_SAMPLES = 360


@dataclass(frozen=True)
class OdomNoise:
    """Wheel-encoder error: each wheel's travel error has variance ``k**2 * |travel|``.

    This is the usual differential-drive error model (error variance grows
    with distance, not with time or update rate); ``k`` is in sqrt(metres).
    """

    k: float = 0.002


@dataclass
class Odometry:
    """The robot's own estimate of its pose, from wheel encoders alone."""

    x: float
    y: float
    yaw: float
    v: float = 0.0
    w: float = 0.0
    cov: tuple[float, ...] = (0.0,) * 9  # row-major 3x3 over (x, y, yaw)

    @property
    def pose(self) -> Pose2D:
        return Pose2D(self.x, self.y, self.yaw)

    @property
    def position_sigma(self) -> float:
        """1-sigma position uncertainty (m), from the propagated covariance."""
        return math.sqrt(max(self.cov[0] + self.cov[4], 0.0))


@dataclass(frozen=True)
class Scan:
    """One LaserScan: 360 ranges, counter-clockwise from the robot's front."""

    stamp: float
    ranges: np.ndarray  # inf where nothing was hit within range

    angle_min: float = 0.0
    angle_increment: float = 2 * math.pi / SCAN_SAMPLES


def urdf_path() -> str:
    return str(resources.files("core.sim") / "assets" / "turtlebot3_waffle.urdf")


class Simulator:
    """A TurtleBot3 Waffle in a world, stepped at a fixed rate."""

    def __init__(
        self,
        world: World,
        *,
        seed: int = 0,
        odom_noise: OdomNoise | None = None,
        spawn: Pose2D | None = None,
        renderer: str | render_choice.RendererChoice = "tiny",
    ) -> None:
        """``renderer`` draws :meth:`camera_image`: "tiny" (TinyRenderer, lit, no shadows),
        "pybullet-egl" (the EGL plugin, lit and shadowed), "moderngl" (light and soft shadows baked
        once, :mod:`core.sim.moderngl_renderer`) or "auto" (moderngl where it works here). A choice
        that cannot start falls back (:func:`core.sim.renderer.choose`); :attr:`renderer` says which
        is in use and :attr:`render_notice` why it is not the one asked for. A :class:`RendererChoice` already
        made by :func:`core.sim.renderer.choose` (probed) is used as it is.
        """
        self.world = world
        self.seed = seed
        self.odom_noise = odom_noise if odom_noise is not None else OdomNoise()
        self._rng = np.random.default_rng(seed)
        self.tick = 0
        self.dt = 1.0 / PHYSICS_HZ
        self._cmd = (0.0, 0.0)  # requested twist, clamped
        self._vel = (0.0, 0.0)  # twist after the acceleration limits
        self._motor_set = False
        self._box_ids: dict[int, str] = {}
        self._added: list[Box] = []  # boxes dropped in after the world's (the moderngl scene bakes them too)
        self._scene = None  # the moderngl scene, made at the first image
        start = spawn or world.spawn
        # A probe in a child process (once per process), before this client exists.
        choice = renderer if isinstance(renderer, render_choice.RendererChoice) else render_choice.choose(renderer)
        with quiet_fds():
            self.client = p.connect(p.DIRECT)
            cid = self.client
            # The plugin must be in the client before any body: bodies made earlier are not drawn.
            choice = render_choice.attach(cid, choice)
            self.renderer: str = choice.name
            self.render_notice: str | None = choice.notice
            self._visuals = Visuals(cid, world)
            p.setGravity(0, 0, -9.81, physicsClientId=cid)
            p.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=1, physicsClientId=cid)
            plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
            # A plane has no visual in the TinyRenderer: a floor mesh (or slab) gives the camera a floor.
            floor, floor_tex = self._visuals.floor()
            self._plane = p.createMultiBody(0, plane, floor, physicsClientId=cid)
            if floor_tex is not None:
                p.changeVisualShape(self._plane, -1, textureUniqueId=floor_tex, physicsClientId=cid)
            p.changeDynamics(self._plane, -1, lateralFriction=1.0, physicsClientId=cid)
            for box in world.boxes:
                self._add_box(box)
            self.robot = p.loadURDF(
                urdf_path(),
                basePosition=[start.x, start.y, 0.0],
                baseOrientation=p.getQuaternionFromEuler([0, 0, start.yaw]),
                flags=p.URDF_USE_IMPLICIT_CYLINDER,
                physicsClientId=cid,
            )
        self._joints = {
            p.getJointInfo(self.robot, j, physicsClientId=cid)[1].decode(): j
            for j in range(p.getNumJoints(self.robot, physicsClientId=cid))
        }
        self._wheels = (self._joints["wheel_left_joint"], self._joints["wheel_right_joint"])
        for name, j in self._joints.items():
            friction = 0.0 if name.startswith("caster") else 1.0
            p.changeDynamics(self.robot, j, lateralFriction=friction, rollingFriction=0.0, physicsClientId=cid)
        for j in self._wheels:
            p.setJointMotorControl2(
                self.robot, j, p.VELOCITY_CONTROL, targetVelocity=0.0, force=WHEEL_TORQUE, physicsClientId=cid
            )
        with quiet_fds():
            render_choice.warm_up(cid, self.renderer)
        # Let the robot settle on its wheels before the clock starts.
        for _ in range(24):
            p.stepSimulation(physicsClientId=cid)
        self._wheel_angles = self._read_wheels()
        truth = self.ground_truth()
        self.odom_cov: tuple[float, ...] = (0.0,) * 9
        self.odom = Odometry(truth.x, truth.y, truth.yaw)
        self._last_scan: Scan | None = None
        angles = np.arange(SCAN_SAMPLES) * (2 * math.pi / SCAN_SAMPLES)
        self._ray_dirs = np.stack([np.cos(angles), np.sin(angles)], axis=1)

    # ---- lifecycle -------------------------------------------------------
    def close(self) -> None:
        if self._scene is not None:
            self._scene.close()
            self._scene = None
        if self.client is not None:
            with contextlib.suppress(p.error):
                p.disconnect(physicsClientId=self.client)
            self.client = None  # type: ignore[assignment]

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def time(self) -> float:
        """Simulation time in seconds."""
        return self.tick / PHYSICS_HZ

    def add_obstacle(self, box: Box) -> None:
        """Drop a box into the physics world only: the map does not know it (a person, a cart)."""
        self._add_box(box)
        self._added.append(box)
        if self._scene is not None:  # the baked light changes with it: bake again at the next image
            self._scene.close()
            self._scene = None

    def _add_box(self, box: Box) -> None:
        cid = self.client
        half = [box.sx / 2, box.sy / 2, box.sz / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        vis, texture = self._visuals.box(box)
        body = p.createMultiBody(
            0,
            col,
            vis,
            basePosition=[box.x, box.y, box.sz / 2],
            baseOrientation=p.getQuaternionFromEuler([0, 0, box.yaw]),
            physicsClientId=cid,
        )
        self._box_ids[body] = box.name
        if texture is not None:
            p.changeVisualShape(body, -1, textureUniqueId=texture, physicsClientId=cid)

    # ---- actuation -------------------------------------------------------
    def set_cmd_vel(self, linear: float, angular: float) -> tuple[float, float]:
        """Command a Twist (linear.x, angular.z); returns it as clamped."""
        if not (math.isfinite(linear) and math.isfinite(angular)):
            linear, angular = 0.0, 0.0
        v = max(-MAX_LINEAR, min(MAX_LINEAR, linear))
        w = max(-MAX_ANGULAR, min(MAX_ANGULAR, angular))
        self._cmd = (v, w)
        return self._cmd

    @property
    def cmd_vel(self) -> tuple[float, float]:
        """The twist the base is executing now, after acceleration limits."""
        return self._vel

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` fixed ticks, updating odometry on schedule."""
        cid = self.client
        left, right = self._wheels
        for _ in range(n):
            v, w = self._vel
            tv, tw = self._cmd
            dv, dw = MAX_LINEAR_ACCEL * self.dt, MAX_ANGULAR_ACCEL * self.dt
            v += max(-dv, min(dv, tv - v))
            w += max(-dw, min(dw, tw - w))
            if (v, w) != self._vel or not self._motor_set:
                self._vel = (v, w)
                half = w * WHEEL_SEPARATION / 2
                p.setJointMotorControlArray(
                    self.robot,
                    [left, right],
                    p.VELOCITY_CONTROL,
                    targetVelocities=[(v - half) / WHEEL_RADIUS, (v + half) / WHEEL_RADIUS],
                    forces=[WHEEL_TORQUE, WHEEL_TORQUE],
                    physicsClientId=cid,
                )
                self._motor_set = True
            p.stepSimulation(physicsClientId=cid)
            self.tick += 1
            if self.tick % ODOM_EVERY == 0:
                self._update_odometry()

    # ---- sensing ---------------------------------------------------------
    def _read_wheels(self) -> tuple[float, float]:
        states = p.getJointStates(self.robot, list(self._wheels), physicsClientId=self.client)
        return states[0][0], states[1][0]

    def _update_odometry(self) -> None:
        left, right = self._read_wheels()
        dl = (left - self._wheel_angles[0]) * WHEEL_RADIUS
        dr = (right - self._wheel_angles[1]) * WHEEL_RADIUS
        self._wheel_angles = (left, right)
        k = self.odom_noise.k
        if k > 0:
            noise = self._rng.standard_normal(2).tolist()
            dl += k * math.sqrt(abs(dl)) * noise[0]
            dr += k * math.sqrt(abs(dr)) * noise[1]
        ds = (dl + dr) / 2
        dth = (dr - dl) / WHEEL_SEPARATION
        o = self.odom
        mid = o.yaw + dth / 2
        c, s = math.cos(mid), math.sin(mid)
        self.odom_cov = _propagate(self.odom_cov, ds, c, s, k * k * abs(dl), k * k * abs(dr))
        step_dt = ODOM_EVERY / PHYSICS_HZ
        self.odom = Odometry(
            o.x + ds * c, o.y + ds * s, wrap_angle(o.yaw + dth), ds / step_dt, dth / step_dt, self.odom_cov
        )

    def ground_truth(self) -> Pose2D:
        """The true pose of base_footprint (kept apart from the robot's belief)."""
        pos, orn = p.getBasePositionAndOrientation(self.robot, physicsClientId=self.client)
        yaw = p.getEulerFromQuaternion(orn)[2]
        return Pose2D(pos[0], pos[1], yaw)

    def ground_truth_twist(self) -> tuple[float, float]:
        lin, ang = p.getBaseVelocity(self.robot, physicsClientId=self.client)
        yaw = self.ground_truth().yaw
        return lin[0] * math.cos(yaw) + lin[1] * math.sin(yaw), ang[2]

    def scan_due(self) -> bool:
        return self.tick % SCAN_EVERY == 0

    def scan(self) -> Scan:
        """Cast the 360 LDS-01 rays from the true sensor pose (with range noise)."""
        truth = self.ground_truth()
        c, s = math.cos(truth.yaw), math.sin(truth.yaw)
        ox = truth.x + c * SCAN_OFFSET[0] - s * SCAN_OFFSET[1]
        oy = truth.y + s * SCAN_OFFSET[0] + c * SCAN_OFFSET[1]
        rot = np.array([[c, -s], [s, c]])
        dirs = self._ray_dirs @ rot.T
        n = len(dirs)
        origin = np.array([ox, oy, SCAN_OFFSET[2]])
        starts = np.empty((n, 3))
        ends = np.empty((n, 3))
        starts[:, :2] = origin[:2] + dirs * SCAN_MIN
        starts[:, 2] = origin[2]
        ends[:, :2] = origin[:2] + dirs * SCAN_MAX
        ends[:, 2] = origin[2]
        hits = p.rayTestBatch(starts.tolist(), ends.tolist(), physicsClientId=self.client)
        frac = np.array([h[2] if h[0] >= 0 and h[0] != self.robot else 1.0 for h in hits])
        ranges = SCAN_MIN + frac * (SCAN_MAX - SCAN_MIN)
        ranges = ranges + self._rng.normal(0.0, SCAN_SIGMA, n)
        ranges = np.round(ranges / SCAN_RESOLUTION) * SCAN_RESOLUTION
        ranges = np.where(frac >= 1.0, np.inf, np.clip(ranges, SCAN_MIN, SCAN_MAX))
        self._last_scan = Scan(self.time, ranges)
        return self._last_scan

    @property
    def last_scan(self) -> Scan | None:
        return self._last_scan

    def camera_image(self, width: int = 320, height: int = 240) -> np.ndarray:
        """The front camera's RGB image (height x width x 3, uint8), rendered now."""
        truth = self.ground_truth()
        eye, target = camera_eye(truth.x, truth.y, truth.yaw)
        aspect = width / height
        vfov = 2 * math.degrees(math.atan(math.tan(CAMERA_HFOV / 2) / aspect))
        if self.renderer == "moderngl":
            return self._gl_image(eye, target, vfov, aspect, width, height)
        view = p.computeViewMatrix(eye, target, [0, 0, 1], physicsClientId=self.client)
        proj = p.computeProjectionMatrixFOV(vfov, aspect, 0.02, 30.0, physicsClientId=self.client)
        _, _, rgba, _, _ = p.getCameraImage(
            width, height, view, proj, physicsClientId=self.client, **render_choice.camera_kwargs(self.renderer)
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3]

    def _gl_image(
        self, eye: list[float], target: list[float], vfov: float, aspect: float, width: int, height: int
    ) -> np.ndarray:
        """The moderngl frame with the same view and projection as PyBullet's (its scene baked at the first)."""
        from core.sim import moderngl_renderer as gl

        if self._scene is None:
            self._scene = gl.Scene(self.world, tuple(self._added))
        view = gl.look_at(np.asarray(eye), np.asarray(target), np.array([0.0, 0.0, 1.0]))
        return self._scene.render(view, gl.perspective(vfov, aspect, 0.02, 30.0), width, height)

    def contacts(self) -> list[str]:
        """Names of world boxes the robot touches now (the floor excluded)."""
        names = set()
        for cp in p.getContactPoints(bodyA=self.robot, physicsClientId=self.client):
            other = cp[2]
            if other in self._box_ids:
                names.add(self._box_ids[other])
        return sorted(names)


def camera_eye(x: float, y: float, yaw: float) -> tuple[list[float], list[float]]:
    """Where the front camera is, and a point 1 m ahead of it, with the robot at (x, y, yaw) (world frame)."""
    c, s = math.cos(yaw), math.sin(yaw)
    ex = x + c * CAMERA_OFFSET[0] - s * CAMERA_OFFSET[1]
    ey = y + s * CAMERA_OFFSET[0] + c * CAMERA_OFFSET[1]
    return [ex, ey, CAMERA_OFFSET[2]], [ex + c, ey + s, CAMERA_OFFSET[2]]


def _propagate(cov: tuple[float, ...], ds: float, c: float, s: float, var_l: float, var_r: float) -> tuple[float, ...]:
    """Odometry covariance step, F P F^T + G Q G^T (Siegwart's model), in floats.

    Written out by hand because it runs at 30 Hz inside the physics loop,
    where 3x3 numpy calls would cost more than the physics step itself.
    """
    p00, p01, p02, _, p11, p12, _, _, p22 = cov
    a, b = -ds * s, ds * c  # F = [[1, 0, a], [0, 1, b], [0, 0, 1]]
    n00 = p00 + 2 * a * p02 + a * a * p22
    n01 = p01 + a * p12 + b * p02 + a * b * p22
    n02 = p02 + a * p22
    n11 = p11 + 2 * b * p12 + b * b * p22
    n12 = p12 + b * p22
    L = WHEEL_SEPARATION
    g = (
        (c / 2 - ds * s / (2 * L), c / 2 + ds * s / (2 * L)),
        (s / 2 + ds * c / (2 * L), s / 2 - ds * c / (2 * L)),
        (-1 / L, 1 / L),
    )
    q = [[sum(g[i][k] * g[j][k] * (var_l, var_r)[k] for k in range(2)) for j in range(3)] for i in range(3)]
    n00 += q[0][0]
    n01 += q[0][1]
    n02 += q[0][2]
    n11 += q[1][1]
    n12 += q[1][2]
    n22 = p22 + q[2][2]
    return (n00, n01, n02, n01, n11, n12, n02, n12, n22)

"""
The simulated plant: the machine's MJCF (``describe.mjcf``) in MuJoCo, stepped at a fixed dt.

``Plant(model)`` compiles the twin; ``assemble`` puts it at a state of the core (the 36 joint
values and rates of ``InverseDynamics.solve(...).motion`` and the platform's pose and
twist), ``apply`` holds six leg forces (N, positive pushes the platform away, as the core's
actuator forces) and a wrench on the platform (force at O_P, moment about O_P, in B, as
``solve``'s ``wrench``) until the next ``apply``, ``step`` advances the time.  It reads
what the encoders measure (q4 and q̇4 of each leg, from the MJCF's sensors) and the ground
truth: the platform's pose, twist and acceleration (a of O_P and α, in B) and the welds'
violation.  ``render`` writes a PNG picture offscreen (MUJOCO_GL=egl on a machine without a
display).

MuJoCo's free joint holds the linear velocity of the body's origin (O_P) in the world frame
(B) and the angular velocity in the body frame (P); MuJoCo applies ``xfrc_applied`` at the
body's centre of mass, so the moment about O_P is moved there.

Tool (no ROS): imports ``describe`` and ``model``; mujoco (the ``sim`` extra) is imported
when a plant is made.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from . import describe
from .model import Model, N_LEGS


class PlantError(Exception):
    """The twin cannot be built or stepped: the message says why."""


def import_mujoco():
    """Return the mujoco module, or raise PlantError saying how to install it."""
    if not os.environ.get('DISPLAY'):        # MuJoCo picks its GL when it is imported
        os.environ.setdefault('MUJOCO_GL', 'egl')
    try:
        import mujoco
    except ImportError as err:
        raise PlantError(f'the twin needs MuJoCo ({err}): pip install mujoco, or the '
                         "package's extra: pip install -e '.[sim]'") from None
    return mujoco


class Plant:
    """One MuJoCo twin of a model (module docstring)."""

    def __init__(self, model: Model, dt: float = describe.TIMESTEP, *, gravity=None,
                 xml: str | None = None, **mjcf_options):
        if not (np.isfinite(dt) and dt > 0):
            raise PlantError(f'dt must be a positive number of seconds, got {dt!r}')
        self.mujoco = mujoco = import_mujoco()
        self.model = model
        self.xml = xml if xml is not None else describe.mjcf(
            model, timestep=dt, gravity=gravity, **mjcf_options)
        try:
            self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        except ValueError as err:
            reason = ' '.join(str(err).replace('Error: ', '').split())
            raise PlantError(f'MuJoCo refuses the model {model.source}: {reason}') from None
        self.mj_model.opt.timestep = dt
        self.data = mujoco.MjData(self.mj_model)
        joint = self.mj_model.joint
        names = [[describe.joint_name(leg, i) for i in range(1, 7)]
                 for leg in range(1, N_LEGS + 1)]
        self._leg_qpos = np.array([[joint(n).qposadr[0] for n in row] for row in names])
        self._leg_qvel = np.array([[joint(n).dofadr[0] for n in row] for row in names])
        free = joint(describe.PLATFORM_LINK)
        self._pose_at, self._twist_at = int(free.qposadr[0]), int(free.dofadr[0])
        self._platform = int(self.mj_model.body(describe.PLATFORM_LINK).id)
        self._tips = [int(self.mj_model.body(describe.link_name(leg, 6)).id)
                      for leg in range(1, N_LEGS + 1)]
        sensor = self.mj_model.sensor
        self._q4_at = np.array([sensor(f'leg{leg}_q4').adr[0] for leg in range(1, N_LEGS + 1)])
        self._q4_rate_at = np.array([sensor(f'leg{leg}_q4_rate').adr[0]
                                     for leg in range(1, N_LEGS + 1)])
        self._com = self.mj_model.body_ipos[self._platform].copy()     # in P
        self._wrench = np.zeros(6)
        self.reset()

    @property
    def dt(self) -> float:
        return float(self.mj_model.opt.timestep)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self):
        """Put the twin at rest at home (the MJCF's keyframe), no forces, time 0."""
        self.mujoco.mj_resetDataKeyframe(self.mj_model, self.data, 0)
        self._wrench[:] = 0.0
        self.mujoco.mj_forward(self.mj_model, self.data)

    # ----- state -------------------------------------------------------------------------
    def assemble(self, q, qd, position, rotation, twist=None) -> float:
        """
        Set the twin's state: joint values and rates (6, 6), the platform's pose and twist.

        Return the welds' violation (m, ``weld_violation``) of that state.
        """
        d = self.data
        d.qpos[self._leg_qpos] = np.asarray(q, float)
        d.qvel[self._leg_qvel] = np.asarray(qd, float)
        rotation = np.asarray(rotation, float)
        twist = np.zeros(6) if twist is None else np.asarray(twist, float)
        d.qpos[self._pose_at:self._pose_at + 3] = position
        d.qpos[self._pose_at + 3:self._pose_at + 7] = describe.mjcf_quaternion(rotation)
        d.qvel[self._twist_at:self._twist_at + 3] = twist[:3]
        d.qvel[self._twist_at + 3:self._twist_at + 6] = rotation.T @ twist[3:]
        d.qacc_warmstart[:] = 0.0
        self.forward()
        return self.weld_violation()

    def apply(self, forces, wrench=None):
        """Hold six leg forces (N) and a wrench on the platform at O_P in B (default none)."""
        forces = np.asarray(forces, float)
        if forces.shape != (N_LEGS,) or not np.all(np.isfinite(forces)):
            raise PlantError(f'leg forces must be 6 finite numbers, got {forces!r}')
        wrench = np.zeros(6) if wrench is None else np.asarray(wrench, float)
        if wrench.shape != (6,) or not np.all(np.isfinite(wrench)):
            raise PlantError(f'the wrench must be 6 finite numbers, got {wrench!r}')
        self.data.ctrl[:] = forces
        self._wrench[:] = wrench
        self._put_wrench()

    def _put_wrench(self):
        """xfrc_applied of the held wrench: its moment moved from O_P to the centre of mass."""
        _, rotation = self.pose()
        force, moment = self._wrench[:3], self._wrench[3:]
        x, y, z = -(rotation @ self._com)                   # from the centre of mass to O_P
        applied = self.data.xfrc_applied[self._platform]
        applied[:3] = force
        applied[3:] = (moment[0] + y * force[2] - z * force[1],
                       moment[1] + z * force[0] - x * force[2],
                       moment[2] + x * force[1] - y * force[0])

    def forward(self):
        """Recompute the derived quantities of the state (accelerations, sensors)."""
        self._put_wrench()
        self.mujoco.mj_forward(self.mj_model, self.data)

    def step(self, steps: int = 1):
        """
        Advance ``steps`` time steps with the held forces and wrench.

        The wrench's moment is moved to the centre of mass once, at the start: over a
        control period the platform turns by well under a mrad.
        """
        self._put_wrench()
        self.mujoco.mj_step(self.mj_model, self.data, nstep=steps)
        if not np.all(np.isfinite(self.data.qpos)):
            raise PlantError(f'the simulation diverged at t = {self.time:.6g} s')

    # ----- what the encoders measure ---------------------------------------------------
    # Read from the state itself: after mj_step, MuJoCo's sensors and body poses are those
    # of the state before the step (of the last stage, with RK4), not of the new one.
    def leg_positions(self) -> np.ndarray:
        """q4 of each leg (m), what the MJCF's sensor leg<j>_q4 reads after ``forward``."""
        return self.data.qpos[self._leg_qpos[:, 3]]

    def leg_rates(self) -> np.ndarray:
        """q̇4 of each leg (m/s), the sensor leg<j>_q4_rate."""
        return self.data.qvel[self._leg_qvel[:, 3]]

    def sensed_legs(self) -> tuple[np.ndarray, np.ndarray]:
        """Return q4 and q̇4 as the MJCF's sensors read them (after ``forward``)."""
        data = self.data.sensordata
        return data[self._q4_at].copy(), data[self._q4_rate_at].copy()

    def joint_positions(self) -> np.ndarray:
        """All 36 joint values (6 legs, 6 joints), as the core's ``motion.q``."""
        return self.data.qpos[self._leg_qpos].copy()

    def joint_rates(self) -> np.ndarray:
        return self.data.qvel[self._leg_qvel].copy()

    # ----- ground truth ------------------------------------------------------------------
    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the position of O_P and the rotation of P, in B."""
        pose = self.data.qpos[self._pose_at:self._pose_at + 7]
        rotation = np.empty(9)
        self.mujoco.mju_quat2Mat(rotation, pose[3:] / np.linalg.norm(pose[3:]))
        return pose[:3].copy(), rotation.reshape(3, 3)

    def twist(self) -> np.ndarray:
        """Return (v of O_P, ω), in B."""
        _, rotation = self.pose()
        v = self.data.qvel[self._twist_at:self._twist_at + 6]
        return np.concatenate([v[:3], rotation @ v[3:]])

    def acceleration(self) -> np.ndarray:
        """Return (a of O_P, α) in B, of the last ``forward`` or ``step``."""
        _, rotation = self.pose()
        a = self.data.qacc[self._twist_at:self._twist_at + 6]
        return np.concatenate([a[:3], rotation @ a[3:]])

    def weld_violation(self) -> float:
        """Largest distance (m) of a leg's tip from the platform's P_j."""
        self.mujoco.mj_kinematics(self.mj_model, self.data)
        position, rotation = self.pose()
        points = position + self.model.platform_points @ rotation.T
        return float(np.max(np.linalg.norm(self.data.xpos[self._tips] - points, axis=1)))

    # ----- pictures ----------------------------------------------------------------------
    def render(self, path, width: int = 960, height: int = 720, camera: str = 'overview'):
        """Write a PNG picture of the twin (offscreen GL: MUJOCO_GL=egl without a display)."""
        try:
            renderer = self.mujoco.Renderer(self.mj_model, height=height, width=width)
        except Exception as err:  # noqa: B902 - any GL failure means no picture
            raise PlantError(f'no offscreen GL for a picture ({type(err).__name__}: {err})') \
                from None
        try:
            self.mujoco.mj_forward(self.mj_model, self.data)
            renderer.update_scene(self.data, camera=camera)
            pixels = renderer.render()
        finally:
            renderer.close()
        _write_png(Path(path), pixels)


def _write_png(path: Path, pixels):
    """Write an RGB array (height, width, 3) as a PNG file (matplotlib's writer)."""
    from matplotlib import image
    image.imsave(path, pixels)

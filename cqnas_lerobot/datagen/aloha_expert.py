"""Scripted bimanual experts for gym-aloha transfer-cube and insertion, as ALOHA's scripted datasets were made:

1. the expert moves both grippers through waypoints placed relative to the objects, in the end-effector
   (mocap) variant of the task that gym-aloha ships (bimanual_viperx_end_effector_*.xml);
2. the joint trajectory of that episode (6 arm joints per arm, and the normalised gripper COMMAND, not the
   measured finger position: a closed gripper is blocked open by the cube it holds) is recorded;
3. the recording is replayed as absolute joint targets in the joint-space env with the same object poses
   (cqnas_lerobot/datagen/aloha.py).

Transfer-cube: the right arm goes above the cube, down, closes and lifts it to the meeting point; the left
arm meets it turned 90 degrees about x and closes, the right gripper opens, the arms move apart (stage
reward 4: the left gripper touches the cube off the table). Insertion: each arm picks its object (right:
peg, left: socket), both lift them to the middle and push them together (stage reward 4: peg touches pin).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from gym_aloha.constants import ASSETS_DIR, DT, normalize_puppet_gripper_position
from gym_aloha.tasks.sim_end_effector import InsertionEndEffectorTask, TransferCubeEndEffectorTask

from cqnas_lerobot.envs.aloha_env import MAX_STAGE_REWARD, object_pose

EXPERT_STEPS = 400  # the waypoint schedule's length (ALOHA's scripted episodes are 400 steps)
MEET_XYZ = np.array([0.0, 0.5, 0.25])  # where the cube changes hands


def axis_angle_quat(axis, degrees: float) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_axisAngle2Quat(out, np.asarray(axis, np.float64), np.deg2rad(degrees))
    return out


class _PlacedObjects:
    """Mixin for gym-aloha's end-effector tasks: objects placed at `self.object_pose` (gym-aloha draws them
    from the global numpy generator) and no per-step camera renders."""

    object_joints: tuple[str, ...] = ()
    object_pose: np.ndarray | None = None

    def initialize_episode(self, physics):
        # gym-aloha's start pose puts each mocap at its gripper_link origin, while the weld holds it ~13 cm
        # further out, between the fingers: the arms move there in the first ~5 steps (up to 0.26 rad in one
        # step). Aligning the mocaps instead made 3 of 20 grasps miss (cube far out in x and y), so it stays.
        self.initialize_robots(physics)
        for i, joint in enumerate(self.object_joints):
            start = physics.model.jnt_qposadr[physics.model.name2id(joint, "joint")]
            physics.data.qpos[start : start + 7] = self.object_pose[7 * i : 7 * i + 7]
        base.Task.initialize_episode(self, physics)

    def get_observation(self, physics):
        obs = collections.OrderedDict()
        obs["qpos"] = self.get_qpos(physics)
        obs["env_state"] = self.get_env_state(physics)
        obs["mocap_pose_left"] = np.concatenate([physics.data.mocap_pos[0], physics.data.mocap_quat[0]])
        obs["mocap_pose_right"] = np.concatenate([physics.data.mocap_pos[1], physics.data.mocap_quat[1]])
        obs["gripper_ctrl"] = physics.data.ctrl.copy()
        return obs


class _EndEffectorTransferCubeTask(_PlacedObjects, TransferCubeEndEffectorTask):
    object_joints = ("red_box_joint",)


class _EndEffectorInsertionTask(_PlacedObjects, InsertionEndEffectorTask):
    object_joints = ("red_peg_joint", "blue_socket_joint")


@dataclass
class Waypoint:
    t: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float  # normalised: 0 closed, 1 open


def _interpolate(waypoints: list[Waypoint], t: int) -> np.ndarray:
    """Gripper pose (xyz, quat) and gripper command at step t, linear between the bracketing waypoints."""
    if t >= waypoints[-1].t:
        w = waypoints[-1]
        return np.concatenate([w.xyz, w.quat, [w.gripper]])
    nxt = next(i for i, w in enumerate(waypoints) if w.t > t)
    a, b = waypoints[nxt - 1], waypoints[nxt]
    f = (t - a.t) / (b.t - a.t)
    quat = a.quat + f * (b.quat - a.quat)  # the two quats are close: a normalised lerp is enough
    quat = quat / np.linalg.norm(quat)
    return np.concatenate([a.xyz + f * (b.xyz - a.xyz), quat, [a.gripper + f * (b.gripper - a.gripper)]])


class TransferCubeWaypointPolicy:
    """Open-loop waypoint plan made from the first observation (initial mocap poses and the cube pose)."""

    def __init__(self, first_obs: dict):
        left0, right0 = first_obs["mocap_pose_left"], first_obs["mocap_pose_right"]
        cube = first_obs["env_state"][:3]
        # Orientations are absolute: identity = the gripper at gym-aloha's nominal start pose.
        pick_quat = axis_angle_quat([0, 1, 0], -60)  # tilted down towards the cube
        meet_quat = axis_angle_quat([1, 0, 0], 90)  # the left gripper turned to face the right one
        z = np.zeros(3)
        self.left = [
            Waypoint(0, left0[:3], left0[3:], 0.0),
            Waypoint(100, MEET_XYZ + [-0.1, 0, -0.02], meet_quat, 1.0),  # approach the meeting point
            Waypoint(260, MEET_XYZ + [0.02, 0, -0.02], meet_quat, 1.0),  # around the cube
            Waypoint(310, MEET_XYZ + [0.02, 0, -0.02], meet_quat, 0.0),  # close
            Waypoint(360, MEET_XYZ + [-0.1, 0, -0.02], meet_quat, 0.0),  # pull away with it
            Waypoint(EXPERT_STEPS, MEET_XYZ + [-0.1, 0, -0.02], meet_quat, 0.0),
        ]
        self.right = [
            Waypoint(0, right0[:3], right0[3:], 0.0),
            Waypoint(90, cube + [0, 0, 0.08], pick_quat, 1.0),  # above the cube, open
            Waypoint(130, cube + [0, 0, -0.015], pick_quat, 1.0),  # down
            Waypoint(170, cube + [0, 0, -0.015], pick_quat, 0.0),  # close
            Waypoint(200, MEET_XYZ + [0.1, 0, 0], pick_quat, 0.0),  # lift towards the middle
            Waypoint(220, MEET_XYZ + z, pick_quat, 0.0),  # meeting point
            Waypoint(310, MEET_XYZ + z, pick_quat, 1.0),  # let go once the left gripper holds it
            Waypoint(360, MEET_XYZ + [0.1, 0, 0], pick_quat, 1.0),  # move away
            Waypoint(EXPERT_STEPS, MEET_XYZ + [0.1, 0, 0], pick_quat, 1.0),
        ]

    def __call__(self, t: int) -> np.ndarray:
        """16-dim end-effector action: left (xyz, quat, gripper), right (xyz, quat, gripper)."""
        return np.concatenate([_interpolate(self.left, t), _interpolate(self.right, t)])


class InsertionWaypointPolicy:
    """Right arm picks the peg, left arm the socket; both bring them to the middle and push them together."""

    MEET = np.array([0.0, 0.5, 0.15])
    PEG_LIFT = 0.00715  # the peg sits a little higher than the socket's opening

    def __init__(self, first_obs: dict):
        left0, right0 = first_obs["mocap_pose_left"], first_obs["mocap_pose_right"]
        peg, socket = first_obs["env_state"][:3], first_obs["env_state"][7:10]
        left_quat = axis_angle_quat([0, 1, 0], 60)  # absolute, as in TransferCubeWaypointPolicy
        right_quat = axis_angle_quat([0, 1, 0], -60)
        meet, lift = self.MEET, self.PEG_LIFT

        def arm(start, obj, quat, side: float, z_meet: float):
            return [
                Waypoint(0, start[:3], start[3:], 0.0),
                Waypoint(120, obj + [0, 0, 0.08], quat, 1.0),  # above the object, open
                Waypoint(170, obj + [0, 0, -0.03], quat, 1.0),  # down
                Waypoint(220, obj + [0, 0, -0.03], quat, 0.0),  # close
                Waypoint(285, meet + [0.1 * side, 0, z_meet], quat, 0.0),  # lift to either side of the middle
                Waypoint(340, meet + [0.05 * side, 0, z_meet], quat, 0.0),  # push together
                Waypoint(EXPERT_STEPS, meet + [0.05 * side, 0, z_meet], quat, 0.0),
            ]

        self.left = arm(left0, socket, left_quat, -1.0, 0.0)
        self.right = arm(right0, peg, right_quat, 1.0, lift)

    def __call__(self, t: int) -> np.ndarray:
        return np.concatenate([_interpolate(self.left, t), _interpolate(self.right, t)])


# Stiffer weld impedance (XML: solimp .25 .25): with it the mocap welds lag their waypoints by 5-15 cm
# against the joints' frictionloss under MuJoCo 3 and every grasp misses; with this ~1 cm.
WELD_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)


def stiffen_mocap_welds(model) -> None:
    """The weld's relative pose is kept as compiled: each mocap body sits between its gripper's fingers."""
    for i in range(model.neq):
        if model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
            model.eq_solimp[i] = WELD_SOLIMP


EE_TASKS = {  # task -> (end-effector XML, task class, waypoint policy)
    "transfer_cube": (
        "bimanual_viperx_end_effector_transfer_cube.xml",
        _EndEffectorTransferCubeTask,
        TransferCubeWaypointPolicy,
    ),
    "insertion": (
        "bimanual_viperx_end_effector_insertion.xml",
        _EndEffectorInsertionTask,
        InsertionWaypointPolicy,
    ),
}


class EndEffectorSim:
    """A mocap-controlled gym-aloha sim (no rendering): reset(object_pose) and step(16-dim action)."""

    def __init__(self, task: str = "transfer_cube"):
        xml, task_cls, self.policy_cls = EE_TASKS[task]
        self.task_name = task
        self.physics = dm_mujoco.Physics.from_xml_path(str(ASSETS_DIR / xml))
        stiffen_mocap_welds(self.physics.model.ptr)
        self.task = task_cls()
        self._env = control.Environment(
            self.physics, self.task, float("inf"), control_timestep=DT, flat_observation=False
        )

    def reset(self, object_pose: np.ndarray):
        self.task.object_pose = np.asarray(object_pose, np.float64)
        return self._env.reset()

    def step(self, action: np.ndarray):
        return self._env.step(action)


@dataclass
class ExpertEpisode:
    seed: int  # the joint env's reset(seed) gives the same cube pose
    object_pose: np.ndarray  # cube (7,) or peg + socket (14,), as gym-aloha's reset(seed) places them
    joint_targets: np.ndarray  # (EXPERT_STEPS, 14): joint positions after each step, gripper = command
    success: bool  # stage reward 4 reached in the end-effector sim
    success_step: int | None  # first step (1-based) with stage reward 4


def joint_target(obs: dict) -> np.ndarray:
    """14-dim joint-space action equivalent to where the end-effector sim is now: measured arm joints,
    normalised gripper ctrl (the command, which squeezes; the measured finger stays open on the cube)."""
    target = obs["qpos"].copy()
    target[6] = normalize_puppet_gripper_position(obs["gripper_ctrl"][0])
    target[13] = normalize_puppet_gripper_position(obs["gripper_ctrl"][2])
    return target


def run_expert(task: str, seed: int, sim: EndEffectorSim | None = None) -> ExpertEpisode:
    """One scripted episode in the end-effector sim, objects where the joint env's reset(seed) puts them."""
    sim = sim if sim is not None and sim.task_name == task else EndEffectorSim(task)
    pose = object_pose(task, seed)
    first = sim.reset(pose)
    policy = sim.policy_cls(first.observation)
    targets, success_step = [], None
    for t in range(EXPERT_STEPS):
        ts = sim.step(policy(t))
        targets.append(joint_target(ts.observation))
        if success_step is None and ts.reward >= MAX_STAGE_REWARD:
            success_step = t + 1
    return ExpertEpisode(seed, pose, np.asarray(targets), success_step is not None, success_step)

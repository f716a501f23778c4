"""The daemon's own loop on a virtual clock (`sim.virtual.VirtualWorld`): the drivers follow the
firmware's limits; a seed run twice is the same run; a small room runs well under its simulated
time; a box beside the path the forward camera cannot see is never hit; a true collision is
the outcome `collision`, exit 4; `run --sim --clock virtual --map truth` says its map."""

from __future__ import annotations

import io
import json
import time

import numpy as np
import pytest

from drivers.contracts import ArmState, Pose2D
from drivers.errors import JointLimitError
from mobile_arm.cli import main
from mobile_arm.exit_codes import ExitCode, for_outcome
from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.mecanum import MecanumKinematics
from mobile_arm.model.robot import MobileArm
from mobile_arm.planning.scene import Scene
from mobile_arm.runtime.launch import RunResult, launch
from mobile_arm.runtime.timebase import VirtualClock
from mobile_arm.sim.virtual import BASE_ACCEL, VirtualArm, VirtualBase, VirtualWorld
from tests.reference.launch import settings  # noqa: F401

# A small room: the goal 1.2 m to the robot's left (+y), where the camera (facing +x) does not
# look at the start; a tall box beside that path.
BESIDE = Box(np.array([0.45, 0.7, 0.4]), np.array([0.12, 0.15, 0.4]))


def small_room(robot: MobileArm, obstacles: tuple[Box, ...] = (BESIDE,)) -> Scene:
    return Scene("mobile_arm", ARM_JOINTS, 0.0,
                 np.array([-0.8, -0.8, -0.01]), np.array([1.2, 1.9, 1.2]), robot.neutral(),
                 (np.array([-0.15, 1.05]), np.array([0.25, 1.45])), None, obstacles,
                 name="small")


def run(robot: MobileArm, scene: Scene, settings, map: str = "perceived",
        world=None) -> RunResult:
    return launch(robot, scene, settings, grasp=False, stream=io.StringIO(), map=map,
                  world=world or (lambda: VirtualWorld.for_run(robot, scene, settings, map=map)))


# -- the drivers -----------------------------------------------------------------------------

def test_the_arm_follows_its_blocks_at_the_firmware_speed_within_its_limits() -> None:
    clock = VirtualClock()
    arm = VirtualArm(clock)
    assert arm.status().state is ArmState.ALARM  # locked until homed
    arm.home()
    assert clock.now() > 0 and arm.status().state is ArmState.IDLE
    fast = np.zeros(6)
    fast[0] = 100.0  # rad/s: far beyond J1's firmware speed
    arm.stream_velocity(fast, 0.02)
    arm.stream_velocity(fast, 0.02)  # queued after the first
    clock.sleep(0.01)
    assert arm.joints[0] == pytest.approx(arm.vmax[0] * 0.01)
    clock.sleep(0.1)
    assert arm.joints[0] == pytest.approx(arm.vmax[0] * 0.04)
    assert arm.status().state is ArmState.IDLE
    arm.stream_velocity(fast * 0.001, 0.02)
    clock.sleep(0.005)
    arm.hold()  # stops where it is
    q = arm.joints
    clock.sleep(0.1)
    np.testing.assert_array_equal(arm.joints, q)
    assert arm.status().state is ArmState.HOLD
    arm.recover()
    with pytest.raises(JointLimitError):  # past J1's limit, moving outward
        arm.stream_velocity(fast, 100.0)


def test_the_base_ramps_at_the_firmware_acceleration_and_odometry_is_its_pose() -> None:
    clock = VirtualClock()
    kin = MecanumKinematics.from_config(MobileArm.load().config.mecanum)
    base = VirtualBase(clock, kin, np.array([1.0, 2.0, np.pi / 2]))
    base.send_velocity(np.array([0.5, 0.0, 0.0]))
    clock.sleep(0.1)
    assert base.feedback().velocity[0] == pytest.approx(BASE_ACCEL[0] * 0.1, abs=0.021)
    for _ in range(50):  # commanded every tick (the host's watchdog)
        base.send_velocity(np.array([0.5, 0.0, 0.0]))
        clock.sleep(0.02)
    assert base.feedback().velocity[0] == pytest.approx(0.5)
    pose = base.true_pose()
    assert pose[0] == pytest.approx(1.0, abs=1e-9) and pose[1] > 2.3  # facing +y: drove +y
    odo = base.odometry()
    np.testing.assert_allclose([odo.x, odo.y, odo.yaw], [pose[1] - 2.0, 0.0, 0.0], atol=1e-9)
    base.reset_odometry(Pose2D(*pose))  # as the daemon does: odometry is the world pose
    base.send_velocity(np.array([0.0, 0.3, 0.2]))
    clock.sleep(0.3)
    odo = base.odometry()
    np.testing.assert_allclose([odo.x, odo.y, odo.yaw], base.true_pose(), atol=1e-9)
    clock.sleep(1.0)  # no command: the watchdog stops it
    assert base.feedback().velocity[0] == 0.0


# -- the daemon on the virtual clock ------------------------------------------------------------

def test_a_seed_run_twice_is_the_same_run(robot: MobileArm, settings) -> None:
    """Same room, same seed, perceived map: the same outcome, the same true trajectory sample
    for sample (was: real time only, different outcomes)."""
    scene = small_room(robot)
    a, b = run(robot, scene, settings), run(robot, scene, settings)
    assert a.outcome == b.outcome and a.reason == b.reason, (a.reason, b.reason)
    assert a.summary["ticks"] == b.summary["ticks"] > 50
    np.testing.assert_array_equal(a.trajectory[0], b.trajectory[0])
    np.testing.assert_array_equal(a.trajectory[1], b.trajectory[1])
    # the box beside the path, which the camera facing forward at the start does not see,
    # is never hit: the robot drives only where it has seen free
    assert a.safety["collisions"] == 0 and a.safety["min_clearance_m"] >= 0.0, a.safety
    assert a.exit_code == for_outcome(a.outcome), a.reason  # reached, or a named outcome
    # the box matters: the straight way to the goal hits it
    q0, q1 = scene.start_q, scene.start_q.copy()
    q1[:2] = np.mean(scene.goal_region, axis=0)
    assert min(robot.distances(q0 + f * (q1 - q0), [BESIDE]).min()
               for f in np.linspace(0, 1, 30)) < 0


def test_a_small_room_runs_well_under_its_simulated_time(robot: MobileArm, settings) -> None:
    scene = small_room(robot)
    t0 = time.process_time()
    r = run(robot, scene, settings, map="truth")
    cpu = time.process_time() - t0
    simulated = float(r.trajectory[0][-1])
    assert r.outcome == "reached" and r.safety["min_clearance_m"] >= 0, r.reason
    assert simulated > 2.0 and cpu < 0.5 * simulated, (cpu, simulated)
    assert r.map == "truth" and r.summary["replans"] == 0  # the map never changed


def test_a_planted_true_collision_is_the_outcome_and_exit_4(robot: MobileArm, settings) -> None:
    """A box the camera never renders, inside the base: outcome collision, exit FAULT."""
    scene = small_room(robot, ())
    ghost = Box(np.array([0.0, 0.0, 0.05]), np.array([0.1, 0.1, 0.05]))

    def world() -> VirtualWorld:
        w = VirtualWorld.for_run(robot, scene, settings, map="truth")
        w.obstacles = (*w.obstacles, ghost)  # judged by coal, not in the map
        return w

    r = run(robot, scene, settings, map="truth", world=world)
    assert r.safety["collisions"] > 0 and r.outcome == "collision", r.reason
    assert r.exit_code == ExitCode.FAULT == 4


def test_a_virtual_run_never_takes_the_realtime_class(robot: MobileArm, settings,
                                                      monkeypatch) -> None:
    """The loop is CPU-bound on a virtual clock: at SCHED_FIFO it would starve the machine."""
    import mobile_arm.runtime.daemon as daemon

    asked: list[int] = []
    monkeypatch.setattr(daemon, "realtime", lambda p: asked.append(p))
    assert settings.daemon.realtime_priority > 0
    run(robot, small_room(robot, ()), settings, map="truth")
    assert asked == [0]


def test_run_sim_virtual_truth_json_says_its_map(tmp_path, capsys) -> None:
    code = main(["run", "--sim", "--clock", "virtual", "--map", "truth", "--seed", "1",
                 "--no-grasp", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert s["map"] == "truth" and code == s["exit_code"] == ExitCode.DONE, s["reason"]
    assert s["true_collisions"] == 0 and s["outcome"] == "reached"
    keys = {"outcome", "reason", "ticks", "time_s", "scene", "map", "true_min_clearance_m",
            "true_collisions", "true_samples", "replans", "braked_s", "timing_ms",
            "true_tool_error_m"}  # the shape of the real-time run's
    assert keys <= set(s) and s["true_samples"] > s["ticks"] > 100


def test_the_virtual_clock_and_the_true_map_need_sim(capsys) -> None:
    for option in (["--clock", "virtual"], ["--map", "truth"]):
        assert main(["run", *option]) == ExitCode.USAGE
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and option[0] in err and "add --sim" in err, err

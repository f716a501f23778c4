"""Units of the runtime: state machine and event log, command gate, watchdog conditions,
obstacle-change test, support cut, planar pose composition, target choice."""

from __future__ import annotations

import io
import json
import math
import threading

import numpy as np
import pytest

from drivers.errors import JointLimitError
from mobile_arm.geometry.box import Box
from mobile_arm.model.dh import ARM_JOINTS
from mobile_arm.model.mecanum import compose
from mobile_arm.model.robot import MobileArm
from mobile_arm.runtime.config import DaemonConfig
from mobile_arm.runtime.daemon import Mission, below, obstacles_changed
from mobile_arm.runtime.safety import Actuators, Supervisor
from mobile_arm.runtime.states import EventLog, Fault, State, StateMachine
from mobile_arm.safety.cbf import FilterResult, SafetyFilter
from mobile_arm.safety.safe_sets import Polytope

ROOM = Polytope.from_box(np.array([-2.0, -2.0, -0.01]), np.array([2.0, 2.0, 1.5]))


class Recorder:
    """A driver stand-in that records what the gate sends (the gate's logic, not the wire)."""

    def __init__(self, fail: bool = False) -> None:
        self.calls: list[tuple[str, object]] = []
        self.fail = fail

    def stream_velocity(self, qdot, dt) -> None:
        self.calls.append(("stream", np.array(qdot)))

    def send_velocity(self, v):
        self.calls.append(("base", np.array(v)))
        return v

    def stop(self) -> None:
        if self.fail:
            raise RuntimeError("line lost")
        self.calls.append(("stop", None))

    def hold(self) -> None:
        self.calls.append(("hold", None))


def test_state_machine_logs_every_transition_as_a_json_line() -> None:
    out = io.StringIO()
    sm = StateMachine(EventLog(out))
    for s in (State.CONNECT, State.HOME, State.PERCEIVE, State.NAVIGATE, State.GRASP,
              State.DONE):
        assert sm.go(s, "why")
    assert not sm.go(State.FAULT)  # terminal: nothing more
    lines = [json.loads(x) for x in out.getvalue().splitlines()]
    assert [(x["from"], x["to"]) for x in lines] == [
        ("start", "connect"), ("connect", "home"), ("home", "perceive"),
        ("perceive", "navigate"), ("navigate", "grasp"), ("grasp", "done")]
    assert all(x["event"] == "state" and x["reason"] == "why" for x in lines)


def test_state_machine_refuses_a_skipped_state_and_allows_fault_anywhere() -> None:
    sm = StateMachine(EventLog(io.StringIO()))
    with pytest.raises(ValueError, match="start → navigate"):
        sm.go(State.NAVIGATE)
    sm.go(State.CONNECT)
    assert sm.go(State.FAULT, "lost") and sm.state is State.FAULT


def test_event_log_writes_numpy_and_enums() -> None:
    out = io.StringIO()
    EventLog(out).emit("x", q=np.arange(3.0), s=State.DONE, f=np.float64(0.5))
    line = json.loads(out.getvalue())
    assert line["q"] == [0.0, 1.0, 2.0] and line["s"] == "done" and line["f"] == 0.5


def filtered(robot: MobileArm, u: np.ndarray) -> FilterResult:
    return SafetyFilter(robot).filter(robot.neutral(), u, ROOM)


def test_gate_sends_only_filter_results(robot: MobileArm) -> None:
    arm, base = Recorder(), Recorder()
    gate = Actuators(robot, arm, base, 0.02)
    with pytest.raises(TypeError, match="only SafetyFilter results"):
        gate.send(np.zeros(robot.nv), robot.neutral())  # type: ignore[arg-type]
    u = np.zeros(robot.nv)
    u[0], u[robot.index("J1")] = 0.1, 0.05
    res = filtered(robot, u)
    gate.send(res, robot.neutral())
    (_, qdot), (_, v) = arm.calls[0], base.calls[0]
    assert qdot[0] == pytest.approx(res.u[robot.index("J1")])
    assert v == pytest.approx(robot.base_velocity_map(robot.neutral()) @ res.u)


def test_gate_sends_zero_for_a_braking_result_and_nothing_after_the_stop(robot) -> None:
    arm, base = Recorder(), Recorder()
    gate = Actuators(robot, arm, base, 0.02)
    outside = Polytope.from_box(np.array([5.0, 5.0, 0.0]), np.array([6.0, 6.0, 1.0]))
    res = SafetyFilter(robot).filter(robot.neutral(), np.ones(robot.nv) * 0.1, outside)
    assert res.braking
    gate.send(res, robot.neutral())
    assert not np.any(base.calls[-1][1]) and not np.any(arm.calls[-1][1])
    _, notes = gate.safe_stop()
    assert base.calls[-1][0] == "stop" and arm.calls[-1][0] == "hold" and notes == []
    n = len(base.calls) + len(arm.calls)
    gate.send(filtered(robot, np.zeros(robot.nv)), robot.neutral())
    gate.brake()
    assert len(base.calls) + len(arm.calls) == n  # nothing after the stop
    gate.safe_stop()
    assert len(base.calls) + len(arm.calls) == n  # the stop is sent once


def test_gate_stop_raced_by_a_command_is_sent_again_last(robot) -> None:
    arm, base = Recorder(), Recorder()
    gate = Actuators(robot, arm, base, 0.02)
    res = filtered(robot, np.r_[0.1, np.zeros(robot.nv - 1)])

    def stop_during_send(v):
        base.calls.append(("base", np.array(v)))
        threading.Thread(target=gate.safe_stop).start()
        threading.Event().wait(0.05)
        return v

    base.send_velocity = stop_during_send  # type: ignore[method-assign]
    gate.send(res, robot.neutral())
    assert base.calls[-1][0] == "stop" and arm.calls[-1][0] == "hold"


def test_gate_reports_a_stop_it_could_not_send(robot) -> None:
    gate = Actuators(robot, Recorder(), Recorder(fail=True), 0.02)
    _, notes = gate.safe_stop()
    assert len(notes) == 1 and notes[0].startswith("base stop not sent")


class StreamedArm(Recorder):
    """An arm that streams like the Mirobot driver: the blocks' end (its start + ∫ q̇ dt) is
    checked against the joint ranges, a block moving outward past one refused."""

    def __init__(self, robot: MobileArm, q: np.ndarray) -> None:
        super().__init__()
        idx = [robot.index(j) for j in ARM_JOINTS]
        self.end, self.lo, self.hi = q[idx].copy(), robot.lower[idx], robot.upper[idx]

    def stream_velocity(self, qdot, dt) -> None:
        step = np.asarray(qdot) * dt
        end = self.end + step
        if np.any(((end < self.lo) & (step < 0)) | ((end > self.hi) & (step > 0))):
            raise JointLimitError(f"joint target outside limits: {np.degrees(end)} deg")
        self.end = end


def test_gate_keeps_the_streamed_arm_within_its_ranges_when_the_status_lags(robot) -> None:
    """J2 driven into its lower limit (−30°) while the status the filter starts from lags the
    streamed blocks by 0.12 s (a loaded machine): the filter's barrier alone lets the stream
    end past the limit, the firmware refuses it (`JointLimitError`, J2 = −30.01° in a daemon
    run). The gate scales the command so the blocks end within the range, and J2 still goes
    all the way to the limit."""
    j2, lag = robot.index("J2"), 6  # ticks of 0.02 s
    q = robot.neutral()
    q[j2] = robot.lower[j2] + 0.05
    arm = StreamedArm(robot, q)
    gate, filt = Actuators(robot, arm, Recorder(), 0.02), SafetyFilter(robot)
    u_nom = np.zeros(robot.nv)
    u_nom[j2] = -robot.velocity_limit[j2]
    ends = [arm.end.copy()] * lag
    for _ in range(150):
        status = q.copy()
        status[[robot.index(j) for j in ARM_JOINTS]] = ends[-lag]
        gate.send(filt.filter(status, u_nom, ROOM), status)
        ends.append(arm.end.copy())
    lowest = min(e[ARM_JOINTS.index("J2")] for e in ends)
    assert robot.lower[j2] <= lowest < robot.lower[j2] + 1e-4


def supervisor(**kw) -> tuple[Supervisor, list[float | None]]:
    ages: list[float | None] = [None, None]
    gate = Actuators.__new__(Actuators)
    s = Supervisor(DaemonConfig(**kw), 0.02, gate, EventLog(io.StringIO()),
                   perception_age=lambda now: ages[0], state_age=lambda now: ages[1])
    return s, ages


def test_watchdog_conditions_and_their_trigger_times() -> None:
    s, ages = supervisor(perception_timeout=0.5, state_timeout=0.25, overrun=1.5)
    assert s.check(10.0) is None
    s.tick_begin(10.0)
    fault, trigger, _ = s.check(10.031)
    assert fault.source == "loop overrun" and trigger == pytest.approx(10.03)
    s.tick_end()
    s.moving = True
    assert s.check(10.0)[0].source == "perception"  # never updated while moving
    ages[0] = 0.6
    fault, trigger, _ = s.check(20.0)
    assert fault.source == "perception" and trigger == pytest.approx(19.9)
    ages[0], ages[1] = 0.1, 0.3
    fault, trigger, _ = s.check(20.0)
    assert fault.source == "state" and trigger == pytest.approx(19.95)
    s.request_stop(15)
    fault, _, signum = s.check(20.0)
    assert fault.source == "signal" and signum == 15  # an operator stop comes first


def test_watchdog_names_a_driver_fault() -> None:
    class Faulted:
        fault = RuntimeError("port gone")
        fault_time = 3.0

    s, _ = supervisor()
    s.watch("base", Faulted())
    fault, trigger, _ = s.check(5.0)
    assert fault.source == "base driver" and "port gone" in fault.reason and trigger == 3.0


BOXES = (Box.from_yaw(np.array([1.0, 0.0, 0.2]), np.array([0.1, 0.2, 0.2]), 0.3),
         Box.from_yaw(np.array([0.0, 1.5, 0.3]), np.array([0.2, 0.2, 0.3]), -0.2))


def moved(b: Box, d: float) -> Box:
    return Box(b.center + np.array([d, 0.0, 0.0]), b.half_sizes, b.rotation)


def test_obstacles_changed() -> None:
    assert not obstacles_changed(BOXES, BOXES)
    assert not obstacles_changed(BOXES, BOXES[::-1])
    assert not obstacles_changed(BOXES, (moved(BOXES[0], 0.01), BOXES[1]))
    assert obstacles_changed(BOXES, (moved(BOXES[0], 0.03), BOXES[1]))
    assert obstacles_changed(BOXES, BOXES[:1])
    assert obstacles_changed((), BOXES) and not obstacles_changed((), ())


def test_support_under_the_target_is_cut_below_it() -> None:
    target = Box(np.array([1.0, 0.0, 0.22]), np.full(3, 0.02))
    support = Box(np.array([1.0, 0.0, 0.12]), np.array([0.12, 0.12, 0.14]))  # top 0.26
    cut, other = below((support, BOXES[1]), target)
    assert other is BOXES[1]
    assert cut.center[2] + cut.half_sizes[2] == pytest.approx(0.198)
    assert cut.center[2] - cut.half_sizes[2] == pytest.approx(-0.02)
    assert not cut.contains(target.corners()).any()
    (short,) = below((Box(np.array([1.0, 0.0, 0.22]), np.full(3, 0.05)),), target)
    assert short.center[2] - short.half_sizes[2] == pytest.approx(0.17)  # keeps its bottom
    assert short.center[2] + short.half_sizes[2] == pytest.approx(0.198)
    thin = Box(np.array([1.0, 0.0, 0.199]), np.array([0.1, 0.1, 0.001]))  # all above the cut
    assert below((thin,), target) == ()


def test_compose_matches_the_se2_product() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, d = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)

        def T(p):
            c, s = math.cos(p[2]), math.sin(p[2])
            return np.array([[c, -s, p[0]], [s, c, p[1]], [0, 0, 1.0]])

        M = T(a) @ T(d)
        x, y, yaw = compose(a, d)
        assert np.allclose(M, T(np.array([x, y, yaw])))


def test_mission_prefers_the_measured_target_near_the_expected_one() -> None:
    m = Mission(np.zeros(3), lambda o, t: None, target=np.array([1.0, 0.0, 0.2]))
    near, far = np.array([1.02, 0.0, 0.2]), np.array([1.2, 0.0, 0.2])
    assert m.best_target(near)[1] == "perception" and np.allclose(m.best_target(near)[0], near)
    assert m.best_target(far)[1] == "expected" and m.best_target(None)[1] == "expected"
    assert Mission(np.zeros(3), lambda o, t: None).best_target(None) == (None, "expected")


def test_fault_message_names_its_source() -> None:
    f = Fault("arm driver", "ArmAlarm: hard limit")
    assert str(f) == "arm driver: ArmAlarm: hard limit"


def test_support_is_its_measured_box_and_other_obstacles_keep_their_inflation() -> None:
    target = Box(np.array([1.0, 0.0, 0.22]), np.full(3, 0.02))
    measured = Box(np.array([1.0, 0.01, 0.1]), np.array([0.08, 0.08, 0.1]))  # top 0.2
    support = measured.inflated(0.05)  # as the map publishes it
    far = Box(np.array([3.0, 0.0, 0.3]), np.full(3, 0.1))
    cut, other = below((support, far.inflated(0.05)), target, measured=(far, measured))
    assert np.allclose(cut.half_sizes[:2], measured.half_sizes[:2])  # the fused estimate
    assert np.allclose(cut.center[:2], measured.center[:2])
    assert cut.center[2] + cut.half_sizes[2] == pytest.approx(0.198)  # cut below the target
    assert cut.center[2] - cut.half_sizes[2] == pytest.approx(0.0)
    assert np.allclose(other.half_sizes, far.half_sizes + 0.05)  # not the support: inflated
    low = Box(np.array([1.0, 0.0, 0.05]), np.array([0.08, 0.08, 0.05]))  # top 0.1 < the cut
    (kept,) = below((low.inflated(0.12),), target, measured=(low,))
    assert kept.center[2] + kept.half_sizes[2] == pytest.approx(0.1)  # never grown upwards
    assert np.allclose(kept.half_sizes, low.half_sizes)
    unmatched = Box(np.array([1.0, 0.0, 0.1]), np.array([0.1, 0.1, 0.1]))
    (same,) = below((unmatched,), target, measured=(measured,))  # no measured box: inflated
    assert np.allclose(same.half_sizes[:2], unmatched.half_sizes[:2])

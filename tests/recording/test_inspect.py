"""`mobile-arm inspect`: a recording read back with Rerun's reader reports what the run computed.

References: the simulation's own per-tick margins and trajectory (SimResult), the filter results
of a braking run, numpy statistics of the timings that were logged, and hand-broken files.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mobile_arm import MobileArm, Polytope, SafetyFilter
from mobile_arm.cli import main
from mobile_arm.planning.scene import random_room
from mobile_arm.recording import Recorder
from mobile_arm.recording.inspect import format_text, inspect_recording
from mobile_arm.sim.kinematic import simulate

TICKS = 150


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory):
    path = tmp_path_factory.mktemp("inspect") / "sim.rrd"
    with Recorder(path) as rec:
        result = simulate(random_room(1, ["J1", "J2"]), recorder=rec, max_ticks=TICKS)
    return path, result, inspect_recording(path)


def test_inspect_reports_the_simulations_own_margins(sim_run) -> None:
    _, result, report = sim_run
    assert report["ticks"] == result.ticks  # the run's own count, as its summary prints it
    assert report["recorded_ticks"] == result.ticks + 1  # tick k starts at trajectory[k]; and
    assert (report["first_tick"], report["last_tick"]) == (0, result.ticks)  # the last pose
    assert report["outcome"] == result.outcome and report["reason"] == result.reason
    assert report["complete"]
    assert report["duration_s"] == pytest.approx(result.time_s, abs=1e-9)
    for j, name in enumerate(result.edge_names):
        k = int(np.argmin(result.margins[:, j]))
        got = report["min_margin"][name]
        assert got["margin_m"] == result.margins[k, j]  # exactly: float64 all the way
        assert got["tick"] == k and got["time_s"] == pytest.approx(k * 0.02)  # margins of q_k
    assert report["summary"]["ticks"] == result.ticks
    assert report["consistent"] is True  # the file holds what the run says it recorded
    assert report["statuses"] and sum(report["statuses"].values()) == result.ticks


def test_inspect_positions_are_the_trajectorys_edge_points(sim_run) -> None:
    """Where the minimum happened: the recorded edge point equals FK of the run's trajectory."""
    _, result, report = sim_run
    robot = MobileArm.load()
    for name in ("J2", "base_corner_0", "camera_corner_3"):
        e = report["min_margin"][name]
        P = robot.edge_points(result.trajectory[e["tick"]])
        np.testing.assert_allclose(e["position"], P[robot.edge_names.index(name)], atol=1e-6)


def test_inspect_timing_statistics_are_the_runs(sim_run) -> None:
    """Every stage the run's summary times (IRIS per region too), with the summary's median
    and p99 exactly, and numpy's max of the very samples."""
    _, result, report = sim_run
    assert set(report["timing_ms"]) == set(result.timing_ms) == {"planner", "filter", "check",
                                                                  "iris"}
    for stage, ms in result.samples_ms.items():
        t = report["timing_ms"][stage]
        assert t["count"] == len(ms)
        assert {k: t[k] for k in ("median", "p99")} == result.timing_ms[stage]
        assert t["max"] == pytest.approx(ms.max(), rel=1e-12)


def test_inspect_cli_text_and_json(sim_run, capsys) -> None:
    path, result, report = sim_run
    assert main(["inspect", str(path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(report))
    assert main(["inspect", str(path)]) == 0
    text = capsys.readouterr().out
    assert f"ticks {result.ticks} (recorded at 0..{result.ticks})" in text
    assert f"outcome {result.outcome}" in text
    assert "smallest margin per edge point" in text and "braking events: 0" in text
    assert "planner" in text and "rerun" not in text.lower().split("recording")[0]


def braking_run(path: Path, robot: MobileArm) -> list[tuple[int, str, str]]:
    """A run whose safe set first excludes the robot (brake), then holds it (release), then
    shrinks again; returns the braking events as the run saw them: (tick, status, conflict)."""
    f = SafetyFilter(robot)
    small = Polytope.from_box([2.0, 2.0, 0.0], [3.0, 3.0, 1.0])  # the robot is outside
    big = Polytope.from_box([-0.5, -0.5, -0.02], [0.9, 0.5, 0.6])
    q, events, braking = robot.neutral(), [], None
    with Recorder(path) as rec:
        for k in range(40):
            box = small if (5 <= k < 12 or k >= 30) else big
            u_p = 0.5 * robot.velocity_limit * np.sin(0.3 * k + np.arange(robot.nv))
            res = f.filter(q, u_p, box)
            rec.set_time(k, 0.02 * k)
            rec.log_robot(robot, q, res.margins)
            rec.log_filter(robot, u_p, res, 0.1)
            state = (res.status.name, str(res.conflict)) if res.braking else None
            if state is not None and state != braking:
                events.append((k, *state))
            braking = state
            q = q + res.u * f.dt
        rec.log_outcome("infeasible", "braked", {})
    return events


def test_inspect_reports_every_braking_event_with_its_conflict(tmp_path: Path,
                                                               robot: MobileArm) -> None:
    path = tmp_path / "brakes.rrd"
    events = braking_run(path, robot)
    report = inspect_recording(path)
    got = [(e["tick"], e["status"], e["conflict"]) for e in report["braking_events"]]
    assert got == events and len(events) == 2
    lasted = [e["ticks"] for e in report["braking_events"]]
    assert lasted == [7, None]  # released after 7 ticks; the second lasts until the end
    assert report["statuses"]["BRAKE_OUTSIDE"] == 7 + 10
    assert report["outcome"] == "infeasible" and report["log_levels"]["WARN"] == 3
    assert report["consistent"] is True
    text = format_text(report)
    assert "braking events: 2" in text and events[0][2] in text and "until the end" in text


def test_inspect_a_check_run(tmp_path: Path, capsys) -> None:
    path = tmp_path / "check.rrd"
    assert main(["check", "--steps", "60", "--record", str(path)]) == 0
    printed = capsys.readouterr().out
    report = inspect_recording(path)
    assert report["ticks"] == 60 and report["braking_events"] == []
    worst = min(e["margin_m"] for e in report["min_margin"].values())
    assert worst > 0
    assert f"{worst * 1000:.0f}" in printed or "smallest edge-point margin" in printed


# -- bad input ----------------------------------------------------------------------------------
def test_bad_recordings_are_one_line_errors(tmp_path: Path, capsys, sim_run) -> None:
    path = sim_run[0]
    truncated = tmp_path / "cut.rrd"
    truncated.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    empty = tmp_path / "empty.rrd"
    empty.write_bytes(b"")
    garbage = tmp_path / "garbage.rrd"
    garbage.write_bytes(b"RRF2" + bytes(range(256)) * 10)
    for bad, message in ((tmp_path / "missing.rrd", "does not exist"),
                         (tmp_path, "not a file"),
                         (empty, "is not a Rerun recording this Rerun"),
                         (garbage, "is not a Rerun recording this Rerun")):
        assert main(["inspect", str(bad)]) == 1
        err = capsys.readouterr().err.strip()
        assert err.startswith("mobile-arm inspect: error:") and message in err, err
        assert len(err.splitlines()) == 1
        assert "Failed to" not in err and "RRD file" not in err  # our words, not Rerun's
    # a run cut short (no footer) is still read as far as it goes, and says so
    assert main(["inspect", str(truncated), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert not report["complete"] and 0 < report["ticks"] < TICKS + 1
    assert report["outcome"] is None  # the summary comes last: it was cut off


def test_a_recording_without_ticks(tmp_path: Path) -> None:
    path = tmp_path / "static.rrd"
    with Recorder(path) as rec:
        rec.log_workspace(np.zeros((3, 3)))
    report = inspect_recording(path)
    assert report["ticks"] == 0 and report["outcome"] is None and report["min_margin"] == {}
    assert "ticks 0" in format_text(report)


def test_inspect_runs_headless_in_a_fresh_process(sim_run) -> None:
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(Path(__file__).parents[2])}  # no DISPLAY
    done = subprocess.run([sys.executable, "-m", "mobile_arm.cli", "inspect", str(sim_run[0])],
                          capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert "smallest margin per edge point" in done.stdout


def test_the_simulations_commands_and_obstacles_read_back(sim_run) -> None:
    """u_safe is what moved the trajectory (Δq / dt on the model's joints), the obstacle boxes
    are the scene's, and ``rerun rrd verify`` accepts the file."""
    import rerun as rr
    import rerun_cli

    path, result, _ = sim_run
    scene = result.scene
    idx = scene.model_indices(scene.robot())
    u_safe: dict[int, list] = {}
    boxes = []
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        b = chunk.to_record_batch()
        if str(chunk.entity_path) == "/control/u_safe":
            u_safe.update(zip(b.column("tick").to_pylist(),
                              b.column("Scalars:scalars").to_pylist(), strict=True))
        if str(chunk.entity_path) == "/world/obstacles" and "Boxes3D:centers" in b.schema.names:
            boxes.append(b)
    dq = np.diff(result.trajectory[:, idx], axis=0) / 0.02
    assert sorted(u_safe) == list(range(result.ticks))  # tick k: the command from q_k to q_k+1
    np.testing.assert_allclose([u_safe[k] for k in range(result.ticks)], dq, atol=1e-9)
    centers = boxes[0].column("Boxes3D:centers").to_pylist()[0]
    half = boxes[0].column("Boxes3D:half_sizes").to_pylist()[0]
    np.testing.assert_allclose(centers, [o.center for o in scene.obstacles], atol=1e-6)
    np.testing.assert_allclose(half, [o.half_sizes for o in scene.obstacles], atol=1e-6)
    rerun = str(Path(rerun_cli.__file__).with_name("rerun"))
    done = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_nan_margins_foreign_entities_and_stray_events(tmp_path: Path) -> None:
    """NaN margins are skipped (an all-NaN point is left out), entities inspect does not know are
    ignored, a release without a brake is no event."""
    import rerun as rr

    path = tmp_path / "odd.rrd"
    s = rr.RecordingStream("odd")
    s.save(str(path))
    for k, m in enumerate([0.3, np.nan, 0.1, 0.2]):
        s.set_time("tick", sequence=k)
        s.set_time("time", duration=0.5 * k)
        s.log("control/margin/a", rr.Scalars(m))
        s.log("control/margin/b", rr.Scalars(np.nan))
        s.log("something/else", rr.Points3D([[k, 0, 0]]))
        s.log("timing/x_ms", rr.Scalars(float(k)))
    s.log("log", rr.TextLog("released", level="INFO"), rr.AnyValues(event="release"))
    s.flush()
    s.disconnect()
    report = inspect_recording(path)
    assert report["min_margin"] == {"a": {"margin_m": 0.1, "tick": 2, "time_s": 1.0,
                                          "position": None}}
    assert report["braking_events"] == [] and report["ticks"] == 4
    assert report["duration_s"] == pytest.approx(1.5)
    assert report["timing_ms"]["x"]["max"] == 3.0 and report["timing_ms"]["x"]["count"] == 4
    format_text(report)  # renders without the optional parts


def test_a_merged_file_reads_its_first_recording(tmp_path: Path, robot: MobileArm) -> None:
    import rerun_cli

    first, second, merged = tmp_path / "a.rrd", tmp_path / "b.rrd", tmp_path / "ab.rrd"
    braking_run(first, robot)
    with Recorder(second) as rec:
        rec.set_time(0, 0.0)
        rec.log_text("another run")
    rerun = str(Path(rerun_cli.__file__).with_name("rerun"))
    subprocess.run([rerun, "rrd", "merge", str(first), str(second), "-o", str(merged)],
                   capture_output=True, timeout=120, check=True)
    report = inspect_recording(merged)
    assert report["recordings"] == 2 and "the first of 2 recordings" in format_text(report)
    assert report["ticks"] in (40, 1)  # one of the two, not a mix
    assert report == {**inspect_recording(first if report["ticks"] == 40 else second),
                      "path": str(merged), "recordings": 2}


def test_data_lost_on_the_way_is_a_mismatch(tmp_path: Path, robot: MobileArm, monkeypatch) -> None:
    """Per-tick batches that never reach the file (here: every other one dropped) leave the
    data short of what the summary says was recorded: inspect says so."""
    import rerun as rr

    send, calls = rr.send_record_batch, []

    def lossy(batch, **kwargs):
        calls.append(1)
        if len(calls) % 2:
            send(batch, **kwargs)

    monkeypatch.setattr(rr, "send_record_batch", lossy)
    path = tmp_path / "lossy.rrd"
    braking_run(path, robot)
    report = inspect_recording(path)
    assert report["consistent"] is False
    assert "MISMATCH" in format_text(report)


def test_inspect_prints_the_demos_own_summary(tmp_path: Path, capsys) -> None:
    """`mobile-arm demo` and `mobile-arm inspect demo.rrd` print the same tick count and the
    same median and p99 for every stage the demo times: navigation (planner, filter, check,
    IRIS per region) and grasp (grasp_filter, grasp_check) apart, as the demo prints them."""
    path = tmp_path / "demo.rrd"
    assert main(["demo", "--record", str(path)]) == 0
    demo = capsys.readouterr().out
    assert main(["inspect", str(path)]) == 0
    shown = capsys.readouterr().out

    def stages(text: str, pattern: str) -> dict[str, tuple[str, str]]:
        return {m[1]: (m[2], m[3]) for m in re.finditer(pattern, text, re.M)}

    printed = stages(demo, r"^  (\w+) \(per (?:tick|region)\)\s+([\d.]+)\s+([\d.]+)$")
    read = stages(shown, r"^    (\w+)\s+([\d.]+)\s+([\d.]+)\s+[\d.]+\s+\d+$")
    assert set(printed) == {"planner", "filter", "check", "iris", "grasp_filter", "grasp_check"}
    assert read == printed
    ticks = int(re.search(r"^  ticks\s+(\d+)$", demo, re.M)[1])
    assert f"ticks {ticks} (recorded at 0..{ticks})" in shown

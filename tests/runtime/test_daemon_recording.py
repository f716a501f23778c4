"""The run's Rerun recording, read back: the robot and filter per tick, the camera frames and
stage times, every state transition and the safe stop's reason in the `log` entity."""

from __future__ import annotations

import time

from mobile_arm.exit_codes import ExitCode
from mobile_arm.recording import Recorder
from mobile_arm.runtime.daemon import STAGES
from tests.reference.daemon import rig_factory  # noqa: F401  (fixture)
from tests.reference.rerun import texts


def test_fault_reason_and_transitions_are_in_the_recording(rig_factory, tmp_path) -> None:
    path = tmp_path / "run.rrd"
    rec = Recorder(path)
    holder = []

    def hook(tick: int) -> None:
        if tick == 15:
            holder[0].world.arm.trigger_alarm()
            time.sleep(0.05)

    rig = rig_factory(hook=hook, recorder=rec)
    holder.append(rig)
    assert rig.daemon.run() == ExitCode.FAULT
    rec.close()
    paths, logged = texts(path)
    paths = {f"/{p.strip('/')}" for p in paths}
    assert {"/world/robot/edge_points", "/control/u_safe"} <= paths
    # The camera at its recording rate, with its images, and the loop's stage times.
    assert {"/world/camera", "/world/camera/rgb", "/world/camera/depth",
            "/world/camera/mask"} <= paths, sorted(paths)
    # every stage the run's summary gives (it had no `record`), and the camera's
    assert {f"/timing/{s}_ms" for s in (*STAGES, "perception")} <= paths, sorted(paths)
    joined = "\n".join(logged)
    assert '"to": "navigate"' in joined and '"to": "fault"' in joined, joined[-2000:]
    assert "safe_stop" in joined and "ArmAlarm" in joined

"""The recorder's per-tick cost stays bounded when a control loop meets a new model (issue 18,
second review: a run's first tick with a reduced model spent 65-128 ms in the record stage
building the URDF and its Rerun shapes). Counted, not timed: the URDF is parsed once per
configuration, and a reduced model sends only the geometry the full one did not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mobile_arm.model.robot import MobileArm
from mobile_arm.recording import Recorder, rerun_log


def test_a_new_model_in_the_loop_neither_parses_the_urdf_nor_resends_shared_shapes(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    robot = MobileArm.load()
    reduced = robot.reduced(["J1", "J2", "J3"], robot.neutral())
    parsed, sent = [], []
    build = pin.buildModelFromXML
    monkeypatch.setattr(pin, "buildModelFromXML", lambda xml: parsed.append(1) or build(xml))
    with Recorder(tmp_path / "r.rrd") as rec:
        rec.set_time(0, 0.0)
        rec.log_robot(robot, robot.neutral())  # before the loop: the full model
        log = rec.stream.log
        monkeypatch.setattr(rec.stream, "log", lambda path, *a, **k: sent.append(path)
                            or log(path, *a, **k))
        parsed_before = len(parsed)
        rec.set_time(1, 0.02)
        rec.log_robot(reduced, reduced.neutral(), np.ones(len(reduced.edge_names)))
    assert len(parsed) == parsed_before  # the URDF of this configuration was parsed before
    def paths(arm: MobileArm) -> set[str]:
        return {f"world/robot/model/{arm.model.names[j]}/geometry_{i}"
                for i, ((j, _), _) in enumerate(rerun_log._collision_shapes(arm))}

    new = paths(reduced) - paths(robot)
    assert new and sorted(p for p in sent if p.startswith("world/robot/model/")) == sorted(
        [*new, *new])  # each new one's transform and shape; the shared ones not again

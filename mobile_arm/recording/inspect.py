"""Read a run's recording back with Rerun's own reader and summarise it for a person or a script.

`inspect_recording(path)` gives a JSON-ready dict: ticks (the run's own count, from its summary;
without one, the ticks the file holds) and duration, the outcome and reason (``run/summary``),
whether the run was interrupted and the file complete (has its footer, and the run was not
interrupted) and holds what the summary says was recorded (``consistent``), the smallest
margin of each edge point with the tick, time and position where it happened, every braking
event with its conflict (``log``), the filter statuses, per-stage timing statistics
(``timing/<stage>_ms``) and the count of log entries per level.
`format_text` renders it for a terminal. Nothing here needs a display.
"""

from __future__ import annotations

import json
import math
import warnings
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mobile_arm.text import plural

MARGIN_PREFIX = "/control/margin/"
TIMING_PREFIX = "/timing/"
#: Image data inspect never reads: left in the file, so memory stays small for long runs.
IMAGE_COMPONENTS = ("EncodedImage:blob", "DepthImage:buffer", "SegmentationImage:buffer")
INTERRUPTED = "interrupted"  # the outcome of a run a stop signal ended (`cli.common.recording`)


@dataclass
class _Series:
    """Rows of one per-tick entity, chunk by chunk: ticks, times (s) and the values (a float per
    row for Scalars, the Arrow column otherwise)."""

    ticks: list[np.ndarray] = field(default_factory=list)
    times: list[np.ndarray] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def scalars(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ticks, times, values, in tick order."""
        ticks, times = np.concatenate(self.ticks), np.concatenate(self.times)
        values = np.concatenate(self.values)
        order = np.argsort(ticks, kind="stable")
        return ticks[order], times[order], values[order]

    def row(self, tick: int) -> Any:
        """The value logged at `tick` (None if none)."""
        for ticks, column in zip(self.ticks, self.values, strict=True):
            hit = np.flatnonzero(ticks == tick)
            if len(hit):
                return column[int(hit[-1])].as_py()
        return None


@dataclass
class _Recording:
    """What `inspect_recording` reads: per-tick series by entity, log rows, static values."""

    series: dict[str, _Series] = field(default_factory=dict)
    log: list[dict[str, Any]] = field(default_factory=list)
    static: dict[str, dict[str, Any]] = field(default_factory=dict)
    ticks: list[np.ndarray] = field(default_factory=list)
    time_range: tuple[float, float] = (math.inf, -math.inf)
    complete: bool = True  # False: the file has no footer (a run cut short, or a live capture)
    recordings: int = 1  # recordings in the file (merged files): the first one is read


def read_recording(path: str | Path) -> _Recording:
    """Every chunk of the ``.rrd`` file, by entity; raises OSError if it cannot be read."""
    import rerun as rr

    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"recording {p} does not exist")
    if not p.is_file():
        raise OSError(f"recording {p} is not a file (expected a .rrd file)")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            reader = rr.chunk.RrdReader(str(p))
            stores = reader.recordings()
            out = _Recording(recordings=len(stores))
            stream = reader.stream(store=stores[0] if stores else None)
            for chunk in stream.drop(components=list(IMAGE_COMPONENTS)):  # one at a time
                _add_chunk(out, str(chunk.entity_path), chunk.to_record_batch(), chunk.is_static)
    except (RuntimeError, ValueError, IndexError):
        raise OSError(f"{p} is not a Rerun recording this Rerun ({rr.__version__}) can read: "
                      "not an .rrd file, cut short before its first data, or written by an "
                      "incompatible Rerun version") from None
    out.complete = not any("footer" in str(w.message) for w in caught)
    return out


def _add_chunk(out: _Recording, entity: str, batch: Any, static: bool) -> None:
    names = batch.schema.names
    if static:
        row = {n: batch.column(n).to_pylist()[-1] for n in names if n != "rerun.controls.RowId"}
        out.static.setdefault(entity, {}).update(row)
        return
    if "tick" not in names:
        return
    ticks = batch.column("tick").to_numpy(zero_copy_only=False)
    times = (batch.column("time").cast("int64").to_numpy(zero_copy_only=False) / 1e9
             if "time" in names else np.full(len(ticks), np.nan))
    out.ticks.append(ticks)
    if np.any(np.isfinite(times)):
        lo, hi = out.time_range
        out.time_range = (min(lo, float(np.nanmin(times))), max(hi, float(np.nanmax(times))))
    if entity == "/log":
        cols = {n: batch.column(n).to_pylist() for n in names
                if n.startswith("TextLog:") or n in ("event", "status", "conflict")}
        for i, (tick, time) in enumerate(zip(ticks, times, strict=True)):
            row = {k: (v[i][0] if v[i] else None) for k, v in cols.items()}
            out.log.append({"tick": int(tick), "time_s": float(time), **row})
        return
    component = _value_component(entity, names)
    if component is None:
        return
    s = out.series.setdefault(entity, _Series())
    s.ticks.append(ticks)
    s.times.append(times)
    column = batch.column(component)
    s.values.append(_first_values(column) if component == "Scalars:scalars" else column)


def _first_values(column: Any) -> np.ndarray:
    """The first value of each row of a list<double> column (NaN for an empty row)."""
    import pyarrow.compute as pc

    lengths = pc.list_value_length(column).to_numpy(zero_copy_only=False)
    if np.all(lengths == 1):
        return column.flatten().to_numpy(zero_copy_only=False).astype(float)
    return np.array([v[0] if v else np.nan for v in column.to_pylist()], dtype=float)


def _value_component(entity: str, names: list[str]) -> str | None:
    """The column inspect reads for an entity (None: not needed)."""
    if entity.startswith((MARGIN_PREFIX, TIMING_PREFIX)) or entity == "/control/status":
        return "Scalars:scalars" if "Scalars:scalars" in names else None
    if entity == "/world/robot/edge_points" and "Points3D:positions" in names:
        return "Points3D:positions"
    return None


def inspect_recording(path: str | Path) -> dict[str, Any]:
    """The summary of a recording (see the module docstring for its keys)."""
    rec = read_recording(path)
    summary = _run_summary(rec)
    ticks = np.unique(np.concatenate(rec.ticks)) if rec.ticks else np.zeros(0, dtype=int)
    lo, hi = rec.time_range
    margins, events = _min_margins(rec), _braking_events(rec)
    ran = summary.get("ticks")
    interrupted = summary.get("outcome") == INTERRUPTED
    return {
        "path": str(path),
        "complete": rec.complete and not interrupted,
        "interrupted": interrupted,
        "recordings": rec.recordings,
        "ticks": ran if isinstance(ran, int) and not isinstance(ran, bool) else len(ticks),
        "recorded_ticks": len(ticks),
        "first_tick": int(ticks[0]) if len(ticks) else None,
        "last_tick": int(ticks[-1]) if len(ticks) else None,
        "duration_s": hi - lo if hi >= lo else 0.0,
        "outcome": summary.get("outcome"),
        "reason": summary.get("reason"),
        "summary": summary,
        "min_margin": margins,
        "braking_events": events,
        "consistent": _consistent(summary, margins, events),
        "statuses": _statuses(rec),
        "timing_ms": _timing(rec),
        "log_levels": dict(Counter(r.get("TextLog:level") or "INFO" for r in rec.log)),
        "errors": [r["TextLog:text"] for r in rec.log
                   if r.get("TextLog:level") in ("ERROR", "CRITICAL")],
    }


def _run_summary(rec: _Recording) -> dict[str, Any]:
    text = rec.static.get("/run/summary", {}).get("TextDocument:text")
    if not text:
        return {}
    try:
        value = json.loads(text[0] if isinstance(text, list) else text)
    except json.JSONDecodeError:
        return {}
    return value if isinstance(value, dict) else {}


def _min_margins(rec: _Recording) -> dict[str, dict[str, Any]]:
    """Per edge point: the smallest margin (m), its tick, time (s) and position (m) if logged."""
    names = rec.static.get("/world/robot", {}).get("edge_names") or []
    positions = rec.series.get("/world/robot/edge_points")
    out = {}
    for entity, s in sorted(rec.series.items()):
        if not entity.startswith(MARGIN_PREFIX):
            continue
        point = entity[len(MARGIN_PREFIX):]
        ticks, times, m = s.scalars()
        if not np.any(np.isfinite(m)):
            continue
        i = int(np.nanargmin(m))
        entry: dict[str, Any] = {"margin_m": float(m[i]), "tick": int(ticks[i]),
                                 "time_s": float(times[i]), "position": None}
        P = positions.row(int(ticks[i])) if positions is not None else None
        if P is not None and point in names and names.index(point) < len(P):
            entry["position"] = [float(x) for x in P[names.index(point)]]
        out[point] = entry
    return out


def _consistent(summary: dict[str, Any], margins: dict[str, dict[str, Any]],
                events: list[dict[str, Any]]) -> bool | None:
    """Whether the per-tick data holds what the run's summary says it logged (``recorded``:
    each point's smallest margin and its tick, the braking events); None without one."""
    recorded = summary.get("recorded")
    if not isinstance(recorded, dict):
        return None
    found = {p: {"margin_m": e["margin_m"], "tick": e["tick"]} for p, e in margins.items()}
    braked = [{k: e[k] for k in ("tick", "status", "conflict")} for e in events]
    return recorded.get("min_margin") == found and recorded.get("braking_events") == braked


def _braking_events(rec: _Recording) -> list[dict[str, Any]]:
    """Each braking event: tick, time, status, conflict and how many ticks it lasted."""
    events: list[dict[str, Any]] = []
    for row in sorted(rec.log, key=lambda r: (r["tick"], r["time_s"])):
        if row.get("event") == "brake":
            events.append({"tick": row["tick"], "time_s": row["time_s"],
                           "status": row.get("status"), "conflict": row.get("conflict"),
                           "ticks": None})
        elif row.get("event") == "release" and events and events[-1]["ticks"] is None:
            events[-1]["ticks"] = row["tick"] - events[-1]["tick"]
    return events


def _statuses(rec: _Recording) -> dict[str, int]:
    """Ticks per filter status (from ``control/status``)."""
    from mobile_arm.recording.rerun_log import STATUS_CODES

    s = rec.series.get("/control/status")
    if s is None:
        return {}
    names = {code: name for name, code in STATUS_CODES.items()}
    codes = s.scalars()[2]
    counts = Counter(names.get(int(c), str(c)) for c in codes[np.isfinite(codes)])
    return dict(counts)


def _timing(rec: _Recording) -> dict[str, dict[str, Any]]:
    """Per stage: count, median and p99 (`mobile_arm.stats.median_p99`, as the run's summary
    gives them), max and mean (ms)."""
    from mobile_arm.stats import median_p99

    out = {}
    for entity, s in sorted(rec.series.items()):
        if not entity.startswith(TIMING_PREFIX):
            continue
        stage = entity[len(TIMING_PREFIX):].removesuffix("_ms")
        ms = s.scalars()[2]
        ms = ms[np.isfinite(ms)]
        if len(ms):
            out[stage] = {"count": len(ms), **median_p99(ms), "max": float(ms.max()),
                          "mean": float(ms.mean())}
    return out


def format_text(report: dict[str, Any]) -> str:
    """The report as lines for a terminal."""
    cut = ("interrupted: the run did not finish" if report.get("interrupted")
           else "no footer: cut short or captured live")
    lines = [f"recording {report['path']}" + ("" if report["complete"] else f" ({cut})")
             + ("" if report["recordings"] <= 1
                else f" (the first of {report['recordings']} recordings)"),
             f"  ticks {report['ticks']} (recorded at {report['first_tick']}.."
             f"{report['last_tick']}), duration {report['duration_s']:.3f} s"]
    outcome = report["outcome"] or "(none recorded)"
    lines.append(f"  outcome {outcome}" + (f": {report['reason']}" if report["reason"] else ""))
    if report["consistent"] is not None:
        lines.append("  the data holds what the run's summary says it recorded" if
                     report["consistent"] else
                     "  MISMATCH: the data does not hold what the run's summary says it recorded "
                     "(data lost on the way?)")
    if report["statuses"]:
        lines.append("  filter statuses " + ", ".join(f"{k} {v}"
                                                      for k, v in report["statuses"].items()))
    if report["min_margin"]:
        lines.append("  smallest margin per edge point:")
        worst = sorted(report["min_margin"].items(), key=lambda kv: kv[1]["margin_m"])
        for point, e in worst:
            where = "" if e["position"] is None else " at ({:+.3f}, {:+.3f}, {:+.3f}) m".format(
                *e["position"])
            lines.append(f"    {point:<16} {e['margin_m'] * 1000:9.3f} mm  tick {e['tick']} "
                         f"(t = {e['time_s']:.3f} s){where}")
    events = report["braking_events"]
    lines.append(f"  braking events: {len(events)}")
    for e in events:
        lasted = "until the end" if e["ticks"] is None else plural(e["ticks"], "tick")
        lines.append(f"    tick {e['tick']} (t = {e['time_s']:.3f} s) {e['status']}, {lasted}: "
                     f"{e['conflict']}")
    if report["timing_ms"]:
        lines.append("  timing (ms)          median       p99       max   count")
        for stage, t in report["timing_ms"].items():
            lines.append(f"    {stage:<16} {t['median']:9.3f} {t['p99']:9.3f} {t['max']:9.3f} "
                         f"{t['count']:7d}")
    levels = ", ".join(f"{k} {v}" for k, v in sorted(report["log_levels"].items()))
    lines.append(f"  log entries: {levels or 'none'}")
    lines.extend(f"    ERROR {msg}" for msg in report["errors"])
    return "\n".join(lines)


__all__ = ["format_text", "inspect_recording", "read_recording"]

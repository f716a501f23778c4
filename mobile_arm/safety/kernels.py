"""The safety filter's per-tick kernels (and IRIS's inscribed-ellipsoid Newton loop, `mvie`),
chosen at import: the C extension `_kernels` when it
was built (it is optional: without a C compiler the package installs without it), else its numpy
fallback `_numpy_kernels` (same signatures, checks and rules; values may differ in the last
bits of a sum).

``MOBILE_ARM_KERNELS=numpy`` forces the fallback, ``=c`` requires the C kernels (ImportError if
they were not built); unset or ``auto``: C if built. `IMPLEMENTATION` names the kernels in use
("C" or "numpy"); `use` switches them (benchmarks and tests that compare the two). Callers
call ``kernels.<name>(...)`` so that the switch reaches them.
"""

from __future__ import annotations

import importlib
import os
from types import ModuleType
from typing import TYPE_CHECKING

ENV = "MOBILE_ARM_KERNELS"
IMPLEMENTATIONS = ("C", "numpy")
_CHOICES = {"": None, "auto": None, "c": "C", "numpy": "numpy"}

if TYPE_CHECKING:  # bound by `use` below; typed by the fallback's signatures (= _kernels.pyi)
    from mobile_arm.safety._numpy_kernels import (
        QP2,
        barriers,
        bounds,
        candidates,
        edge_points,
        inputs_ok,
        mvie,
        polytope_rows,
        stack,
        violation,
    )
IMPLEMENTATION = ""
#: `QP2.run`'s codes (the same in both implementations).
NOMINAL, FILTERED, OUTSIDE, JOINT, ROW, CALLER_QP, BAD_INPUT = range(7)


def module(name: str) -> ModuleType:
    """The kernel module of implementation `name` ("C" or "numpy"); ImportError for C kernels
    that were not built."""
    if name not in IMPLEMENTATIONS:
        raise ValueError(f"kernels {name!r}: expected one of {list(IMPLEMENTATIONS)}")
    if name == "numpy":
        return importlib.import_module("mobile_arm.safety._numpy_kernels")
    try:
        return importlib.import_module("mobile_arm.safety._kernels")
    except ImportError as e:
        raise ImportError(f"the C kernels (mobile_arm/safety/_kernels.c) are not built: {e}; "
                          "install with a C compiler, or use the numpy kernels") from e


def available() -> tuple[str, ...]:
    """The implementations that import here, C first."""
    names = []
    for name in IMPLEMENTATIONS:
        try:
            module(name)
        except ImportError:
            continue
        names.append(name)
    return tuple(names)


def use(name: str) -> None:
    """Route every kernel call through implementation `name` ("C" or "numpy"), from the next
    call on (for benchmarks and tests; not while a filter runs in another thread)."""
    global barriers, polytope_rows, candidates, stack, violation, bounds, inputs_ok, mvie, QP2
    global edge_points, IMPLEMENTATION
    impl = module(name)
    edge_points = impl.edge_points
    barriers, polytope_rows, candidates = impl.barriers, impl.polytope_rows, impl.candidates
    stack, violation, bounds, inputs_ok = impl.stack, impl.violation, impl.bounds, impl.inputs_ok
    mvie, QP2 = impl.mvie, impl.QP2  # type: ignore[misc]  # a class, rebound
    IMPLEMENTATION = name


def requested(value: str | None = None) -> str:
    """The implementation `MOBILE_ARM_KERNELS` (or `value`) asks for, resolved: C if built
    when it is unset or "auto"."""
    text = (os.environ.get(ENV, "") if value is None else value).strip().lower()
    if text not in _CHOICES:
        raise ValueError(f"{ENV}={text!r}: expected 'c', 'numpy' or 'auto'")
    choice = _CHOICES[text]
    if choice is None:
        try:
            module("C")
        except ImportError:
            return "numpy"
        return "C"
    return choice


use(requested())

__all__ = [
    "BAD_INPUT", "CALLER_QP", "ENV", "FILTERED", "IMPLEMENTATION", "IMPLEMENTATIONS", "JOINT",
    "NOMINAL", "OUTSIDE", "QP2", "ROW", "available", "barriers", "bounds",
    "candidates", "edge_points", "inputs_ok", "module", "mvie", "polytope_rows", "requested",
    "stack", "use", "violation",
]

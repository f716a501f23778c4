"""Words in messages: a count with its noun in the right number ("1 obstacle", "2 obstacles")."""

from __future__ import annotations


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """`n` and `noun`, or `nouns` (default `noun` + "s") unless n is 1: ``plural(1, "region")``
    is "1 region", ``plural(3, "box", "boxes")`` "3 boxes"."""
    return f"{n} {noun if n == 1 else nouns or noun + 's'}"


__all__ = ["plural"]

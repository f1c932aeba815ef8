"""Claim registry: a claim is a function over result files returning a :class:`ClaimResult`.

A leaf module: the ledger (``ledger.py``) registers the thesis's claims into ``REGISTRY`` and
evaluates them; nothing here imports it back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

Verdict = Literal["reproduced", "not reproduced", "inconclusive", "not measured yet"]


@dataclass(frozen=True)
class ClaimResult:
    verdict: Verdict
    effect: float | None = None  # > 0 means the thesis's direction
    interval: tuple[float, float] | None = None  # 95 % bootstrap interval of the effect
    detail: str = ""
    files: tuple[str, ...] = ()  # result files read (or that would be read)


@dataclass(frozen=True)
class Claim:
    id: str
    chapter: str
    statement: str
    evaluate: Callable[[Path], ClaimResult] = field(repr=False)


REGISTRY: dict[str, Claim] = {}


def claim(id: str, chapter: str, statement: str):
    """Register ``fn(results_root) -> ClaimResult`` as the test of one thesis claim."""

    def register(fn: Callable[[Path], ClaimResult]) -> Callable[[Path], ClaimResult]:
        if id in REGISTRY:
            raise ValueError(f"claim {id} registered twice")
        REGISTRY[id] = Claim(id, chapter, statement, fn)
        return fn

    return register

"""Claim registry: a claim is a function over result files returning a :class:`ClaimResult`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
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


def evaluate_all(results_root: str | Path = "results") -> dict[str, dict]:
    """Every registered claim's result, as JSON-ready dicts keyed by claim id."""
    from depthcast.claims import ledger  # noqa: F401  (registers the thesis's claims)

    root = Path(results_root)
    out = {}
    for cid in sorted(REGISTRY, key=_claim_order):
        c = REGISTRY[cid]
        res = c.evaluate(root)
        out[cid] = {"chapter": c.chapter, "statement": c.statement, **asdict(res)}
    return out


def _claim_order(cid: str) -> tuple[int, int]:
    major, minor = cid.removeprefix("C").split(".")
    return int(major), int(minor)

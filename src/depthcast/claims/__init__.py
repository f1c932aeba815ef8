"""The claims ledger (DESIGN §7): each thesis claim tested on measured result files."""

from depthcast.claims.registry import REGISTRY, Claim, ClaimResult, evaluate_all

__all__ = ["REGISTRY", "Claim", "ClaimResult", "evaluate_all"]

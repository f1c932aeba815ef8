"""The claims ledger (DESIGN §7): each thesis claim tested on measured result files.

Importing the package registers every claim (``ledger``) into ``REGISTRY``.
"""

from depthcast.claims.ledger import evaluate_all
from depthcast.claims.registry import REGISTRY, Claim, ClaimResult

__all__ = ["REGISTRY", "Claim", "ClaimResult", "evaluate_all"]

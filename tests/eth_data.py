"""Where the tests find the ETH/UCY sequences; the tests that need them skip when none has them."""

from __future__ import annotations

import os
from pathlib import Path

# BT_COMPANION_ETH_DIR, else beside the project (../shared), else the workplace's shared folder
_CANDIDATES = [Path(p) for p in (os.environ.get("BT_COMPANION_ETH_DIR"),) if p] + [
    Path(__file__).resolve().parents[2] / "shared" / "datasets" / "eth_ewap",
    Path("/work/shared/datasets/eth_ewap"),
]
DATA = next((c for c in _CANDIDATES if (c / "seq_eth" / "obsmat.txt").exists()), _CANDIDATES[0])

"""Controller base class."""
from __future__ import annotations

import torch

from ..sim.block import Block


class Controller(Block):
    """A block that writes the command ``u`` (``(B, m)``) and, for tracking controllers, the error ``e``.

    :meth:`measurement` returns what the controller may use as the state: the observer's
    estimate ``xhat`` when the loop has an observer, the plant state ``x`` otherwise.
    """

    def measurement(self, sig) -> torch.Tensor:
        return sig["xhat"] if "xhat" in sig else sig["x"]

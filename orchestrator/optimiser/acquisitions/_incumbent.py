"""The EI incumbent: bayesopt's noisy one, the best *posterior mean* at the observed settings.

Not the best raw observation, so one lucky noisy reading does not stall the search.
"""

from __future__ import annotations

import torch
from torch import Tensor

from orchestrator.optimiser.predictive import CachedPosterior

# The incumbent is sought among this many best-observed settings: the best posterior mean
# sits at (or next to) a high observation, and predicting at all n inputs costs an n x n solve.
INCUMBENT_CANDIDATES = 64


def incumbent(model: CachedPosterior) -> Tensor:
    """Best posterior mean at the observed settings (outcome units; a 0-d tensor)."""
    import gpytorch

    x = model.train_inputs[0]
    y = model.train_targets  # standardised, same order as x
    if x.shape[-2] > INCUMBENT_CANDIDATES:
        x = x[torch.topk(y, INCUMBENT_CANDIDATES).indices]
    # Only the mean is needed: skipping the variances avoids another solve.
    with torch.no_grad(), gpytorch.settings.skip_posterior_variances(True):
        return model.posterior(x).mean.max()

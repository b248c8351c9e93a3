"""The network: one bidirectional LSTM layer, then two fully connected layers (the paper's).

Sequence to sequence: normalised pressures (T, 3) in, normalised shape coordinates (T, k)
out. Long recordings are cut into overlapping windows of the training length and run as one
batch; each output step is taken from the window whose centre is nearest, so every step
sees the same amount of context in both directions as during training, and 10,000 steps cost
one pass of ``window`` recurrent steps instead of 10,000.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn


@dataclass(frozen=True)
class Architecture:
    """Sizes that rebuild the exact network from a checkpoint."""

    n_inputs: int = 3
    hidden_size: int = 32
    fc_size: int = 32
    n_outputs: int = 2

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"architecture field {name!r} must be an int >= 1, got {value!r}")

    def to_dict(self) -> dict[str, int]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Architecture:
        try:
            return cls(**{k: data[k] for k in ("n_inputs", "hidden_size", "fc_size", "n_outputs")})
        except KeyError as exc:
            raise ValueError(f"architecture lacks field {exc}") from exc


class ShapeLSTM(nn.Module):
    """Bidirectional LSTM -> fully connected -> tanh -> fully connected."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        self.lstm = nn.LSTM(arch.n_inputs, arch.hidden_size, batch_first=True, bidirectional=True)
        self.fc1 = nn.Linear(2 * arch.hidden_size, arch.fc_size)
        self.fc2 = nn.Linear(arch.fc_size, arch.n_outputs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, _ = self.lstm(x)
        return self.fc2(torch.tanh(self.fc1(h)))


def state_to_numpy(model: ShapeLSTM) -> dict[str, NDArray[np.float32]]:
    """Parameters as plain float32 arrays (what the checkpoint stores)."""
    return {k: v.detach().cpu().numpy().astype(np.float32) for k, v in model.state_dict().items()}


def build_model(arch: Architecture, tensors: dict[str, NDArray[np.float32]]) -> ShapeLSTM:
    """Rebuild the network and load its weights; missing, extra or misshaped tensors refused."""
    model = ShapeLSTM(arch)
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    if set(expected) != set(got):
        missing = sorted(set(expected) - set(got))
        extra = sorted(set(got) - set(expected))
        raise ValueError(
            f"checkpoint tensors do not match the architecture: missing {missing}, "
            f"unexpected {extra}"
        )
    for name, shape in expected.items():
        if got[name] != shape:
            raise ValueError(
                f"checkpoint tensor {name!r} has shape {got[name]}, the architecture needs {shape}"
            )
    model.load_state_dict(
        {k: torch.from_numpy(np.array(v, dtype=np.float32)) for k, v in tensors.items()}
    )
    model.eval()
    return model


def window_starts(n_steps: int, window: int, hop: int) -> NDArray[np.int64]:
    """Start indices of overlapping windows covering [0, n_steps); the last ends at n_steps."""
    if n_steps <= window:
        return np.zeros(1, dtype=np.int64)
    starts = np.arange(0, n_steps - window + 1, hop, dtype=np.int64)
    if starts[-1] != n_steps - window:
        starts = np.append(starts, n_steps - window)
    return starts


def predict_sequence(
    model: ShapeLSTM, x: NDArray[np.float32], window: int, hop: int, threads: int | None = None
) -> NDArray[np.float32]:
    """Run a long normalised sequence (T, n_inputs) through the network in stitched windows.

    ``threads`` (e.g. 1) pins torch's intra-op threads for the call: a 200-step batch gains
    nothing from more, and on a busy 2-core host extra threads only contend (measured in
    benchmarks/bench_estimator.py); the previous setting is restored afterwards.
    """
    if threads is None:
        return _predict(model, x, window, hop)
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _predict(model, x, window, hop)
    finally:
        torch.set_num_threads(before)


@torch.no_grad()
def _predict(
    model: ShapeLSTM, x: NDArray[np.float32], window: int, hop: int
) -> NDArray[np.float32]:
    n = x.shape[0]
    xt = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
    if n <= window:
        return model(xt.unsqueeze(0))[0].numpy()
    starts = window_starts(n, window, hop)
    idx = starts[:, None] + np.arange(window)[None, :]
    batch = xt[torch.from_numpy(idx)]  # (n_windows, window, n_inputs)
    out = model(batch).numpy()  # (n_windows, window, n_outputs)
    centres = starts + (window - 1) / 2.0
    # For each step, the window whose centre is nearest (ties to the earlier one): the
    # boundaries between windows' territories are the midpoints between their centres.
    best = np.searchsorted((centres[:-1] + centres[1:]) / 2.0, np.arange(n), side="left")
    return out[best, np.arange(n) - starts[best]]

"""Network building blocks of the paper's PINN (shared by every PINN solver).

- :class:`AdaptiveSine`: alpha * sin(beta * x) with trainable alpha, beta (one pair per layer).
- :func:`mlp`: a plain multilayer perceptron with a chosen activation.
- :class:`StateNet`: inputs (conditioning z, tau) -> (x1, x2, psi) at tau and tf
  (the paper's 3 x 128 adaptive-sine state network).
- :class:`CostateNet`: inputs (z, tau) -> (p1, p2) (the paper's 5 x 128 SiLU network).
- :func:`mlp_tangent`: an :func:`mlp` and its forward-mode derivative in one pass.

``z`` is the conditioning vector: the start x0 (2) for the paper's networks and
``pinn-x0``, start and goal (4) for ``pinn-pair``.  Inputs are expected already
normalized (workspace coordinates scaled to about [-1, 1]).
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn


class AdaptiveSine(nn.Module):
    """alpha * sin(beta * x), alpha and beta trainable scalars (Jagtap et al. 2020)."""

    def __init__(self, alpha: float = 1.0, beta: float = 1.0):
        super().__init__()
        self.alpha = nn.Parameter(torch.tensor(float(alpha)))
        self.beta = nn.Parameter(torch.tensor(float(beta)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.alpha * torch.sin(self.beta * x)


def mlp(n_in: int, n_out: int, width: int, depth: int, activation: str) -> nn.Sequential:
    """``depth`` hidden layers of ``width`` units; activation 'sine' (adaptive) | 'silu' | 'tanh'."""
    acts = {"sine": AdaptiveSine, "silu": nn.SiLU, "tanh": nn.Tanh}
    if activation not in acts:
        raise ValueError(f"activation {activation!r}: choose from {', '.join(acts)}")
    layers: list[nn.Module] = []
    d = n_in
    for _ in range(depth):
        layers += [nn.Linear(d, width), acts[activation]()]
        d = width
    layers.append(nn.Linear(d, n_out))
    return nn.Sequential(*layers)


class StateNet(nn.Module):
    """(z, tau) -> (x1, x2, psi) and tf.  tf comes from a separate head on z alone
    (a trajectory has one final time), kept positive by softplus."""

    def __init__(self, n_cond: int = 2, width: int = 128, depth: int = 3, activation: str = "sine"):
        super().__init__()
        self.body = mlp(n_cond + 1, 3, width, depth, activation)
        self.tf_head = mlp(n_cond, 1, 32, 1, "tanh") if n_cond else None
        self.tf_bias = nn.Parameter(torch.zeros(()))

    def forward(self, z: torch.Tensor, tau: torch.Tensor):
        """z (..., n_cond), tau (..., 1) -> states (..., 3), tf_raw (..., 1)."""
        out = self.body(torch.cat([z, tau], -1))
        raw = self.tf_bias + (self.tf_head(z) if self.tf_head is not None else 0.0 * tau)
        return out, raw


class CostateNet(nn.Module):
    """(z, tau) -> (p1, p2)."""

    def __init__(self, n_cond: int = 2, width: int = 128, depth: int = 5, activation: str = "silu"):
        super().__init__()
        self.body = mlp(n_cond + 1, 2, width, depth, activation)

    def forward(self, z: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        return self.body(torch.cat([z, tau], -1))


@contextlib.contextmanager
def cpu_threads(n: int, device=None):
    """Use ``n`` torch CPU threads inside the block (0: leave torch's default), then restore.

    Small networks are per-operation-overhead bound: on a loaded 2-core machine the default
    thread pool contends with other processes and was measured 10x slower than 1 thread."""
    old = torch.get_num_threads()
    on_cpu = device is None or torch.device(device).type == "cpu"
    if n and on_cpu:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def default_device() -> torch.device:
    """CUDA when present, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def mlp_tangent(net: nn.Sequential, x: torch.Tensor, dx: torch.Tensor):
    """(net(x), J_net(x) dx) by propagating the tangent ``dx`` through the layers by hand.

    The same numbers as ``torch.func.jvp(net, (x,), (dx,))`` (forward-mode AD), at about
    half its cost for these small networks: one extra matmul per layer, no dual tensors.
    Supports the activations of :func:`mlp`; x, dx (..., n_in) -> (..., n_out) twice."""
    h, dh = x, dx
    for mod in net:
        if isinstance(mod, nn.Linear):
            h, dh = mod(h), dh @ mod.weight.T
        elif isinstance(mod, nn.Tanh):
            h = torch.tanh(h)
            dh = (1 - h * h) * dh
        elif isinstance(mod, nn.SiLU):
            s = torch.sigmoid(h)
            h, dh = h * s, (s * (1 + h * (1 - s))) * dh
        elif isinstance(mod, AdaptiveSine):
            bh = mod.beta * h
            h, dh = mod.alpha * torch.sin(bh), (mod.alpha * mod.beta * torch.cos(bh)) * dh
        else:
            raise TypeError(f"mlp_tangent: unsupported layer {type(mod).__name__}")
    return h, dh
